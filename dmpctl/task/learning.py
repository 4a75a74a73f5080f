"""Learning a task: one 22-value primitive per step and arm, with what executing it needs.

For every step of every arm, :func:`learn` loads the step's recording (refused by name when it
is missing, truncated, of another task, step or arm, or discontinuous), fits a
:class:`~dmpctl.dmp.PoseDMP` (3 position, orientation, 15 finger joints) with the step's DMP
settings, and keeps with it the demonstrated goal expressed in the step's goal frame (the
object's gravity-aligned frame, :mod:`dmpctl.task.frames`, at its pose at the *start* of the
demonstration: a grasped object moves with the hand afterwards), the demonstration's duration
and the settings used. It writes one primitives file
per step and arm, ``<task dir>/<task name>/primitives/<arm>-<step>.npz`` (next to
``recordings/``), and returns the fit errors.

The file's format and checks are :mod:`dmpctl.task.primitives_file`'s, what a learned step holds
:mod:`dmpctl.task.learned`'s; whether primitives are stale is :mod:`dmpctl.task.staleness`'s and
the fit-error table :mod:`dmpctl.task.fit_table`'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from dmpctl.dmp import PoseDMP, find_jumps
from dmpctl.errors import DmpctlError
from dmpctl.fileio import MAX_RECORDING_BYTES, regular_file
from dmpctl.maths import make_sign_continuous, quat_conjugate, quat_log, quat_multiply, quat_normalize
from dmpctl.robot.contract import SIDES
from dmpctl.task.frames import WORLD, Pose, as_pose, compose, express_goal, frame_pose, inverse
from dmpctl.task.learned import MAX_DURATION, FitErrors, LearnedStep, RecordingStamp, fingers_outside
from dmpctl.task.loading import TaskFile
from dmpctl.task.primitives_file import primitives_path, save
from dmpctl.task.recording import Recording, check_continuity
from dmpctl.task.recording import load as load_recording
from dmpctl.task.schema import Step
from dmpctl.task.taught_forces import Compliance, equilibrium_path, held_press, held_wrench, smoothed_wrench

#: m/s: a recording whose TCP moves faster between two samples has lost samples (a jump).
MAX_TCP_SPEED = 2.0


def dmp_settings(step: Step) -> dict[str, Any]:
    """The step's resolved DMP settings (the task's defaults filled in by the schema)."""
    assert step.dmp is not None  # Task's validation fills in defaults.dmp
    settings: dict[str, Any] = {"n_basis": step.dmp.n_basis, "orientation": step.dmp.orientation, "forcing_scaling": step.dmp.forcing_scaling}
    if step.dmp.kernel_width != 1.0:  # only when set: primitives learned before the key existed stay current
        settings["kernel_width"] = step.dmp.kernel_width
    settings["forces"] = step.dmp.forces
    if step.dmp.forces != "none":  # the stiffness the force was converted with: another one, another primitive
        settings["stiffness"] = Compliance.of_controller().as_list()
    if step.tool is not None:  # the held object's pose is learned, not the TCP's
        settings["tool"] = step.tool
    return settings


def taught_wrench(recording: Recording) -> np.ndarray | None:
    """The demonstration's contact wrench, smoothed (:mod:`dmpctl.task.taught_forces`), or None
    when the recording has none (imported, or older than ``hand_wrench``)."""
    if recording.hand_wrench is None:
        return None
    return smoothed_wrench(recording.hand_wrench, recording.rate_hz)


def finger_source(recording: Recording) -> str:
    """Which finger array a primitive learns from: the commanded ``hand_target`` when recorded,
    else the measured ``hand_q``.

    Why the commands: the hand is commanded during teaching (a key, or the scripted teacher),
    as the paper's hand is. A finger blocked by the grasped object stays far short of its
    command (the middle finger measured 0.11 rad of a commanded 1.0), and its measured joint
    wiggles with the contact; a primitive of the measured joints would aim the fingers at where
    the object stopped them, loosening the grasp, and replay the wiggles. The task's finger
    offsets (section 5.4) are added to the commanded goal at run time, as before.
    """
    return "hand_target" if recording.hand_target is not None else "hand_q"


def demo_samples(recording: Recording, settings: dict[str, Any] | None = None) -> np.ndarray:
    """The demonstration in the primitive's layout (n, 22): x, y, z, qw, qx, qy, qz, 15 fingers
    (the fingers of :func:`finger_source`). With ``forces: path`` in ``settings`` and a recorded
    wrench, the pose is the equilibrium path (:func:`dmpctl.task.taught_forces.equilibrium_path`).
    With a ``tool`` in ``settings``, it is that held object's pose carried by the TCP's (sample by
    sample, as it sat in the hand then): the tool's path, pressing as the TCP's does."""
    fingers = getattr(recording, finger_source(recording))
    position, quaternion = recording.tcp_pos, recording.tcp_quat
    wrench = taught_wrench(recording) if settings is not None and settings.get("forces") == "path" else None
    if wrench is not None:
        position, quaternion = equilibrium_path(position, quaternion, wrench, _compliance(settings))
    tool = None if settings is None else settings.get("tool")
    if tool is not None:
        in_hand = compose(inverse(Pose(recording.tcp_pos, recording.tcp_quat)), as_pose(recording.object_pose(tool)))
        position, quaternion = compose(Pose(position, quaternion), in_hand)
    return np.concatenate((position, quaternion, fingers), axis=1)


def _compliance(settings: dict[str, Any] | None) -> Compliance:
    assert settings is not None and "stiffness" in settings  # dmp_settings: every force mode names its stiffness
    return Compliance(*settings["stiffness"])


#: Per part of a recording, the change of velocity within one sample (m/s or rad/s) above which
#: a sample step is a jump (``dmpctl.dmp.find_jumps``): lost samples or a glitch, refused.
#: Fingers get more: when a simulated finger meets an object its joint chatters by about 1 mrad
#: from one millisecond to the next, harmless for the fit; a glitch of 20 mrad in 1 ms is not.
MAX_JUMP_SPEED = {"position": 0.5, "orientation": 0.5, "fingers": 20.0}


def check_jumps(recording: Recording, where: str) -> None:
    """Refuse a recording with a sample step no hand makes, naming the quantity and the samples.

    Complements :func:`dmpctl.task.recording.check_continuity` (the TCP's speed between two
    samples) with the DMP engine's test for sudden changes of velocity, per part and unit.
    """
    relative = make_sign_continuous(quat_multiply(recording.tcp_quat, quat_conjugate(recording.tcp_quat[-1])), anchor="end")
    parts = {
        "position": (recording.tcp_pos, ("x", "y", "z"), "m"),
        "orientation": (quat_log(relative), ("rotation x", "rotation y", "rotation z"), "rad"),
        "fingers": (getattr(recording, finger_source(recording)), recording.columns()["hand_q"], "rad"),
    }
    for part, (values, names, unit) in parts.items():
        jumps = find_jumps(recording.t, values, MAX_JUMP_SPEED[part])
        if len(jumps) == 0:
            continue
        k, dim = (int(v) for v in jumps[0])
        step = abs(values[k + 1, dim] - values[k, dim])
        raise DmpctlError(
            f"{where}: discontinuous {part}: {names[dim]} steps {step * 1e3:.2f} m{unit} between samples {k} and {k + 1} "
            f"(t = {recording.t[k]:.4f} s), a change of velocity above {MAX_JUMP_SPEED[part]:g} {unit}/s within one sample "
            f"({len(np.unique(jumps[:, 0]))} such step(s))"
        )


def fit_recording(recording: Recording, settings: dict[str, Any], where: str) -> PoseDMP:
    """Fit the 22-value primitive of a recording (``where`` names it in errors); the recording's
    jumps are checked here, per part (:func:`check_jumps`), not by the engine's single limit."""
    if finger_source(recording) == "hand_q" and "hand_q" in recording.unknown:
        raise DmpctlError(f"{where}: the finger joints are unknown (all NaN): cannot learn the hand's primitive")
    check_jumps(recording, where)
    try:
        return PoseDMP.fit(
            recording.t,
            demo_samples(recording, settings),
            n_basis=settings["n_basis"],
            orientation_mode=settings["orientation"],
            scale_forcing=settings["forcing_scaling"] == "goal_distance",
            width_scale=settings.get("kernel_width", 1.0),
            max_jump_speed=math.inf,  # checked above
        )
    except ValueError as error:
        raise DmpctlError(f"{where}: cannot learn from this recording: {error}") from None


