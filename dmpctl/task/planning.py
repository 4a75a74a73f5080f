"""Planning one execution of a learned step: the 1 kHz reference the simulator tracks. Pure numpy.

A step starts from the state the arm is actually in (position, orientation, velocity, fingers:
the demonstrations need not chain, the paper's Fig. 1) and ends at its goal placed at the goal
frame's *current* tracked pose (``frame ∘ demonstrated relative goal``), plus the step's
position offset along the frame's axes and its finger offset. It lasts the demonstration's
duration divided by the speed, or the step's fixed duration, rounded to whole control periods.

The result is sampled every :data:`CONTROL_PERIOD` from 0 to the duration inclusive, in the
layout of :class:`dmpctl.sim.commands.Reference` (position (N, 3) m, unit quaternion (N, 4)
wxyz, velocity (N, 6) linear m/s then angular rad/s, world-aligned; fingers (N, 15) rad in the
robot contract's order): :meth:`PlannedMotion.reference` builds one. The simulator package
imports MuJoCo, so it is imported only there.

How ``run`` uses it, per execution of a step (each repeat plans again from where the arm is)::

    learned, relearned = staleness.load_learned(task_file)     # learns stale steps again
    settings = ExecutionSettings.of_step(task, arm, step, speed=None)   # or run's --speed
    objects = {name: sim.mocap.pose(obj.body) for name, obj in task.scene.objects.items()}
    state = ArmState(position=..., quaternion=..., fingers=..., velocity=..., finger_velocity=...)
    motion = plan_step(learned[(arm, step)], state, objects, settings)
    sim.submit(ExecuteReference(arm, motion.reference()))

The objects are keyed by the task file's names (``board``), not MuJoCo body names
(``cutting_board``). :func:`step_goal` alone gives every step's goal for a placement, so
reachability can be checked before anything moves.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmpctl.errors import DmpctlError
from dmpctl.maths import carry_motion, matrix_from_quat
from dmpctl.robot.contract import CONTROL_PERIOD
from dmpctl.task.frames import IDENTITY, WORLD, Pose, as_pose, compose, frame_pose, inverse, offset_fingers, place_goal
from dmpctl.task.learned import N_FINGERS, LearnedStep
from dmpctl.task.schema import Task


def _vector(value: ArrayLike | None, size: int, name: str) -> NDArray[np.float64]:
    v = np.zeros(size) if value is None else np.array(value, dtype=float)
    if v.shape != (size,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be {size} finite numbers, got {value!r}")
    return v


@dataclass(frozen=True)
class ArmState:
    """Where an arm actually is when a step starts (world frame, SI units).

    ``velocity``: linear (m/s) then angular (rad/s) TCP velocity, world-aligned, like the
    simulator's TCP velocity; ``finger_velocity`` in rad/s. Both default to rest.
    """

    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    fingers: NDArray[np.float64]
    velocity: NDArray[np.float64] | None = None
    finger_velocity: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        pose = as_pose((self.position, self.quaternion))
        if pose.position.shape != (3,):
            raise ValueError(f"position must be (3,), got {pose.position.shape}")
        object.__setattr__(self, "position", pose.position)
        object.__setattr__(self, "quaternion", pose.quaternion)
        object.__setattr__(self, "fingers", _vector(self.fingers, N_FINGERS, "fingers"))
        object.__setattr__(self, "velocity", _vector(self.velocity, 6, "velocity"))
        object.__setattr__(self, "finger_velocity", _vector(self.finger_velocity, N_FINGERS, "finger_velocity"))


@dataclass(frozen=True)
class ExecutionSettings:
    """How a step runs: offsets added to its goal and how long it takes (speed or duration)."""

    position_offset: NDArray[np.float64]
    finger_offset: NDArray[np.float64]
    speed: float | None = None
    duration: float | None = None
    path: str = "world"  # "frame": the demonstrated path turns with the goal frame (Goal.path)

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_offset", _vector(self.position_offset, 3, "position_offset"))
        object.__setattr__(self, "finger_offset", _vector(self.finger_offset, N_FINGERS, "finger_offset"))
        if self.path not in ("world", "frame"):
            raise ValueError(f"path must be 'world' or 'frame', got {self.path!r}")
        if (self.speed is None) == (self.duration is None):
            raise ValueError("give exactly one of speed and duration")
        for name in ("speed", "duration"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value!r}")

    @classmethod
    def of_step(cls, task: Task, arm: str, step_name: str, speed: float | None = None) -> ExecutionSettings:
        """The task file's settings of a step; ``speed`` (e.g. ``run --speed``) replaces the speed
        of every step that has no fixed ``duration``."""
        step = task.step(arm, step_name)
        duration = step.duration
        if duration is None:
            speed = step.speed if speed is None else speed
        else:
            speed = None
        return cls(np.array(step.goal.offset.position), task.finger_offset(arm, step_name), speed=speed, duration=duration,
                   path=step.goal.path)


@dataclass(frozen=True)
class PlannedMotion:
    """One execution of a step, sampled at 1 kHz: ``t[k] = k * CONTROL_PERIOD``.

    ``goal`` / ``goal_fingers`` are where it ends (offsets included).
    """

    step: str
    t: NDArray[np.float64]
    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    velocity: NDArray[np.float64]
    fingers: NDArray[np.float64]
    finger_velocity: NDArray[np.float64]
    goal: Pose
    goal_fingers: NDArray[np.float64]
    held: Pose | None = None  # a tool step's: the tool's pose in the TCP's frame the motion was planned with

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def __len__(self) -> int:
        return len(self.t)

    def reference(self, first: int = 0) -> Any:
        """The :class:`dmpctl.sim.commands.Reference` the simulator executes, from sample ``first``."""
        from dmpctl.sim.commands import Reference

        rest = slice(first, None)
        return Reference(position=self.position[rest], quaternion=self.quaternion[rest], velocity=self.velocity[rest],
                         fingers=self.fingers[rest])


def execution_duration(learned: LearnedStep, settings: ExecutionSettings) -> float:
    """Seconds the step takes: demo duration / speed, or the fixed duration; whole periods, >= 1."""
    if settings.duration is not None:
        duration = settings.duration
    else:
        assert settings.speed is not None  # __post_init__: exactly one of speed and duration
        duration = learned.demo_duration / settings.speed
    periods = max(1, round(duration / CONTROL_PERIOD))
    return periods * CONTROL_PERIOD


def step_goal(learned: LearnedStep, objects: Mapping[str, Any], settings: ExecutionSettings) -> tuple[Pose, NDArray[np.float64]]:
    """The goal pose in the world and the finger goal for the objects' current poses."""
    try:
        frame = frame_pose(learned.goal_frame, objects)
    except KeyError as error:
        raise DmpctlError(f"step {learned.name}: {error.args[0]}: its goal is relative to that object") from None
    goal = place_goal(learned.relative_goal, frame, learned.rotate_with_frame, settings.position_offset)
    return goal, offset_fingers(learned.goal_fingers, settings.finger_offset)


