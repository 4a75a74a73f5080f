"""Where the objects are when a run starts: ``--place`` and ``--randomize`` (``dmpctl run``).

A placement puts an object's frame at a world x, y (and optionally z) and turns it about the
vertical by a yaw *relative to the pose the scene gives it*: ``eggplant=0.55,0.22,20deg`` puts
the eggplant's frame at x 0.55, y 0.22, turned 20° from how the scene lays it (0° is the
demonstrated orientation, so "turned by up to ±45°" is ``yaw_deg: [-45, 45]``). Without z the
object keeps its resting height on the table. ``--randomize --seed N`` draws x, y and yaw
uniformly within each object's ``randomize`` bounds of the task file (objects without bounds
stay), the same draw for the same seed (``numpy.random.default_rng``).

Before anything moves a placement is refused, with a message naming the object and why, when
- the object's frame leaves the task's ``scene.workspace``;
- its footprint on the table (the box its geoms span, seen from above) overlaps another object
  resting on the table, within :data:`~dmpctl.task.footprints.CLEARANCE` (:mod:`dmpctl.task.footprints`);
- a step's goal (:func:`dmpctl.task.planning.step_goal` at the placed poses, offsets included)
  is out of the arm's reach: a damped-least-squares inverse kinematics of the arm in MuJoCo
  (seeded from home and from the previous step's solution, within the joint ranges) ends
  farther than :data:`~dmpctl.task.reach.REACH_TOLERANCE_M` / :data:`~dmpctl.task.reach.REACH_TOLERANCE_RAD`
  from it (:mod:`dmpctl.task.reach`).

Moving an object moves every body welded to it (the eggplant's two halves) by the same rigid
transform of their free joints; a short settle then lets it rest on the table.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl.errors import PlacementRefused, UsageError
from dmpctl.maths import quat_multiply, quat_normalize
from dmpctl.task.footprints import CLEARANCE, Footprint, footprints, overlaps
from dmpctl.task.frames import Pose, as_pose
from dmpctl.task.objects import simulated_poses
from dmpctl.task.reach import check_reach
from dmpctl.task.schema import Task

if TYPE_CHECKING:
    from dmpctl.sim import Simulation
    from dmpctl.task.learned import LearnedStep
    from dmpctl.task.loading import TaskFile

#: Seconds the scene settles after objects are moved (they rest on the table).
SETTLE_SECONDS = 0.1


@dataclass(frozen=True)
class ObjectPlacement:
    """One object's placement: world x, y (m), z (m, None: keep its height), yaw (deg, relative
    to the scene's pose of the object)."""

    name: str
    x: float
    y: float
    z: float | None = None
    yaw_deg: float = 0.0

    def __str__(self) -> str:
        z = "" if self.z is None else f", z {self.z:.3f}"
        return f"{self.name} at x {self.x:.3f}, y {self.y:.3f}{z}, turned {self.yaw_deg:+.1f}°"

    def to_json(self) -> dict[str, float | None]:
        return {"x": self.x, "y": self.y, "z": self.z, "yaw_deg": self.yaw_deg}


def parse_placement(text: str, known: Iterable[str]) -> ObjectPlacement:
    """``OBJ=x,y[,z][,YAWdeg]`` (the yaw carries ``deg``; a plain 3rd number is z)."""
    known = list(known)
    usage = f"--place {text!r}: expected OBJ=x,y[,z],YAWdeg, e.g. eggplant=0.55,0.22,20deg"
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or not values.strip():
        raise UsageError(usage)
    if name not in known:
        raise UsageError(f"--place {text!r}: unknown object {name!r} (known: {', '.join(known)})")
    parts = [p.strip() for p in values.split(",")]
    yaw = 0.0
    if parts and parts[-1].lower().endswith("deg"):
        try:
            yaw = float(parts.pop()[:-3])
        except ValueError:
            raise UsageError(usage) from None
    if len(parts) not in (2, 3):
        raise UsageError(usage)
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        raise UsageError(usage) from None
    if not all(map(math.isfinite, [*numbers, yaw])):
        raise UsageError(f"--place {text!r}: values must be finite numbers")
    return ObjectPlacement(name, numbers[0], numbers[1], numbers[2] if len(numbers) == 3 else None, yaw)


def parse_placements(texts: Iterable[str], task: Task) -> dict[str, ObjectPlacement]:
    """Every ``--place`` option, by object; an object placed twice is refused."""
    placements: dict[str, ObjectPlacement] = {}
    held = task.held_at_start()
    for text in texts:
        placement = parse_placement(text, task.scene.objects)
        if placement.name in held:
            side = held[placement.name]
            raise UsageError(f"--place {text!r}: {placement.name} starts in the {side} hand "
                             f"(initial_posture.{side}.holding): a held object cannot be placed")
        if placement.name in placements:
            raise UsageError(f"--place {placement.name}: given twice")
        placements[placement.name] = placement
    return placements


