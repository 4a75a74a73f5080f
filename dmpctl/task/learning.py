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

Primitives file (format ``dmpctl-learned-step``, version 1), a ``.npz`` that numpy alone reads::

    data = numpy.load(path, allow_pickle=False)
    header = json.loads(str(data["header"]))
    header = {"format": "dmpctl-learned-step", "version": 1, "task", "arm", "step", "created_by",
              "goal": {"frame", "convention", "rotate_with_frame", "position", "quaternion",
                       "fingers", "frame_pose_at_demo"},  # pose relative to the frame (frames.py)
              "demo": {"duration", "n_samples", "rate_hz", "source", "filled",
                       "fingers"},   # hand_target (commanded) or hand_q (measured); absent: hand_q
              "dmp": {"n_basis", "orientation", "forcing_scaling"},
              "recording": {"path", "sha256", "size", "mtime_ns"},   # path relative to this file
              "errors": {...},                     # the fit errors (FitErrors fields)
              "primitive": {"kind": "PoseDMP", "parameters": {...}, "arrays": [names]}}
    data["primitive.position.weights"], ...      # float64 arrays of PoseDMP.to_arrays()

:func:`load` refuses, by name, anything but a regular file, members the header does not list or
of other shapes than ``dmp.n_basis`` and ``dmp.orientation`` give them (checked before they are
decompressed), durations outside (0, :data:`MAX_DURATION`] s and finger goals outside the hand's
range widened by the largest finger offset (docs/recording-format.md, "Primitives files").

A change an old reader would misread increases the version. The recording's SHA-256 tells
:func:`staleness` whether the primitives still belong to the recording (modification times are
kept for information only: a git checkout rewrites them).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
import zipfile
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl import __version__
from dmpctl.dmp import DMP, PoseDMP, QuaternionDMP, find_jumps
from dmpctl.dmp.io import NPZ_ERRORS, NpzReader
from dmpctl.errors import DataFileError, DmpctlError
from dmpctl.fileio import MAX_PRIMITIVES_BYTES, MAX_RECORDING_BYTES, atomic_open, regular_file
from dmpctl.maths import make_sign_continuous, quat_angle, quat_conjugate, quat_log, quat_multiply, quat_normalize
from dmpctl.robot.contract import HAND_JOINTS, SIDES
from dmpctl.task.frames import FRAME_CONVENTION, WORLD, Pose, as_pose, express_goal, frame_pose
from dmpctl.task.loading import TaskFile
from dmpctl.task.recording import FINGER_HIGH, FINGER_LOW, SOURCES, Recording, check_continuity
from dmpctl.task.recording import load as load_recording
from dmpctl.task.schema import Step

FORMAT = "dmpctl-learned-step"
VERSION = 1
#: m/s: a recording whose TCP moves faster between two samples has lost samples (a jump).
MAX_TCP_SPEED = 2.0
N_FINGERS = len(HAND_JOINTS)
#: s: the longest a step's primitive may last (demonstration and rollout duration), the task
#: schema's longest execution ``duration``; taught steps last 10-18 s. A primitives file saying
#: more is refused on load (a rollout of it would take millions of samples), and so is learning
#: from a longer recording.
MAX_DURATION = 120.0
#: Upper bounds of the DMP gains in a primitives file (learning uses alpha_z 25, beta_z 6.25,
#: alpha_x ln 100 = 4.6): beyond them the kernels or the spring-damper degenerate.
GAIN_RANGES = {"alpha_z": 1000.0, "beta_z": 1000.0, "alpha_x": 50.0}
#: The largest magnitude of any value of a primitive's arrays (the shipped ones stay below 3e4:
#: weights; poses are metres and radians); beyond it, sums of squares overflow.
MAX_ABS_VALUE = 1e9
#: Samples of a rollout at the primitive's own ``dt`` (duration / dt) at most: 2e6 is 120 s at
#: 60 µs; learned primitives step at their demonstration's mean sampling step (1 ms).
MAX_ROLLOUT_SAMPLES = 2_000_000
#: Kernels per DMP a primitives file may have: the task schema's range of ``dmp.n_basis``.
N_BASIS_RANGE = (3, 300)
#: The JSON header of a primitives file, decompressed (a .npy of text, 4 bytes a character: ~10 kB).
MAX_HEADER_BYTES = 1 << 20
#: Room for a member's .npy header (numpy reads at most 10000 bytes of it).
NPY_HEADER_BYTES = 16384


