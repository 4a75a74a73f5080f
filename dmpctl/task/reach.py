"""Whether the arms reach a placement's goals: a damped-least-squares inverse kinematics of an
arm's TCP in MuJoCo (:class:`ArmReach`, within the joint ranges, on a private copy of the
simulation's data) and :func:`check_reach`, which solves each arm's step goals in order (each
seeded from home and from the previous step's solution) where the objects will lie when the step
starts (:func:`poses_at_steps`: an object a step carried stays where the demonstration put it).
A goal counts as reached within :data:`REACH_TOLERANCE_M` and :data:`REACH_TOLERANCE_RAD`."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dmpctl.errors import PlacementRefused
from dmpctl.maths import quat_multiply
from dmpctl.robot.contract import SIDES
from dmpctl.task.frames import Pose, as_pose, compose, inverse

if TYPE_CHECKING:
    from dmpctl.sim import Simulation
    from dmpctl.task.learned import LearnedStep
    from dmpctl.task.loading import TaskFile

#: How close the inverse kinematics must get to a goal for it to count as reachable.
REACH_TOLERANCE_M = 0.005
REACH_TOLERANCE_RAD = math.radians(3.0)
#: Extra random starts of the inverse kinematics before a goal counts as unreachable.
RANDOM_SEEDS = 12


@dataclass
class ReachResult:
    reachable: bool
    position_error: float  # m
    orientation_error: float  # rad
    q: np.ndarray


class ArmReach:
    """Damped-least-squares inverse kinematics of one arm's TCP site on a private copy of the
    model's data (the simulation is not touched); joint ranges respected by clipping."""

    def __init__(self, sim: Simulation, side: str, damping: float = 0.05, iterations: int = 300) -> None:
        import mujoco

        self.model = sim.model
        self.data = mujoco.MjData(sim.model)
        self.data.qpos[:] = sim.data.qpos
        arm = sim.index.side_index(side)
        self.qpos = sim.index.arm_qpos[arm]
        self.dof = sim.index.arm_dof[arm]
        self.site = int(sim.index.tcp_site[arm])
        self.low, self.high = sim.index.arm_range[arm].T
        self.damping, self.iterations = damping, iterations
        self._jp, self._jr = np.zeros((3, sim.model.nv)), np.zeros((3, sim.model.nv))

    def random_seeds(self, count: int, seed: int = 0) -> list[np.ndarray]:
        """Postures drawn uniformly within the joint ranges (the same ones every time): a local
        solver stuck at a joint limit gets other starts before a goal is called unreachable."""
        rng = np.random.default_rng(seed)
        return [rng.uniform(self.low, self.high) for _ in range(count)]

    def solve(self, goal: Pose, seeds: Iterable[np.ndarray]) -> ReachResult:
        """The best of the seeds' solutions (the first that converges)."""
        best = None
        for seed in seeds:
            result = self._solve_from(goal, np.asarray(seed, float))
            if best is None or (result.position_error + 0.05 * result.orientation_error
                                < best.position_error + 0.05 * best.orientation_error):
                best = result
            if best.reachable:
                break
        assert best is not None, "no seeds"
        return best

    def _solve_from(self, goal: Pose, q: np.ndarray) -> ReachResult:
        import mujoco

        m, d = self.model, self.data
        q = np.clip(q.copy(), self.low, self.high)
        lam2 = self.damping**2
        error = np.zeros(6)
        for _ in range(self.iterations):
            d.qpos[self.qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            error[:3] = goal.position - d.site_xpos[self.site]
            current = d.site_xquat[self.site]
            q_err = quat_multiply(goal.quaternion, np.array([1.0, -1, -1, -1]) * current)
            error[3:] = 2.0 * np.copysign(1.0, q_err[0]) * q_err[1:]
            if np.linalg.norm(error[:3]) < 0.2 * REACH_TOLERANCE_M and np.linalg.norm(error[3:]) < 0.2 * REACH_TOLERANCE_RAD:
                break
            mujoco.mj_jacSite(m, d, self._jp, self._jr, self.site)
            J = np.vstack([self._jp[:, self.dof], self._jr[:, self.dof]])
            step = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), error)
            norm = np.linalg.norm(step)
            if norm > 0.2:
                step *= 0.2 / norm
            q = np.clip(q + step, self.low, self.high)
        position_error = float(np.linalg.norm(error[:3]))
        angle = float(2.0 * math.asin(min(1.0, float(np.linalg.norm(error[3:])) / 2.0)))
        return ReachResult(position_error <= REACH_TOLERANCE_M and angle <= REACH_TOLERANCE_RAD, position_error, angle, q)