def plan_step(learned: LearnedStep, state: ArmState, objects: Mapping[str, Any], settings: ExecutionSettings,
              held: Any = None) -> PlannedMotion:
    """The reference of one execution of ``learned`` from ``state`` (see the module docstring).

    ``objects`` maps object names to their current tracked poses (a ``(position, quaternion)``
    pair, a 7-vector or anything with ``.position`` and ``.quaternion``); only the goal frame's
    is used. A step of a ``tool`` needs ``held``: where that tool sits in the hand now (its pose
    in the TCP's frame, tracked); the primitive's path is the tool's, and the reference the TCP's
    that carries the tool along it. Deterministic: same inputs, same reference.
    """
    return _roll(learned, state, objects, settings, held=held)


def continue_step(learned: LearnedStep, motion: PlannedMotion, k: int, objects: Mapping[str, Any],
                  settings: ExecutionSettings, held: Any = None) -> PlannedMotion:
    """``motion`` from its sample ``k`` on, its goal replanned at the objects' poses now: the DMP's
    goal changed while it runs (paper's eq. 1 with a new g), from its own state at ``k`` (the
    commanded pose, velocity and fingers there) at its phase there, the forcing still scaled from
    the motion's start. Samples ``0 .. k`` are kept, so the result is as long as ``motion`` and
    continuous at ``k``; with ``path: frame`` the rest of the path turns with the frame's new pose.
    A tool step continues with the tool where it sits in the hand now (``held``; None: as planned)."""
    if not 0 <= k < len(motion):
        raise ValueError(f"sample {k} is outside the motion's {len(motion)} samples")
    state = ArmState(motion.position[k], motion.quaternion[k], motion.fingers[k], motion.velocity[k], motion.finger_velocity[k])
    origin = ArmState(motion.position[0], motion.quaternion[0], motion.fingers[0])
    held = motion.held if held is None else as_pose(held)
    rest = _roll(learned, state, objects, settings, start_time=float(motion.t[k]), scale_from=origin, held=held)
    keep = slice(0, k)
    return PlannedMotion(
        step=motion.step, t=motion.t,
        position=np.concatenate((motion.position[keep], rest.position)),
        quaternion=np.concatenate((motion.quaternion[keep], rest.quaternion)),
        velocity=np.concatenate((motion.velocity[keep], rest.velocity)),
        fingers=np.concatenate((motion.fingers[keep], rest.fingers)),
        finger_velocity=np.concatenate((motion.finger_velocity[keep], rest.finger_velocity)),
        goal=rest.goal, goal_fingers=rest.goal_fingers, held=held)


def _as_tcp_step(learned: LearnedStep) -> LearnedStep:
    """The same learned step without its tool (its poses are then rolled out as they are)."""
    return dataclasses.replace(learned, settings={k: v for k, v in learned.settings.items() if k != "tool"})