# --------------------------------------------------------------------------------------------
# What is learned


@dataclass(frozen=True)
class RecordingStamp:
    """Which recording a primitive was learned from: its path, content hash, size and mtime."""

    path: str
    sha256: str
    size: int
    mtime_ns: int

    @classmethod
    def of(cls, recording_path: Path, relative_to: Path) -> RecordingStamp:
        stat = recording_path.stat()
        return cls(
            path=os.path.relpath(recording_path, relative_to).replace(os.sep, "/"),
            sha256=file_sha256(recording_path),
            size=stat.st_size,
            mtime_ns=stat.st_mtime_ns,
        )


@dataclass(frozen=True)
class FitErrors:
    """How closely the primitive's own rollout (demo start, goal and duration) follows the demo.

    RMSEs over all samples; ``goal_*`` compare the rollout's last sample with the demo's last
    sample (the goal a run reaches when nothing moved).
    """

    position_rmse_mm: float
    orientation_rmse_deg: float
    finger_rmse_deg: float
    goal_position_mm: float
    goal_orientation_deg: float
    goal_fingers_deg: float  # largest finger error at the end

    @classmethod
    def between(cls, demo: np.ndarray, fitted: np.ndarray) -> FitErrors:
        """Errors of ``fitted`` against ``demo``, both (n, 22) in the pose layout, sample by sample."""
        position = np.linalg.norm(fitted[:, :3] - demo[:, :3], axis=1)
        angle = quat_angle(fitted[:, 3:7], demo[:, 3:7])
        fingers = fitted[:, 7:] - demo[:, 7:]
        return cls(
            position_rmse_mm=float(np.sqrt(np.mean(position**2)) * 1e3),
            orientation_rmse_deg=float(np.degrees(np.sqrt(np.mean(angle**2)))),
            finger_rmse_deg=float(np.degrees(np.sqrt(np.mean(fingers**2)))) if fingers.size else 0.0,
            goal_position_mm=float(position[-1] * 1e3),
            goal_orientation_deg=float(np.degrees(angle[-1])),
            goal_fingers_deg=float(np.degrees(np.abs(fingers[-1]).max())) if fingers.size else 0.0,
        )


@dataclass(eq=False)
class LearnedStep:
    """A step's primitive and what executing it needs (see :mod:`dmpctl.task.planning`).

    ``relative_goal`` is the demonstrated goal pose in the goal frame (with
    ``rotate_with_frame`` false its quaternion is the demonstrated world orientation);
    ``goal_fingers`` the demonstrated finger goal (rad, absolute: fingers have no frame).
    """

    task: str
    arm: str
    step: str
    primitive: PoseDMP
    goal_frame: str
    rotate_with_frame: bool
    relative_goal: Pose
    goal_fingers: np.ndarray
    frame_pose_at_demo: Pose
    demo_duration: float
    demo_samples: int
    demo_rate_hz: float
    demo_source: str
    settings: dict[str, Any]
    recording: RecordingStamp
    errors: FitErrors
    filled: dict[str, str] = field(default_factory=dict)
    demo_fingers: str = "hand_q"  # the recording's array the fingers were learned from (finger_source)
    created_by: str = f"dmpctl {__version__} learn"
    fit_seconds: float = float("nan")  # not stored: measured when fitted

    @property
    def name(self) -> str:
        return f"{self.arm}.{self.step}"

    def header(self) -> dict[str, Any]:
        params, arrays = self.primitive.to_arrays()
        return {
            "format": FORMAT,
            "version": VERSION,
            "task": self.task,
            "arm": self.arm,
            "step": self.step,
            "created_by": self.created_by,
            "goal": {
                "frame": self.goal_frame,
                "convention": FRAME_CONVENTION,
                "rotate_with_frame": self.rotate_with_frame,
                "position": self.relative_goal.position.tolist(),
                "quaternion": self.relative_goal.quaternion.tolist(),
                "fingers": np.asarray(self.goal_fingers).tolist(),
                "frame_pose_at_demo": [*self.frame_pose_at_demo.position.tolist(), *self.frame_pose_at_demo.quaternion.tolist()],
            },
            "demo": {
                "duration": self.demo_duration,
                "n_samples": self.demo_samples,
                "rate_hz": self.demo_rate_hz,
                "source": self.demo_source,
                "filled": dict(self.filled),
                "fingers": self.demo_fingers,
            },
            "dmp": dict(self.settings),
            "recording": asdict(self.recording),
            "errors": asdict(self.errors),
            "primitive": {"kind": self.primitive.kind, "parameters": params, "arrays": sorted(arrays)},
        }