def reproduction_errors(primitive: PoseDMP, t: np.ndarray, Y: np.ndarray) -> FitErrors:
    """Roll the primitive out as demonstrated and compare at the demo's own times."""
    steps = np.diff(t)
    rollout = primitive.rollout(dt=float(np.median(steps)), duration=float(t[-1] - t[0]))
    fitted = _interpolate(rollout.t, rollout.y, t - t[0])
    fitted[:, 3:7] = quat_normalize(fitted[:, 3:7])
    return FitErrors.between(Y, fitted)


def _interpolate(times: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Linear interpolation of rows of ``values`` (sampled at increasing ``times``) at ``at``."""
    index = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
    weight = np.clip((at - times[index]) / (times[index + 1] - times[index]), 0.0, 1.0)[:, None]
    return (1.0 - weight) * values[index] + weight * values[index + 1]


def learn_step(task_file: TaskFile, arm: str, step_name: str) -> LearnedStep:
    """Load, check and fit one step of one arm (nothing is written)."""
    task = task_file.task
    step = task.step(arm, step_name)
    path = task_file.recording_path(arm, step_name)
    where = str(path)
    if not path.exists():
        raise DmpctlError(f"{path}: no recording of step {arm}.{step_name}: record it first (dmpctl record) or import one")
    regular_file(path, "recording", MAX_RECORDING_BYTES)  # before hashing it: never a FIFO or /dev/zero
    stamp_dir = primitives_path(task_file, arm, step_name).parent
    stamp = RecordingStamp.of(path, stamp_dir)
    recording = load_recording(path, expect_task=task.name, expect_step=step_name, expect_arm=arm)
    after = path.stat()
    if (after.st_size, after.st_mtime_ns) != (stamp.size, stamp.mtime_ns):
        raise DmpctlError(f"{path}: the recording changed while it was being learned: run dmpctl learn again")
    check_continuity(recording, where, max_tcp_speed=MAX_TCP_SPEED)
    if recording.duration > MAX_DURATION:
        raise DmpctlError(
            f"{where}: the demonstration lasts {recording.duration:.1f} s, longer than a step's primitive may "
            f"({MAX_DURATION:g} s): import or record a shorter stretch"
        )
    frame = step.goal.frame
    if step.tool is not None and step.tool not in recording.object_names:
        raise DmpctlError(f"{where}: the step's tool {step.tool!r} was not tracked in this recording "
                          f"(it has: {', '.join(recording.object_names) or 'no objects'})")
    if frame != WORLD and frame not in recording.object_names:
        raise DmpctlError(
            f"{where}: the step's goal frame {frame!r} was not tracked in this recording "
            f"(it has: {', '.join(recording.object_names) or 'no objects'})"
        )
    settings = dmp_settings(step)
    started = time.perf_counter()
    primitive = fit_recording(recording, settings, where)
    fit_seconds = time.perf_counter() - started
    errors = reproduction_errors(primitive, recording.t, demo_samples(recording, settings))
    at_start = {name: recording.objects[0, k] for k, name in enumerate(recording.object_names)}
    frame_at_demo = frame_pose(frame, at_start)
    goal = primitive.goal.copy()
    wrench = taught_wrench(recording) if settings["forces"] != "none" else None
    held = None if wrench is None else held_wrench(wrench, recording.rate_hz)
    if held is not None and settings["forces"] == "goal":  # the goal alone moves to where the held force puts it
        position, quaternion = equilibrium_path(goal[None, :3], goal[None, 3:7], held[None], _compliance(settings))
        goal[:3], goal[3:7] = position[0], quaternion[0]
    problem = fingers_outside(goal[7:], "the learned finger goal")
    if problem:
        raise DmpctlError(f"{where}: {problem}: the recording's fingers are outside the hand's range")
    relative = express_goal(Pose(goal[:3], goal[3:7]), frame_at_demo, step.goal.rotate_with_frame)
    return LearnedStep(
        task=task.name,
        arm=arm,
        step=step_name,
        primitive=primitive,
        goal_frame=frame,
        rotate_with_frame=step.goal.rotate_with_frame,
        relative_goal=relative,
        goal_fingers=goal[7:].copy(),
        frame_pose_at_demo=frame_at_demo,
        demo_duration=recording.duration,
        demo_samples=recording.n_samples,
        demo_rate_hz=recording.rate_hz,
        demo_source=recording.source,
        settings=settings,
        recording=stamp,
        errors=errors,
        filled=dict(recording.filled),
        demo_fingers=finger_source(recording),
        fit_seconds=fit_seconds,
        taught_press=float("nan") if held is None or recording.hand_wrench is None else held_press(recording.hand_wrench, recording.rate_hz),
    )


def select_steps(task_file: TaskFile, arm: str | None = None, step: str | None = None) -> list[tuple[str, str]]:
    """``(arm, step)`` pairs in task order, optionally only one arm and/or one step name."""
    task = task_file.task
    if arm is not None and arm not in SIDES:
        raise DmpctlError(f"--arm {arm!r}: expected left or right")
    sides = SIDES if arm is None else (arm,)
    pairs = [(side, s.name) for side in sides for s in task.steps(side) if step is None or s.name == step]
    if not pairs:
        if step is not None:
            known = "; ".join(f"{side}: {', '.join(s.name for s in task.steps(side)) or 'none'}" for side in sides)
            raise DmpctlError(f"--step {step!r}: no such step in {task_file.path} (known: {known})")
        raise DmpctlError(f"{task_file.path}: no steps for the {arm} arm")
    return pairs


def learn(task_file: TaskFile, arm: str | None = None, step: str | None = None, write: bool = True,
          progress: Callable[[str, str], None] | None = None) -> list[LearnedStep]:
    """Fit the selected steps (default: all); write their primitives files when all succeeded.

    Every refused recording is reported (one line each) before anything is written, so a
    failing ``learn`` changes no file. Each file is written atomically, so Ctrl-C leaves every
    primitives file either as it was or complete. ``progress(arm, step)`` is called after each
    step is fitted or refused (``dmpctl learn`` advances its progress bar with it).
    """
    learned, problems = [], []
    for side, name in select_steps(task_file, arm, step):
        try:
            learned.append(learn_step(task_file, side, name))
        except DmpctlError as error:
            problems.append(str(error))
        if progress is not None:
            progress(side, name)
    if problems:
        raise DmpctlError("\n".join(problems))
    if write:
        for item in learned:
            save(item, primitives_path(task_file, item.arm, item.step))
    return learned