def random_placements(task: Task, seed: int, fixed: Mapping[str, ObjectPlacement] | None = None,
                      footprints: Mapping[str, Footprint] | None = None, scene_poses: Mapping[str, Pose] | None = None,
                      attempts: int = 200) -> dict[str, ObjectPlacement]:
    """A seeded uniform draw of every object that has ``randomize`` bounds (and is not in
    ``fixed``); with ``footprints`` and ``scene_poses`` a draw whose objects overlap is drawn again."""
    rng = np.random.default_rng(seed)
    fixed = dict(fixed or {})
    names = [n for n, obj in task.scene.objects.items() if obj.randomize is not None and n not in fixed]
    held = task.held_at_start()
    for name in names:
        if name in held:  # the task file's validation refuses this; a Task built otherwise may not
            raise UsageError(f"--randomize: {name} starts in the {held[name]} hand "
                             f"(initial_posture.{held[name]}.holding): a held object cannot be placed at random")
    if not names:
        raise UsageError(f"--randomize: no object of task {task.name} has randomize bounds")
    for _ in range(attempts):
        draw = dict(fixed)
        for name in names:
            bounds = task.scene.objects[name].randomize
            assert bounds is not None  # names holds only objects with bounds
            draw[name] = ObjectPlacement(name, float(rng.uniform(*bounds.x)), float(rng.uniform(*bounds.y)), None,
                                         float(rng.uniform(*bounds.yaw_deg)))
        if footprints is None or scene_poses is None or not _overlap(draw, footprints, scene_poses):
            return draw
    raise UsageError(f"--randomize --seed {seed}: no draw without overlapping objects in {attempts} attempts")


# --------------------------------------------------------------------------------------------
# Poses


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def placed_pose(placement: ObjectPlacement, scene_pose: Any) -> Pose:
    """The object's world pose for a placement: turned about the world vertical from its scene pose."""
    scene_pose = as_pose(scene_pose)
    z = scene_pose.position[2] if placement.z is None else placement.z
    quaternion = quat_normalize(quat_multiply(_yaw_quat(math.radians(placement.yaw_deg)), scene_pose.quaternion))
    return Pose(np.array([placement.x, placement.y, z]), quaternion)


def check_workspace(task: Task, placements: Mapping[str, ObjectPlacement]) -> None:
    """Refuse a placement whose frame lies outside ``scene.workspace``."""
    ws = task.scene.workspace
    for p in placements.values():
        if not (ws.x[0] <= p.x <= ws.x[1] and ws.y[0] <= p.y <= ws.y[1]):
            raise PlacementRefused(
                f"placement refused: {p}: outside the task's workspace (x {ws.x[0]:g}..{ws.x[1]:g}, y {ws.y[0]:g}..{ws.y[1]:g} m)"
            )


def _overlap(placements: Mapping[str, ObjectPlacement], footprints: Mapping[str, Footprint],
             scene_poses: Mapping[str, Pose]) -> tuple[str, str] | None:
    """The first pair of table objects whose footprints would overlap once ``placements`` moved
    them from their ``scene_poses`` (:func:`~dmpctl.task.footprints.overlaps`), else None."""
    poses = {name: placed_pose(placements[name], pose) if name in placements else as_pose(pose)
             for name, pose in scene_poses.items() if name in footprints}
    return overlaps(poses, footprints)


# --------------------------------------------------------------------------------------------
# Moving the objects


def apply_placements(task: Task, sim: Simulation, placements: Mapping[str, ObjectPlacement],
                     settle: float = SETTLE_SECONDS) -> None:
    """Move the objects (each with every body welded to it: ``Simulation.place_body``), then let
    them settle."""
    if not placements:
        return
    m, d = sim.model, sim.data
    for placement in placements.values():
        body = task.scene.objects[placement.name].body
        new = placed_pose(placement, Pose(d.xpos[m.body(body).id].copy(), d.xquat[m.body(body).id].copy()))
        try:
            sim.place_body(body, new.position, new.quaternion)
        except ValueError as error:
            raise UsageError(f"--place {placement.name}: {error}") from None
    state = sim.get_state()
    sim.set_state(state, finger_targets=sim.controller.finger_target.copy())  # the arms hold, grips keep squeezing
    sim.run(settle)
    sim.mocap.reset()
    sim.mocap.capture()


def prepare(task_file: TaskFile, learned: Mapping[tuple[str, str], LearnedStep], sim: Simulation,
            placements: Mapping[str, ObjectPlacement], speed: float | None = None) -> dict[str, Pose]:
    """Check the placements (workspace, overlap, reach) and only then move the objects; returns
    the objects' poses after settling."""
    task = task_file.task
    check_workspace(task, placements)
    now = simulated_poses(task, sim)
    prints = footprints(task, sim)
    clash = _overlap(placements, prints, now)
    if clash is not None:
        a, b = clash
        moved = [placements[n] for n in clash if n in placements]
        names = "; ".join(str(p) for p in moved) or f"{a} and {b} where they lie"
        raise PlacementRefused(f"placement refused: {names}: {a} and {b} would overlap on the table "
                          f"(less than {CLEARANCE * 100:.0f} cm apart)")
    for p in placements.values():
        if p.z is not None and p.z < now[p.name].position[2] - 0.005:
            raise PlacementRefused(f"placement refused: {p}: z is {now[p.name].position[2] - p.z:.3f} m below where "
                              f"{p.name} rests on the table ({now[p.name].position[2]:.3f} m): it would sink into it")
    target = {name: placed_pose(placements[name], pose) if name in placements else pose for name, pose in now.items()}
    check_reach(task_file, learned, sim, target, placements, speed)
    apply_placements(task, sim, placements)
    return simulated_poses(task, sim)