#: m an object must move during a demonstration to count as carried by it.
CARRIED = 0.03


def poses_at_steps(task_file: TaskFile, learned: Mapping[tuple[str, str], LearnedStep],
                   poses: Mapping[str, Pose]) -> dict[tuple[str, str], dict[str, Pose]]:
    """The objects' poses expected when each step starts, for objects placed at ``poses``.

    A step whose demonstration carried an object (it moved more than :data:`CARRIED`) leaves it
    where the demonstration did relative to the step's goal frame (the place step puts the
    eggplant on the board): so a later step whose goal is relative to that object (the cut) is
    checked where the object will lie then, not where it lies now. Steps in teaching order;
    a step without a recording carries nothing.
    """
    from dmpctl.task.frames import compose, frame_pose, inverse
    from dmpctl.task.recording import load_object_poses
    from dmpctl.task.teaching import teaching_order

    current = {name: as_pose(pose) for name, pose in poses.items()}
    result: dict[tuple[str, str], dict[str, Pose]] = {}
    for side, name in teaching_order(task_file.task):
        result[(side, name)] = dict(current)
        frame = learned[(side, name)].goal_frame
        path = task_file.recording_path(side, name)
        if frame == "world" or not path.exists():
            continue
        names, objects = load_object_poses(path)
        for k, obj in enumerate(names):
            start, end = objects[0, k], objects[-1, k]
            if obj == frame or obj not in current or np.linalg.norm(end[:3] - start[:3]) < CARRIED:
                continue
            frame_at_end = frame_pose(frame, {frame: objects[-1, names.index(frame)]})
            relative = compose(inverse(frame_at_end), as_pose(end))
            current[obj] = compose(frame_pose(frame, current), relative)
    return result


def check_reach(task_file: TaskFile, learned: Mapping[tuple[str, str], LearnedStep], sim: Simulation,
                poses: Mapping[str, Pose], placements: Mapping[str, object], speed: float | None = None) -> None:
    """Refuse (naming the object, the step and why) when a step's goal at the placed poses is
    out of its arm's reach. Each arm's steps are solved in order, each seeded from the previous
    solution and from home. ``placements``: the objects placed, by name (a refusal names the
    goal frame's placement by its text, :class:`~dmpctl.task.placement.ObjectPlacement`)."""
    from dmpctl.task.objects import tool_in_hand, tracked_poses
    from dmpctl.task.planning import ExecutionSettings, step_goal

    task = task_file.task
    home_key = sim.model.key("home").id if "home" in [sim.model.key(k).name for k in range(sim.model.nkey)] else None
    expected = poses_at_steps(task_file, learned, poses)
    for side in SIDES:
        reach = ArmReach(sim, side)
        home = sim.model.key_qpos[home_key][reach.qpos] if home_key is not None else sim.data.qpos[reach.qpos]
        previous = sim.data.qpos[reach.qpos].copy()
        for step in task.steps(side):
            learned_step = learned[(side, step.name)]
            goal, _ = step_goal(learned_step, expected[(side, step.name)], ExecutionSettings.of_step(task, side, step.name, speed))
            if learned_step.tool is not None:  # the tool's goal: the TCP's is where the hand carries it there, as it sits now
                goal = compose(goal, inverse(tool_in_hand(sim, side, tracked_poses(task, sim)[learned_step.tool])))
            result = reach.solve(goal, [previous, home, *reach.random_seeds(RANDOM_SEEDS)])
            if not result.reachable:
                frame = learned_step.goal_frame
                what = f"{placements[frame]}" if frame in placements else (
                    f"{frame} where it lies" if frame != "world" else "the world frame")
                raise PlacementRefused(
                    f"placement refused: {what}: the goal of {side}.{step.name} at "
                    f"({goal.position[0]:.3f}, {goal.position[1]:.3f}, {goal.position[2]:.3f}) m is out of the {side} arm's reach "
                    f"(inverse kinematics within the joint ranges gets no closer than {result.position_error * 1e3:.0f} mm, "
                    f"{math.degrees(result.orientation_error):.0f}°)"
                )
            previous = result.q
