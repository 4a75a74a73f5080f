"""The primitives file of a learned step: where it lives, writing it, and reading it back checked.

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
decompressed), durations outside (0, :data:`~dmpctl.task.learned.MAX_DURATION`] s and finger goals outside the hand's
range widened by the largest finger offset (docs/recording-format.md, "Primitives files").

A change an old reader would misread increases the version. The recording's SHA-256 tells
:func:`dmpctl.task.staleness.staleness` whether the primitives still belong to the recording
(modification times are kept for information only: a git checkout rewrites them).
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl.dmp import DMP, PoseDMP, QuaternionDMP
from dmpctl.dmp.io import NPZ_ERRORS, NpzReader
from dmpctl.errors import DataFileError, DmpctlError
from dmpctl.fileio import MAX_PRIMITIVES_BYTES, atomic_open, regular_file
from dmpctl.robot.contract import SIDES
from dmpctl.task.frames import FRAME_CONVENTION, as_pose
from dmpctl.task.learned import MAX_DURATION, N_FINGERS, FitErrors, LearnedStep, RecordingStamp, fingers_outside
from dmpctl.task.loading import TaskFile
from dmpctl.task.recording import SOURCES

FORMAT = "dmpctl-learned-step"
VERSION = 1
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


def primitives_path(task_file: TaskFile, arm: str, step: str) -> Path:
    """Where a step's primitives live: ``<task dir>/<task name>/primitives/<arm>-<step>.npz``
    (:meth:`dmpctl.task.paths.TaskPaths.primitive`)."""
    return task_file.paths.primitive(arm, step)


def file_header(learned: LearnedStep) -> dict[str, Any]:
    """The JSON header of a learned step's primitives file (the layout this module's docstring shows)."""
    params, arrays = learned.primitive.to_arrays()
    return {
        "format": FORMAT,
        "version": VERSION,
        "task": learned.task,
        "arm": learned.arm,
        "step": learned.step,
        "created_by": learned.created_by,
        "goal": {
            "frame": learned.goal_frame,
            "convention": FRAME_CONVENTION,
            "rotate_with_frame": learned.rotate_with_frame,
            "position": learned.relative_goal.position.tolist(),
            "quaternion": learned.relative_goal.quaternion.tolist(),
            "fingers": np.asarray(learned.goal_fingers).tolist(),
            "frame_pose_at_demo": [*learned.frame_pose_at_demo.position.tolist(), *learned.frame_pose_at_demo.quaternion.tolist()],
        },
        "demo": {
            "duration": learned.demo_duration,
            "n_samples": learned.demo_samples,
            "rate_hz": learned.demo_rate_hz,
            "source": learned.demo_source,
            "filled": dict(learned.filled),
            "fingers": learned.demo_fingers,
        },
        "dmp": dict(learned.settings),
        "recording": asdict(learned.recording),
        "errors": asdict(learned.errors),
        "primitive": {"kind": learned.primitive.kind, "parameters": params, "arrays": sorted(arrays)},
    }


def save(learned: LearnedStep, path: str | Path) -> Path:
    """Write a learned step atomically (temp file + rename): never a half-written file."""
    path = Path(path)
    _, arrays = learned.primitive.to_arrays()
    payload = {f"primitive.{name}": np.asarray(value, dtype=np.float64) for name, value in arrays.items()}
    header = json.dumps(file_header(learned), indent=1, allow_nan=False)
    try:
        with atomic_open(path, "wb") as handle:
            np.savez(handle, header=np.array(header), **payload)  # type: ignore[arg-type]  # mypy matches **payload against allow_pickle: bool too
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
        problem = fingers_outside(values, what)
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
    problem = fingers_outside(learned.goal_fingers, "goal.fingers")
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
