"""The task's objects in a simulation, by their task-file names.

Goals and waypoints follow the *tracked* poses (motion capture, as in the paper), with its rate,
latency and noise; a body the motion capture does not follow is read from the simulation.
Placement and the footprints on the table use the *simulated* poses.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dmpctl.task.frames import Pose, to_frame
from dmpctl.task.schema import Task

if TYPE_CHECKING:
    from dmpctl.sim import Simulation


def simulated_poses(task: Task, sim: Simulation) -> dict[str, Pose]:
    """Every object's simulated pose now."""
    return {name: simulated_pose(sim, obj.body) for name, obj in task.scene.objects.items()}


def simulated_pose(sim: Simulation, body: str) -> Pose:
    """The simulated pose of a body now (a copy)."""
    index = sim.model.body(body).id
    return Pose(sim.data.xpos[index].copy(), sim.data.xquat[index].copy())


def tracked_poses(task: Task, sim: Simulation, capture: bool = False) -> dict[str, Pose]:
    """Every object's tracked pose: motion capture where it follows the body, else simulated.
    ``capture`` takes a motion-capture frame first (a teacher who looks before moving)."""
    if capture:
        sim.mocap.capture()
    poses = {}
    for name, obj in task.scene.objects.items():
        if obj.body in sim.mocap.bodies:
            tracked = sim.mocap.pose(obj.body)
            poses[name] = Pose(tracked.position, tracked.quaternion)
        else:
            poses[name] = simulated_pose(sim, obj.body)
    return poses


def tool_in_hand(sim: Simulation, side: str, tool: Pose) -> Pose:
    """Where a held tool sits in the hand now: its tracked pose ``tool`` in the measured TCP's frame."""
    return to_frame(tool, Pose(*sim.tcp_pose(side)))