def _carry(motion: Any, offset: Pose) -> Any:
    """A rigidly attached frame's motion (:func:`dmpctl.maths.carry_motion`): ``motion`` (an
    :class:`ArmState` or the pose arrays of a :class:`PlannedMotion`) composed with ``offset``."""
    position, quaternion, velocity = carry_motion(motion.position, motion.quaternion, motion.velocity, offset.position, offset.quaternion)
    if isinstance(motion, ArmState):
        return ArmState(position, quaternion, motion.fingers, velocity, motion.finger_velocity)
    return _Carried(np.ascontiguousarray(position), np.ascontiguousarray(quaternion), np.ascontiguousarray(velocity))


@dataclass(frozen=True)
class _Carried:
    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    velocity: NDArray[np.float64]


def _roll(learned: LearnedStep, state: ArmState, objects: Mapping[str, Any], settings: ExecutionSettings,
          start_time: float = 0.0, scale_from: ArmState | None = None, held: Any = None) -> PlannedMotion:
    """The rollout of ``learned`` from ``state`` at ``start_time`` s into the execution (0: its
    start) to the goal at ``objects``' poses; samples from ``start_time`` to the end. With a
    tool (``held``: its pose in the TCP's frame), the TCP states are carried to the tool first and
    the tool's rollout back to the TCP (:func:`_carry`)."""
    if learned.tool is not None:
        if held is None:
            raise DmpctlError(f"step {learned.name} follows its tool {learned.tool!r}: plan it with where the tool sits in the hand")
        held = as_pose(held)
        state = _carry(state, held)
        if scale_from is not None:
            scale_from = _carry(scale_from, held)
        motion = _roll(_as_tcp_step(learned), state, objects, settings, start_time, scale_from)
        tcp = _carry(motion, inverse(held))
        return PlannedMotion(step=motion.step, t=motion.t, position=tcp.position, quaternion=tcp.quaternion, velocity=tcp.velocity,
                             fingers=motion.fingers, finger_velocity=motion.finger_velocity,
                             goal=compose(motion.goal, inverse(held)), goal_fingers=motion.goal_fingers, held=held)
    goal, goal_fingers = step_goal(learned, objects, settings)
    duration = execution_duration(learned, settings)
    # With ``path: frame`` the primitive runs where it was taught: start and goal are carried by
    # the rigid motion ``to_demo`` that takes the goal frame's current pose to its pose at the
    # demonstration, and the rollout is carried back, so the demonstrated path turns with the frame.
    to_demo = IDENTITY
    if settings.path == "frame" and learned.goal_frame != WORLD:
        to_demo = compose(learned.frame_pose_at_demo, inverse(frame_pose(learned.goal_frame, objects)))
    start_pose = compose(to_demo, Pose(state.position, state.quaternion))
    goal_pose = compose(to_demo, goal)
    turn = matrix_from_quat(to_demo.quaternion)
    assert state.velocity is not None and state.finger_velocity is not None  # ArmState.__post_init__ fills them in
    start = np.concatenate((start_pose.position, start_pose.quaternion, state.fingers))
    target = np.concatenate((goal_pose.position, goal_pose.quaternion, goal_fingers))
    start_velocity = np.concatenate((turn @ state.velocity[:3], turn @ state.velocity[3:], state.finger_velocity))
    scale_start = None
    if scale_from is not None:
        origin = compose(to_demo, Pose(scale_from.position, scale_from.quaternion))
        scale_start = np.concatenate((origin.position, origin.quaternion, scale_from.fingers))
    rollout = learned.primitive.rollout(dt=CONTROL_PERIOD, duration=duration, start=start, goal=target, start_velocity=start_velocity,
                                        start_time=start_time, scale_start=scale_start)
    first = round(start_time / CONTROL_PERIOD)
    n = round(duration / CONTROL_PERIOD) + 1 - first
    if len(rollout.t) != n:  # the engine samples start_time..duration inclusive at dt; anything else is a bug
        raise RuntimeError(f"rollout of {duration} s from {start_time} s gave {len(rollout.t)} samples, expected {n}")
    y, yd = rollout.y, rollout.yd
    path = compose(inverse(to_demo), Pose(y[:, :3], y[:, 3:7]))  # renormalized (the paper, section 5.2)
    velocity = np.concatenate((yd[:, :3] @ turn, yd[:, 3:6] @ turn), axis=1)  # rows times turn⁻¹ᵀ = turn
    return PlannedMotion(
        step=learned.name,
        t=(first + np.arange(n, dtype=np.float64)) * CONTROL_PERIOD,
        position=np.ascontiguousarray(path.position),
        quaternion=np.ascontiguousarray(path.quaternion),
        velocity=np.ascontiguousarray(velocity),
        fingers=np.ascontiguousarray(y[:, 7:]),
        finger_velocity=np.ascontiguousarray(yd[:, 6:]),
        goal=goal,
        goal_fingers=goal_fingers,
    )
