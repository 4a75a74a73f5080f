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
import zlib
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl import __version__
from dmpctl.dmp import PoseDMP, find_jumps
from dmpctl.errors import DmpctlError
from dmpctl.fileio import atomic_open
from dmpctl.maths import make_sign_continuous, quat_angle, quat_conjugate, quat_log, quat_multiply, quat_normalize
from dmpctl.task.frames import FRAME_CONVENTION, WORLD, Pose, as_pose, express_goal, frame_pose
from dmpctl.task.loading import TaskFile
from dmpctl.task.recording import Recording, check_continuity
from dmpctl.task.recording import load as load_recording
from dmpctl.task.schema import FINGER_JOINTS, SIDES, Step

FORMAT = "dmpctl-learned-step"
VERSION = 1
#: m/s: a recording whose TCP moves faster between two samples has lost samples (a jump).
MAX_TCP_SPEED = 2.0
N_FINGERS = len(FINGER_JOINTS)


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


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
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
    stamp_dir = primitives_path(task_file, arm, step_name).parent
    stamp = RecordingStamp.of(path, stamp_dir)
    recording = load_recording(path, expect_task=task.name, expect_step=step_name, expect_arm=arm)
    after = path.stat()
    if (after.st_size, after.st_mtime_ns) != (stamp.size, stamp.mtime_ns):
        raise DmpctlError(f"{path}: the recording changed while it was being learned: run dmpctl learn again")
    check_continuity(recording, where, max_tcp_speed=MAX_TCP_SPEED)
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
    """Read a primitives file; anything wrong (missing, damaged, other format/version/step) is a
    :class:`DmpctlError` naming the file."""
    path = Path(path)
    contents = _read_archive(path)
    try:
        header = json.loads(str(contents.pop("header")[()]))
    except (KeyError, json.JSONDecodeError, TypeError, ValueError):
        raise DmpctlError(f"{path}: not a dmpctl primitives file (no readable header)") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        found = header.get("format") if isinstance(header, dict) else None
        raise DmpctlError(f"{path}: not a dmpctl primitives file (format {found!r}, expected {FORMAT!r})")
    if header.get("version") != VERSION:
        version = header.get("version")
        hint = "written by a newer dmpctl: upgrade dmpctl" if isinstance(version, int) and version > VERSION else "run dmpctl learn again"
        raise DmpctlError(f"{path}: primitives format version {version!r}, this dmpctl reads version {VERSION} ({hint})")
    for what, expected in (("task", expect_task), ("arm", expect_arm), ("step", expect_step)):
        if expected is not None and header.get(what) != expected:
            raise DmpctlError(
                f"{path}: primitives of {what} {header.get(what)!r} (task {header.get('task')}, "
                f"{header.get('arm')} arm, step {header.get('step')}), expected {what} {expected!r}"
            )
    try:
        spec = header["primitive"]
        names = sorted(f"primitive.{name}" for name in spec["arrays"])
        if spec["kind"] != PoseDMP.kind or names != sorted(contents):
            raise ValueError(f"holds a {spec['kind']} with arrays {sorted(contents)}, expected a PoseDMP with {names}")
        for name, value in contents.items():
            if value.dtype != np.float64 or not np.all(np.isfinite(value)):
                raise ValueError(f"array {name!r} must be finite float64")
        primitive = PoseDMP.from_arrays(spec["parameters"], {k.removeprefix("primitive."): v for k, v in contents.items()})
        goal, demo = header["goal"], header["demo"]
        if goal["convention"] != FRAME_CONVENTION:
            raise ValueError(f"goal frames of convention {goal['convention']!r}, this dmpctl uses {FRAME_CONVENTION!r}")
        demo_frame = np.asarray(goal["frame_pose_at_demo"], dtype=float)
        learned = LearnedStep(
            task=header["task"],
            arm=header["arm"],
            step=header["step"],
            primitive=primitive,
            goal_frame=goal["frame"],
            rotate_with_frame=bool(goal["rotate_with_frame"]),
            relative_goal=as_pose((goal["position"], goal["quaternion"])),
            goal_fingers=np.asarray(goal["fingers"], dtype=float),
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
        if learned.goal_fingers.shape != (primitive.n_extra,) or primitive.n_extra != N_FINGERS:
            raise ValueError(f"expected {N_FINGERS} finger joints, got {learned.goal_fingers.shape}")
        if not (math.isfinite(learned.demo_duration) and learned.demo_duration > 0):
            raise ValueError(f"demo duration {learned.demo_duration!r} is not positive")
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as error:
        raise DmpctlError(f"{path}: the primitives file is malformed ({type(error).__name__}: {error}): run dmpctl learn again") from None
    return learned


def _read_archive(path: Path) -> dict[str, np.ndarray]:
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
        if damaged is not None:
            raise DmpctlError(f"{path}: the primitives file is corrupt (checksum of {damaged!r} fails): run dmpctl learn again")
        with np.load(path, allow_pickle=False) as archive:
            return {name: archive[name] for name in archive.files}
    except FileNotFoundError:
        raise DmpctlError(f"{path}: no such primitives file: run dmpctl learn") from None
    except IsADirectoryError:
        raise DmpctlError(f"{path}: is a directory, not a primitives file") from None
    except DmpctlError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, zlib.error) as error:
        raise DmpctlError(f"{path}: the primitives file is truncated or corrupt ({error}): run dmpctl learn again") from None


# --------------------------------------------------------------------------------------------
# Staleness: does run have to learn again?


def _load_if_current(task_file: TaskFile, arm: str, step_name: str) -> tuple[LearnedStep | None, str | None]:
    """The step's primitives when they are up to date, else None and why they must be learned
    again (one read of the file serves both the check and ``run``).

    Stale when the file is missing or unreadable, of another format version, learned from
    another recording than the step's current one (content hash), or with other DMP settings,
    goal frame or ``rotate_with_frame`` than the task file now says. Offsets, speed, duration
    and repeats are applied when running, so changing them needs no learning.
    """
    path = primitives_path(task_file, arm, step_name)
    if not path.exists():
        return None, f"{path}: no primitives yet"
    try:
        learned = load(path, expect_task=task_file.task.name, expect_arm=arm, expect_step=step_name)
    except DmpctlError as error:
        return None, str(error)
    recording = task_file.recording_path(arm, step_name)
    if not recording.exists():
        return None, f"{recording}: the recording the primitives came from is gone"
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