def dmp_settings(step: Step) -> dict[str, Any]:
    """The step's resolved DMP settings (the task's defaults filled in by the schema)."""
    return {"n_basis": step.dmp.n_basis, "orientation": step.dmp.orientation, "forcing_scaling": step.dmp.forcing_scaling}


def primitives_path(task_file: TaskFile, arm: str, step: str) -> Path:
    """Where a step's primitives live: ``<task dir>/<task name>/primitives/<arm>-<step>.npz``."""
    return task_file.directory / "primitives" / f"{arm}-{step}.npz"


def file_sha256(path: Path, what: str = "recording", max_bytes: int = MAX_RECORDING_BYTES) -> str:
    """SHA-256 of a regular file of at most ``max_bytes`` (a FIFO or a device is refused, by name,
    before it is opened: hashing one would never end)."""
    regular_file(path, what, max_bytes)
    digest = hashlib.sha256()
    try:
        with path.open("rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    except OSError as error:
        raise DataFileError(f"{path}: cannot read the {what}: {error.strerror or error}") from None
    return digest.hexdigest()


# --------------------------------------------------------------------------------------------
# Fitting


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


def demo_samples(recording: Recording) -> np.ndarray:
    """The demonstration in the primitive's layout (n, 22): x, y, z, qw, qx, qy, qz, 15 fingers
    (the fingers of :func:`finger_source`)."""
    fingers = getattr(recording, finger_source(recording))
    return np.concatenate((recording.tcp_pos, recording.tcp_quat, fingers), axis=1)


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
            demo_samples(recording),
            n_basis=settings["n_basis"],
            orientation_mode=settings["orientation"],
            scale_forcing=settings["forcing_scaling"] == "goal_distance",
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
    if frame != WORLD and frame not in recording.object_names:
        raise DmpctlError(
            f"{where}: the step's goal frame {frame!r} was not tracked in this recording "
            f"(it has: {', '.join(recording.object_names) or 'no objects'})"
        )
    settings = dmp_settings(step)
    started = time.perf_counter()
    primitive = fit_recording(recording, settings, where)
    fit_seconds = time.perf_counter() - started
    errors = reproduction_errors(primitive, recording.t, demo_samples(recording))
    at_start = {name: recording.objects[0, k] for k, name in enumerate(recording.object_names)}
    frame_at_demo = frame_pose(frame, at_start)
    goal = primitive.goal
    problem = _fingers_outside(goal[7:], "the learned finger goal")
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


def learn(task_file: TaskFile, arm: str | None = None, step: str | None = None, write: bool = True) -> list[LearnedStep]:
    """Fit the selected steps (default: all); write their primitives files when all succeeded.

    Every refused recording is reported (one line each) before anything is written, so a
    failing ``learn`` changes no file. Each file is written atomically, so Ctrl-C leaves every
    primitives file either as it was or complete.
    """
    learned, problems = [], []
    for side, name in select_steps(task_file, arm, step):
        try:
            learned.append(learn_step(task_file, side, name))
        except DmpctlError as error:
            problems.append(str(error))
    if problems:
        raise DmpctlError("\n".join(problems))
    if write:
        for item in learned:
            save(item, primitives_path(task_file, item.arm, item.step))
    return learned


# --------------------------------------------------------------------------------------------
# Files


def save(learned: LearnedStep, path: str | Path) -> Path:
    """Write a learned step atomically (temp file + rename): never a half-written file."""
    path = Path(path)
    _, arrays = learned.primitive.to_arrays()
    payload = {f"primitive.{name}": np.asarray(value, dtype=np.float64) for name, value in arrays.items()}
    header = json.dumps(learned.header(), indent=1, allow_nan=False)
    try:
        with atomic_open(path, "wb") as handle:
            np.savez(handle, header=np.array(header), **payload)
    except OSError as error:
        raise DmpctlError(f"{path}: cannot write the primitives: {error.strerror or error}") from None
    return path


def load(path: str | Path, expect_task: str | None = None, expect_arm: str | None = None, expect_step: str | None = None) -> LearnedStep:
    """Read a primitives file; anything wrong is a :class:`DmpctlError` naming the file: missing,
    not a regular file (a FIFO, a device, a directory), too large, damaged, of another
    format/version/task/arm/step, members the format does not have or of other shapes than the
    header says (checked before they are decompressed), parameters outside their ranges (a
    duration of at most :data:`MAX_DURATION`, the header's kernels, finger goals within the
    hand's range widened by the largest finger offset)."""
    path = Path(path)
    if not path.exists():
        raise DataFileError(f"{path}: no such primitives file: run dmpctl learn")
    regular_file(path, "primitives file", MAX_PRIMITIVES_BYTES)
    try:
        with NpzReader(path) as npz:
            if "header" not in npz.members:
                raise DataFileError(f"{path}: not a dmpctl primitives file (no readable header)")
            try:
                header = json.loads(npz.text("header", MAX_HEADER_BYTES))
            except (json.JSONDecodeError, RecursionError, ValueError) as error:
                raise DataFileError(f"{path}: not a dmpctl primitives file (no readable header: {error})") from None
            _check_identity(path, header, expect_task, expect_arm, expect_step)
            try:
                shapes = _array_shapes(header)
            except (KeyError, TypeError, ValueError, IndexError, AttributeError) as error:
                raise DataFileError(f"{path}: the primitives file is malformed ({type(error).__name__}: {error}): run dmpctl learn again") from None
            contents = _read_arrays(path, npz, shapes)
    except DmpctlError:
        raise
    except NPZ_ERRORS as error:
        raise DataFileError(f"{path}: the primitives file is truncated or corrupt ({str(error) or type(error).__name__}): run dmpctl learn again") from None
    try:
        spec = header["primitive"]
        _check_parameters(header)
        primitive = PoseDMP.from_arrays(spec["parameters"], {k.removeprefix("primitive."): v for k, v in contents.items()})
        _check_primitive(header, primitive)
        goal, demo = header["goal"], header["demo"]
        if goal["convention"] != FRAME_CONVENTION:
            raise ValueError(f"goal frames of convention {goal['convention']!r}, this dmpctl uses {FRAME_CONVENTION!r}")
        demo_frame = _numbers(goal["frame_pose_at_demo"], 7, "goal.frame_pose_at_demo")
        learned = LearnedStep(
            task=header["task"],
            arm=header["arm"],
            step=header["step"],
            primitive=primitive,
            goal_frame=goal["frame"],
            rotate_with_frame=goal["rotate_with_frame"],
            relative_goal=as_pose((_numbers(goal["position"], 3, "goal.position"), _numbers(goal["quaternion"], 4, "goal.quaternion"))),
            goal_fingers=_numbers(goal["fingers"], N_FINGERS, "goal.fingers"),
            frame_pose_at_demo=as_pose(demo_frame),
            demo_duration=float(demo["duration"]),
            demo_samples=int(demo["n_samples"]),
            demo_rate_hz=float(demo["rate_hz"]),
            demo_source=str(demo["source"]),
            settings=dict(header["dmp"]),
            recording=RecordingStamp(**header["recording"]),
            errors=FitErrors(**header["errors"]),
            filled=dict(demo.get("filled", {})),
            demo_fingers=str(demo.get("fingers", "hand_q")),
            created_by=str(header["created_by"]),
        )
        _check_learned(learned)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as error:
        raise DataFileError(f"{path}: the primitives file is malformed ({type(error).__name__}: {error}): run dmpctl learn again") from None
    return learned


def _check_identity(path: Path, header: Any, expect_task: str | None, expect_arm: str | None, expect_step: str | None) -> None:
    """Format, version, and the task, arm and step the caller expects."""
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        found = header.get("format") if isinstance(header, dict) else None
        raise DataFileError(f"{path}: not a dmpctl primitives file (format {found!r}, expected {FORMAT!r})")
    version = header.get("version")
    if version != VERSION or isinstance(version, bool):
        newer = isinstance(version, int) and not isinstance(version, bool) and version > VERSION
        hint = "written by a newer dmpctl: upgrade dmpctl" if newer else "run dmpctl learn again"
        raise DataFileError(f"{path}: primitives format version {version!r}, this dmpctl reads version {VERSION} ({hint})")
    for what, expected in (("task", expect_task), ("arm", expect_arm), ("step", expect_step)):
        if expected is not None and header.get(what) != expected:
            raise DataFileError(
                f"{path}: primitives of {what} {header.get(what)!r} (task {header.get('task')}, "
                f"{header.get('arm')} arm, step {header.get('step')}), expected {what} {expected!r}"
            )


def primitive_shapes(n_basis: int, orientation: str) -> dict[str, tuple[int, ...]]:
    """The shape of every array of a step's :class:`~dmpctl.dmp.PoseDMP` (``PoseDMP.to_arrays``
    names) with ``n_basis`` kernels and the ``orientation`` mode: taken from a zero primitive, so
    that it follows the DMP library."""
    k = 3 if orientation == "so3" else 4
    d = 3 + N_FINGERS
    zero = PoseDMP(DMP(np.zeros((n_basis, d)), np.zeros(d), np.zeros(d), 1.0),
                   QuaternionDMP(DMP(np.zeros((n_basis, k)), np.zeros(k), np.zeros(k), 1.0), orientation, [1.0, 0, 0, 0], [1.0, 0, 0, 0]))
    return {name: np.shape(value) for name, value in zero.to_arrays()[1].items()}


def _array_shapes(header: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    """``{member name: shape}`` the header says the file holds (``primitive.NAME``)."""
    settings, spec = header["dmp"], header["primitive"]
    n_basis, orientation = settings["n_basis"], settings["orientation"]
    low, high = N_BASIS_RANGE
    if not isinstance(n_basis, int) or isinstance(n_basis, bool) or not low <= n_basis <= high:
        raise ValueError(f"dmp.n_basis {n_basis!r} is not a number of kernels from {low} to {high}")
    if orientation not in ("so3", "components"):
        raise ValueError(f"dmp.orientation {orientation!r} is neither so3 nor components")
    if spec["kind"] != PoseDMP.kind:
        raise ValueError(f"holds a {spec['kind']!r}, expected a PoseDMP")
    shapes = primitive_shapes(n_basis, orientation)
    if not isinstance(spec["arrays"], list) or sorted(spec["arrays"]) != sorted(shapes):
        raise ValueError(f"the header lists the arrays {spec['arrays']}, a PoseDMP has {sorted(shapes)}")
    return {f"primitive.{name}": shape for name, shape in shapes.items()}


def _read_arrays(path: Path, npz: NpzReader, shapes: dict[str, tuple[int, ...]]) -> dict[str, np.ndarray]:
    """The arrays, each refused by name before it is decompressed when it is unknown, larger
    than its shape from the header allows or of another shape; read whole (CRC checked)."""
    for name, info in npz.members.items():
        if name != "header" and name not in shapes:
            raise DataFileError(
                f"{path}: member {info.filename!r} ({info.file_size} bytes decompressed) is not part of a dmpctl primitives file: "
                "the file was altered or not written by dmpctl: run dmpctl learn again"
            )
    contents = {}
    for name, expected in shapes.items():
        if name not in npz.members:
            raise DataFileError(f"{path}: the primitives file has no array {name!r}: run dmpctl learn again")
        limit = 8 * math.prod(expected) + NPY_HEADER_BYTES
        if npz.size(name) > limit:
            raise DataFileError(
                f"{path}: member {npz.members[name].filename!r} would decompress to {npz.size(name)} bytes, more than an array "
                f"of shape {expected} can take ({limit}): the file is corrupt: run dmpctl learn again"
            )
        try:
            shape, dtype = npz.peek(name)
            if shape != expected or dtype != np.float64:
                raise DataFileError(
                    f"{path}: array {name!r} is {dtype} of shape {shape}, the header says float64 of shape {expected} "
                    f"(dmp.n_basis {shapes['primitive.position.weights'][0]} kernels): run dmpctl learn again"
                )
            contents[name] = npz.read(name)
        except DmpctlError:
            raise
        except zipfile.BadZipFile as error:
            if "CRC" in str(error):
                raise DataFileError(f"{path}: the primitives file is corrupt (checksum of {name + '.npy'!r} fails): run dmpctl learn again") from None
            raise
        if not np.all(np.isfinite(contents[name])):
            raise DataFileError(f"{path}: array {name!r} holds NaN or infinity: run dmpctl learn again")
        if np.abs(contents[name]).max(initial=0.0) > MAX_ABS_VALUE:
            raise DataFileError(f"{path}: array {name!r} holds values beyond ±{MAX_ABS_VALUE:g}: run dmpctl learn again")
    return contents


def _numbers(value: Any, count: int, what: str) -> np.ndarray:
    """``count`` finite numbers (a JSON list) as a float array, else a ValueError naming ``what``."""
    if not isinstance(value, list) or len(value) != count or not all(_is_number(v) for v in value):
        text = repr(value)
        raise ValueError(f"{what} must be {count} finite numbers, got {text if len(text) <= 60 else text[:57] + '...'}")
    return np.asarray(value, dtype=float)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _fingers_outside(values: np.ndarray, what: str) -> str | None:
    """Why finger values lie outside the hand's range widened by the largest finger offset (None: inside)."""
    outside = np.flatnonzero((values < FINGER_LOW) | (values > FINGER_HIGH))
    if outside.size == 0:
        return None
    k = int(outside[0])
    return (
        f"{what} of {HAND_JOINTS[k]} is {values[k]:.4g} rad, outside the hand's range "
        f"({FINGER_LOW[k]:.2f} to {FINGER_HIGH[k]:.2f} rad: the joint's range widened by the largest finger offset)"
    )


def _check_parameters(header: dict[str, Any]) -> None:
    """The header's scalars within their ranges, and consistent with each other (before a
    primitive is built from them)."""
    settings, demo = header["dmp"], header["demo"]
    params = header["primitive"]["parameters"]
    inner = {"position": params["position"], "orientation": params["orientation"]["inner"]}
    if params["orientation"]["mode"] != settings["orientation"]:
        raise ValueError(f"the orientation primitive's mode {params['orientation']['mode']!r} is not dmp.orientation {settings['orientation']!r}")
    scaled = settings["forcing_scaling"] == "goal_distance"
    for part, values in inner.items():
        duration, dt = values["duration"], values["dt"]
        if not _is_number(duration) or not 0.0 < duration <= MAX_DURATION:
            raise ValueError(f"the {part} primitive's duration {duration!r} s is outside (0, {MAX_DURATION:g}] s")
        if not _is_number(dt) or not duration / MAX_ROLLOUT_SAMPLES <= dt <= duration:
            raise ValueError(f"the {part} primitive's dt {dt!r} s is outside [duration / {MAX_ROLLOUT_SAMPLES}, duration]")
        for name, high in GAIN_RANGES.items():
            if not _is_number(values[name]) or not 0.0 < values[name] <= high:
                raise ValueError(f"the {part} primitive's {name} {values[name]!r} is outside (0, {high:g}]")
        if not isinstance(values["scale_forcing"], bool) or (part == "position" and values["scale_forcing"] is not scaled):
            raise ValueError(f"the {part} primitive's scale_forcing {values['scale_forcing']!r} contradicts dmp.forcing_scaling {settings['forcing_scaling']!r}")
    duration = demo["duration"]
    if not _is_number(duration) or not 0.0 < duration <= MAX_DURATION:
        raise ValueError(f"demo.duration {duration!r} s is outside (0, {MAX_DURATION:g}] s")
    n, rate = demo["n_samples"], demo["rate_hz"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 2 or not _is_number(rate) or rate <= 0:
        raise ValueError(f"demo.n_samples {n!r} and demo.rate_hz {rate!r} must be a number of samples (at least 2) and a positive rate")


def _check_primitive(header: dict[str, Any], primitive: PoseDMP) -> None:
    """The primitive built from the file agrees with its header; its fingers lie within the hand's range."""
    duration = header["demo"]["duration"]
    if abs(duration - primitive.duration) > 1e-9 * duration:
        raise ValueError(f"demo.duration {duration!r} s is not the primitive's duration {primitive.duration!r} s")
    for what, values in (("the primitive's finger start", primitive.start[7:]), ("the primitive's finger goal", primitive.goal[7:])):
        problem = _fingers_outside(values, what)
        if problem:
            raise ValueError(problem)


def _check_learned(learned: LearnedStep) -> None:
    """The fields of a loaded step have the types and values run and plot rely on."""
    for name in ("task", "arm", "step", "goal_frame"):
        if not isinstance(getattr(learned, name), str):
            raise ValueError(f"{name} {getattr(learned, name)!r} is not a name")
    if learned.arm not in SIDES:
        raise ValueError(f"arm {learned.arm!r} is neither left nor right")
    if not isinstance(learned.rotate_with_frame, bool):
        raise ValueError(f"goal.rotate_with_frame {learned.rotate_with_frame!r} is not true or false")
    problem = _fingers_outside(learned.goal_fingers, "goal.fingers")
    if problem:
        raise ValueError(problem)
    if np.abs(learned.goal_fingers - learned.primitive.goal[7:]).max() > 1e-9:
        raise ValueError("goal.fingers disagree with the primitive's finger goal")
    if learned.demo_source not in SOURCES or learned.demo_fingers not in ("hand_q", "hand_target"):
        raise ValueError(f"demo.source {learned.demo_source!r} or demo.fingers {learned.demo_fingers!r} is unknown")
    if not all(isinstance(k, str) and isinstance(v, str) for k, v in learned.filled.items()):
        raise ValueError("demo.filled must map array names to text")
    stamp = learned.recording
    if not (isinstance(stamp.path, str) and isinstance(stamp.sha256, str) and all(isinstance(v, int) and not isinstance(v, bool) for v in (stamp.size, stamp.mtime_ns))):
        raise ValueError(f"recording {asdict(stamp)} is not a path, a SHA-256, a size and a time")
    if not all(_is_number(v) for v in asdict(learned.errors).values()):
        raise ValueError(f"errors {asdict(learned.errors)} are not all numbers")


# --------------------------------------------------------------------------------------------
# Staleness: does run have to learn again?


def _load_if_current(task_file: TaskFile, arm: str, step_name: str) -> tuple[LearnedStep | None, str | None]:
    """The step's primitives when they are up to date, else None and why they must be learned
    again (one read of the file serves both the check and ``run``).

    Stale when the file is missing or unreadable, of another format version, learned from
    another recording than the step's current one (content hash), or with other DMP settings,
    goal frame or ``rotate_with_frame`` than the task file now says. Offsets, speed, duration
    and repeats are applied when running, so changing them needs no learning. A primitives path
    that holds something else than a regular file (a FIFO, a device, a directory) or a file too
    large for primitives is refused (:class:`DataFileError`), not learned again over.
    """
    path = primitives_path(task_file, arm, step_name)
    if not path.exists():
        return None, f"{path}: no primitives yet"
    # Not a regular file (a FIFO, a device, a directory): refused, not learned again and replaced.
    regular_file(path, "primitives file", MAX_PRIMITIVES_BYTES)
    try:
        learned = load(path, expect_task=task_file.task.name, expect_arm=arm, expect_step=step_name)
    except DmpctlError as error:
        return None, str(error)
    recording = task_file.recording_path(arm, step_name)
    if not recording.exists():
        return None, f"{recording}: the recording the primitives came from is gone"
    try:
        regular_file(recording, "recording", MAX_RECORDING_BYTES)  # before hashing it
    except DataFileError as error:
        return None, str(error)  # learning it again refuses it by name
    stored = (path.parent / learned.recording.path).resolve()
    if stored != recording.resolve():
        return None, f"{path}: learned from {stored}, the step's recording is {recording}"
    if file_sha256(recording) != learned.recording.sha256:
        return None, f"{path}: the recording {recording} changed since it was learned"
    step = task_file.task.step(arm, step_name)
    if learned.settings != dmp_settings(step):
        return None, f"{path}: learned with DMP settings {learned.settings}, the task now says {dmp_settings(step)}"
    if (learned.goal_frame, learned.rotate_with_frame) != (step.goal.frame, step.goal.rotate_with_frame):
        return None, (
            f"{path}: learned with goal frame {learned.goal_frame!r} (rotate_with_frame {learned.rotate_with_frame}), "
            f"the task now says {step.goal.frame!r} ({step.goal.rotate_with_frame})"
        )
    return learned, None


def staleness(task_file: TaskFile, arm: str, step_name: str) -> str | None:
    """Why a step's primitives must be learned again (None: they are up to date); see
    :func:`_load_if_current` for what makes them stale."""
    return _load_if_current(task_file, arm, step_name)[1]


def load_learned(task_file: TaskFile, relearn: bool = True) -> tuple[dict[tuple[str, str], LearnedStep], list[str]]:
    """Every step's primitives for ``run``: loaded when up to date, else (with ``relearn``) learned
    again and written. Returns ``{(arm, step): LearnedStep}`` and the reasons for re-learning."""
    learned: dict[tuple[str, str], LearnedStep] = {}
    stale: list[tuple[str, str]] = []
    reasons: list[str] = []
    for arm, name in select_steps(task_file):
        current, reason = _load_if_current(task_file, arm, name)
        if current is not None:
            learned[(arm, name)] = current
        elif not relearn:
            raise DmpctlError(f"{reason} (run dmpctl learn {task_file.path})")
        else:
            stale.append((arm, name))
            reasons.append(reason)
    problems = []
    fresh = []
    for arm, name in stale:
        try:
            fresh.append(learn_step(task_file, arm, name))
        except DmpctlError as error:
            problems.append(str(error))
    if problems:
        raise DmpctlError("\n".join(problems))
    for item in fresh:
        save(item, primitives_path(task_file, item.arm, item.step))
        learned[(item.arm, item.step)] = item
    return {pair: learned[pair] for pair in select_steps(task_file)}, reasons


# --------------------------------------------------------------------------------------------
# The fit table


#: position, orientation and finger RMSE; goal errors at the end; the fit's time (without loading).
TABLE_COLUMNS = ("step", "frame", "demo s", "pos mm", "rot deg", "finger deg", "goal mm", "goal deg", "fit ms")


def fit_table_rows(learned: Iterable[LearnedStep]) -> list[tuple[str, ...]]:
    """One row per learned step; values measured on filled (not measured) data are marked ``*``."""
    rows = []
    for item in learned:
        e = item.errors
        orientation_mark = "*" if "tcp_quat" in item.filled else ""
        finger_mark = "*" if "hand_q" in item.filled else ""
        rows.append(
            (
                item.name,
                item.goal_frame,
                f"{item.demo_duration:.2f}",
                f"{e.position_rmse_mm:.3f}",
                f"{e.orientation_rmse_deg:.3f}{orientation_mark}",
                f"{e.finger_rmse_deg:.3f}{finger_mark}",
                f"{e.goal_position_mm:.3f}",
                f"{e.goal_orientation_deg:.3f}{orientation_mark}",
                "-" if math.isnan(item.fit_seconds) else f"{item.fit_seconds * 1e3:.0f}",
            )
        )
    return rows


def format_fit_table(learned: Iterable[LearnedStep]) -> str:
    """The fit table as plain text (aligned columns), for logs and pipes."""
    learned = list(learned)
    rows = [TABLE_COLUMNS, *fit_table_rows(learned)]
    widths = [max(len(row[k]) for row in rows) for k in range(len(TABLE_COLUMNS))]
    lines = ["  ".join(cell.ljust(w) if k < 2 else cell.rjust(w) for k, (cell, w) in enumerate(zip(row, widths))) for row in rows]
    if any(item.filled for item in learned):
        lines.append("* measured on values the recording filled in (not measured), e.g. a constant orientation")
    return "\n".join(lines)
