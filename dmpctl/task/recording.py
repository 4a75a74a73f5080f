"""Recordings of one step of one arm: demonstrations (taught or imported) and executions.

A recording is a ``.npz`` archive that numpy alone reads (``np.load(path, allow_pickle=False)``):
a JSON header saying what it is (format, version, task, step, arm, rate, units, column names,
where it came from) and one array per quantity. ``docs/recording-format.md`` documents it.
Version 2 stores the sampled quantities of simulated and executed recordings as float32 (about
half the size of version 1's float64; ample for joints and poses: 0.1 µm at 1 m) and keeps time
and the MuJoCo states in float64, which the next step restores exactly. Imported recordings keep
float64 (the CSV's numbers unchanged; they are small). The header names each array's dtype.
Version 1 files (all float64) still load. An optional ``hand_target`` array holds the finger
joints the hand was *commanded* to (a taught hand is commanded, by a key or the teacher; a
finger blocked by a grasped object stays short of its command, so the measured ``hand_q`` alone
does not say what the teacher asked for): ``dmpctl learn`` learns the fingers from it.
Files are written atomically; :func:`load` refuses, by name, a file that is truncated or corrupt,
of another format or version, of another task, step or arm, or whose arrays are inconsistent;
it opens only regular files (never a FIFO or a device) and checks every zip member's size
against its shape from the header before decompressing it (limits in docs/recording-format.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import stat
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl import __version__
from dmpctl.dmp.io import NPZ_ERRORS, NpzReader
from dmpctl.errors import DataFileError, DmpctlError
from dmpctl.fileio import MAX_RECORDING_BYTES, atomic_open, regular_file
from dmpctl.robot.contract import ARM_JOINTS, FINGER_JOINT_RANGE, FINGERS, HAND_JOINTS, SIDES
from dmpctl.task.schema import MAX_FINGER_OFFSET

FORMAT = "dmpctl-recording"
VERSION = 2
READABLE_VERSIONS = (1, 2)
#: Storage type of each array in version 2 for simulated and executed recordings (version 1
#: stored everything as float64; imported recordings still do: ``stored_dtypes``).
STORED_DTYPE = {"t": "float64", "arm_q": "float32", "hand_q": "float32", "tcp_pos": "float32",
                "tcp_quat": "float32", "objects": "float32", "hand_target": "float32",
                "hand_wrench": "float32", "finger_force": "float32",
                "state_start": "float64", "state_end": "float64"}


def stored_dtypes(source: str) -> dict[str, str]:
    """How each array of a recording from ``source`` is stored."""
    return {name: "float64" for name in STORED_DTYPE} if source == "imported" else dict(STORED_DTYPE)
SOURCES = ("simulated", "imported", "executed")
POSE_COLUMNS = ("x", "y", "z", "qw", "qx", "qy", "qz")
UNITS = {
    "t": "s",
    "arm_q": "rad",
    "hand_q": "rad",
    "tcp_pos": "m",
    "tcp_quat": "unit quaternion (w, x, y, z)",
    "objects": "m (x, y, z) and unit quaternion (qw, qx, qy, qz)",
}
ARRAYS = tuple(UNITS)
#: Optional sample arrays (absent in files that did not record them; older files never do).
OPTIONAL_UNITS = {"hand_target": "rad",
                  "hand_wrench": "N (fx, fy, fz) and N·m (tx, ty, tz): what the hand applies to what it touches, about the TCP, world-aligned",
                  "finger_force": "N: each finger's contact normal force"}
QUAT_TOLERANCE = 1e-3
#: Where a finger joint may be commanded to, rad, per column of ``hand_q``: the DLR-HIT II
#: range widened by the largest goal offset a task may add (a closed hand is commanded beyond
#: its joint limit to squeeze, as the simulator allows), plus float32 rounding. Checked for
#: ``extra.finger_targets_end`` here and for learned finger goals (``dmpctl.task.learning``).
FINGER_LOW = np.array([FINGER_JOINT_RANGE[k % 3][0] for k in range(len(HAND_JOINTS))]) - MAX_FINGER_OFFSET - 1e-6
FINGER_HIGH = np.array([FINGER_JOINT_RANGE[k % 3][1] for k in range(len(HAND_JOINTS))]) + MAX_FINGER_OFFSET + 1e-6

# -- bounds of what load reads (docs/recording-format.md, "Limits") ---------------------------
#: Members an archive may hold (``NAME.npy``); any other is refused unless the header's
#: ``arrays`` declares it (an optional sample array of a later version: ignored, size-checked).
MEMBERS = ("header", "object_names", *ARRAYS, *OPTIONAL_UNITS, "state_start", "state_end")
#: The header member, decompressed (a .npy of a unicode string, 4 bytes a character: ours ~13 kB).
MAX_HEADER_BYTES = 4 * 2**20
#: All arrays of a recording together, decompressed (a 120 s step at 1 kHz, float64, three
#: objects: 63 MB).
MAX_DECOMPRESSED_BYTES = 1 << 30
#: Values of a MuJoCo state vector (the shipped scene's: 772).
MAX_STATE_VALUES = 100_000
#: Room for a member's .npy header (numpy reads at most 10000 bytes of it).
NPY_HEADER_BYTES = 16384


@dataclass(eq=False)
class Recording:
    """Samples of one step of one arm, in the world frame, at a (nominally) fixed rate.

    ``objects[i, k]`` is the pose (x, y, z, qw, qx, qy, qz) of ``object_names[k]`` at ``t[i]``.
    ``state_start`` / ``state_end`` are full MuJoCo state vectors (``mj_getState`` with the
    ``state_spec`` bitmask) so that the next step can be taught from exactly where this one
    ended. Arrays that were not measured are either filled (``filled`` says how: e.g. a constant
    orientation for a CSV of positions) or entirely NaN (listed in ``unknown``).
    """

    task: str
    step: str
    arm: str
    t: np.ndarray
    arm_q: np.ndarray
    hand_q: np.ndarray
    tcp_pos: np.ndarray
    tcp_quat: np.ndarray
    objects: np.ndarray
    object_names: tuple[str, ...]
    rate_hz: float
    source: str = "simulated"
    created_by: str = f"dmpctl {__version__}"
    state_start: np.ndarray | None = None
    state_end: np.ndarray | None = None
    state_spec: int | None = None
    hand_target: np.ndarray | None = None  # (n, 15) commanded finger joints, rad (optional)
    hand_wrench: np.ndarray | None = None  # (n, 6) the contact wrench the hand applied, N and N·m (optional)
    finger_force: np.ndarray | None = None  # (n, 5) each finger's contact force, N (optional)
    filled: dict[str, str] = field(default_factory=dict)
    unknown: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ARRAYS:
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        for name in ("state_start", "state_end", *OPTIONAL_UNITS):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, np.asarray(value, dtype=np.float64))
        self.object_names = tuple(self.object_names)
        self.unknown = tuple(self.unknown)
        self.rate_hz = float(self.rate_hz)

    # -- derived ---------------------------------------------------------------------------

    def sample_arrays(self) -> tuple[str, ...]:
        """Names of the (n, ...) sample arrays this recording holds: the required ones, then the
        optional ones it has."""
        return ARRAYS + tuple(name for name in OPTIONAL_UNITS if getattr(self, name) is not None)

    @property
    def n_samples(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def columns(self) -> dict[str, list[str]]:
        """Column names of each array (the header stores them, :func:`load` checks them)."""
        return {
            "t": ["t"],
            "arm_q": [f"{self.arm}_{joint}" for joint in ARM_JOINTS],
            "hand_q": [f"{self.arm}_{joint}" for joint in HAND_JOINTS],
            "tcp_pos": ["x", "y", "z"],
            "tcp_quat": ["w", "x", "y", "z"],
            "objects": list(POSE_COLUMNS),
            "hand_target": [f"{self.arm}_{joint}" for joint in HAND_JOINTS],
            "hand_wrench": ["fx", "fy", "fz", "tx", "ty", "tz"],
            "finger_force": list(FINGERS),
        }

    def object_pose(self, name: str) -> np.ndarray:
        """(n, 7) poses of one object."""
        if name not in self.object_names:
            raise DmpctlError(
                f"recording {self.arm}.{self.step} has no object {name!r} (it has: {', '.join(self.object_names) or 'none'})"
            )
        return self.objects[:, self.object_names.index(name)]

    # -- checks ----------------------------------------------------------------------------

    def validate(self, where: str = "recording") -> None:
        """Refuse inconsistent contents, by name (``where`` prefixes every message)."""

        def fail(message: str) -> None:
            raise DmpctlError(f"{where}: {message}")

        if self.arm not in SIDES:
            fail(f"arm {self.arm!r} is neither left nor right")
        if self.source not in SOURCES:
            fail(f"source {self.source!r} is not one of {', '.join(SOURCES)}")
        n = self.t.shape[0] if self.t.ndim == 1 else -1
        if n < 2:
            fail(f"t must be a vector of at least 2 samples, got shape {self.t.shape}")
        n_obj = len(self.object_names)
        if len(set(self.object_names)) != n_obj:
            fail(f"object names repeat: {', '.join(self.object_names)}")
        expected = {"arm_q": (n, 7), "hand_q": (n, 15), "tcp_pos": (n, 3), "tcp_quat": (n, 4), "objects": (n, n_obj, 7),
                    "hand_target": (n, 15), "hand_wrench": (n, 6), "finger_force": (n, 5)}
        for name, shape in expected.items():
            if getattr(self, name) is None:
                continue
            actual = getattr(self, name).shape
            if actual != shape:
                fail(f"{name} has shape {actual}, expected {shape} ({n} samples of t, {n_obj} objects): lengths are inconsistent")
        if not isinstance(self.filled, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in self.filled.items()):
            fail(f"filled must map array names to how they were filled (text), got {_brief(self.filled)}")
        for name in self.filled:
            if name not in (*ARRAYS, *OPTIONAL_UNITS):
                fail(f"filled names {name!r}, which is not an array of a recording")
        if not all(isinstance(name, str) for name in self.unknown) or len(set(self.unknown)) != len(self.unknown):
            fail(f"unknown must name each unknown array once, got {_brief(list(self.unknown))}")
        both = sorted(set(self.unknown) & set(self.filled))
        if both:
            fail(f"{', '.join(both)} is declared both unknown (all NaN, not measured) and filled (assumed values)")
        for name in self.unknown:
            if name not in ("arm_q", "hand_q"):
                fail(f"only arm_q and hand_q may be unknown, not {name!r}")
            if not np.isnan(getattr(self, name)).all():
                fail(f"{name} is declared unknown but holds values (unknown arrays are all NaN)")
        for name in self.sample_arrays():
            if name in self.unknown:
                continue
            values = getattr(self, name)
            bad = ~np.isfinite(values)
            if bad.any():
                row = int(np.argwhere(bad)[0][0])
                fail(f"{name} holds NaN or infinity (first at sample {row}, t = {self.t[row]:.4f} s)")
        steps = np.diff(self.t)
        if (steps <= 0).any():
            row = int(np.argmax(steps <= 0)) + 1
            fail(f"time does not increase at sample {row} (t = {self.t[row - 1]:.6f} then {self.t[row]:.6f} s)")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            fail(f"rate_hz must be a positive number, got {self.rate_hz}")
        median_step = float(np.median(steps))
        if abs(median_step * self.rate_hz - 1.0) > 0.02:
            fail(f"rate_hz {self.rate_hz:g} disagrees with the time column (median step {median_step * 1e3:.3f} ms)")
        for name, quats in (("tcp_quat", self.tcp_quat), ("objects", self.objects[..., 3:])):
            if quats.size == 0:
                continue
            norm_error = np.abs(np.linalg.norm(quats, axis=-1) - 1.0)
            if (norm_error > QUAT_TOLERANCE).any():
                row = int(np.argwhere(norm_error > QUAT_TOLERANCE)[0][0])
                fail(f"{name} at sample {row} is not a unit quaternion (norm off by {norm_error.max():.2g})")
        states = [s for s in (self.state_start, self.state_end) if s is not None]
        if states and self.state_spec is None:
            fail("state_start/state_end are given without state_spec (the mj_getState bitmask)")
        for name in ("state_start", "state_end"):
            state = getattr(self, name)
            if state is not None and (state.ndim != 1 or not np.isfinite(state).all()):
                fail(f"{name} must be a finite vector, got shape {state.shape}")
        if len(states) == 2 and states[0].shape != states[1].shape:
            fail(f"state_start has {states[0].size} values but state_end {states[1].size}")
        if not isinstance(self.extra, dict):
            fail(f"extra must be a JSON object, got {_brief(self.extra)}")
        targets = self.extra.get("finger_targets_end")
        if targets is not None:
            key = "extra.finger_targets_end"
            if not isinstance(targets, dict) or not set(targets) <= set(SIDES):
                fail(f"{key} must map left and right to their {len(HAND_JOINTS)} finger joint targets (rad), got {_brief(targets)}")
            for side, values in targets.items():
                if not (isinstance(values, list) and len(values) == len(HAND_JOINTS) and all(map(_is_number, values))):
                    fail(f"{key}.{side} must be {len(HAND_JOINTS)} finite numbers (rad), got {_brief(values)}")
                values = np.asarray(values, dtype=float)
                outside = np.flatnonzero((values < FINGER_LOW) | (values > FINGER_HIGH))
                if outside.size:
                    k = int(outside[0])
                    fail(
                        f"{key}.{side}[{k}] ({side}_{HAND_JOINTS[k]}) is {values[k]:.4g} rad, outside the hand's range "
                        f"({FINGER_LOW[k]:.2f} to {FINGER_HIGH[k]:.2f} rad)"
                    )
        try:
            json.dumps(self.extra, allow_nan=False)
        except (TypeError, ValueError) as error:
            fail(f"extra must be JSON-serialisable: {error}")

    def header(self) -> dict[str, Any]:
        columns = self.columns()
        dtypes = stored_dtypes(self.source)
        units = {**UNITS, **OPTIONAL_UNITS}
        return {
            "format": FORMAT,
            "version": VERSION,
            "task": self.task,
            "step": self.step,
            "arm": self.arm,
            "rate_hz": self.rate_hz,
            "n_samples": self.n_samples,
            "source": self.source,
            "created_by": self.created_by,
            "arrays": {name: {"unit": units[name], "columns": columns[name], "dtype": dtypes[name]} for name in self.sample_arrays()},
            "object_names": list(self.object_names),
            "state_spec": self.state_spec,
            "filled": dict(self.filled),
            "unknown": list(self.unknown),
            "extra": self.extra,
        }


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _brief(value: Any, limit: int = 60) -> str:
    """A value's repr for a one-line message, shortened."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def stored(recording: Recording) -> Recording:
    """The recording as :func:`save` stores it and :func:`load` returns it: samples of a simulated
    or executed recording rounded to float32 (and back to float64 in memory), the rest unchanged."""
    dtypes = stored_dtypes(recording.source)
    rounded = {name: getattr(recording, name).astype(dtypes[name]).astype(np.float64) for name in recording.sample_arrays()}
    return dataclasses.replace(recording, **rounded)


def save(recording: Recording, path: str | Path, compress: bool | int = True) -> Path:
    """Write a recording atomically (temp file + rename): never a half-written file.

    Samples are stored as ``stored_dtypes(recording.source)`` says; the checks run on what is stored.
    ``compress``: True deflates as ``numpy.savez_compressed`` does, False stores, a number 1-9 is
    the deflate level (``run`` uses 1 for its executed recordings: about a third of the CPU time of
    the default level, files a little larger; demonstrations keep the default).
    """
    path = Path(path)
    stored(recording).validate(str(path))
    dtypes = stored_dtypes(recording.source)
    arrays: dict[str, np.ndarray] = {"header": np.array(json.dumps(recording.header(), indent=1, allow_nan=False))}
    # Column-major (Fortran order, which np.load reads transparently): each column is a smooth
    # signal, and deflate compresses it about 15 % better than rows of mixed quantities.
    arrays.update({name: np.asfortranarray(getattr(recording, name).astype(dtypes[name])) for name in recording.sample_arrays()})
    arrays["object_names"] = np.array(recording.object_names, dtype=str).reshape(len(recording.object_names))
    for name in ("state_start", "state_end"):
        if getattr(recording, name) is not None:
            arrays[name] = getattr(recording, name)
    if path.is_dir():
        raise DmpctlError(f"{path}: is a directory: give a file name for the recording")
    try:
        with atomic_open(path, "wb") as handle:
            if compress is True:
                np.savez_compressed(handle, **arrays)  # type: ignore[arg-type]  # mypy matches **arrays against allow_pickle: bool too
            elif compress is False or compress == 0:
                np.savez(handle, **arrays)  # type: ignore[arg-type]  # mypy matches **arrays against allow_pickle: bool too
            else:
                _savez_deflated(handle, arrays, int(compress))
    except OSError as error:
        raise DmpctlError(f"{path}: cannot write the recording: {error.strerror or error}") from None
    return path


def _savez_deflated(handle: Any, arrays: dict[str, np.ndarray], level: int) -> None:
    """``numpy.savez_compressed``'s layout (one ``NAME.npy`` per array in a zip) at a chosen deflate level."""
    if not 1 <= level <= 9:
        raise ValueError(f"compress level must be 1..9, got {level}")
    with zipfile.ZipFile(handle, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=level) as archive:
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(array), allow_pickle=False)


def load(
    path: str | Path,
    expect_task: str | None = None,
    expect_step: str | None = None,
    expect_arm: str | None = None,
) -> Recording:
    """Read and check a recording; with ``expect_*`` also refuse one of another task, step or arm.

    Only a regular file is opened (never a FIFO, a device or a directory, also behind a link),
    and nothing is decompressed before every member's size has been checked against the shape
    the header gives it (see :func:`_open_checked`)."""
    path = Path(path)
    with _open_checked(path) as (npz, header, shapes):
        members = _read_arrays(path, npz, [name for name in shapes if name in npz.members], shapes)
    for name in ARRAYS:
        if name not in members:
            raise DmpctlError(f"{path}: the recording has no {name!r} array: the file is incomplete or not written by dmpctl")
    if header.get("object_names") != [str(s) for s in members.get("object_names", np.array([], dtype=str)).tolist()]:
        raise DmpctlError(f"{path}: object names in the header and the array disagree: the file is corrupt")
    _check_header_fields(path, header)
    try:
        recording = Recording(
            task=header["task"],
            step=header["step"],
            arm=header["arm"],
            **{name: members[name] for name in ARRAYS},
            object_names=tuple(header["object_names"]),
            rate_hz=header["rate_hz"],
            source=header["source"],
            created_by=header["created_by"],
            state_start=members.get("state_start"),
            state_end=members.get("state_end"),
            state_spec=header.get("state_spec"),
            **{name: members.get(name) for name in OPTIONAL_UNITS},  # type: ignore[arg-type]  # mypy matches it against t, arm_q, ... too
            filled=header.get("filled", {}),
            unknown=tuple(header.get("unknown", ())),
            extra=header.get("extra", {}),
        )
    except (KeyError, TypeError, ValueError) as error:
        raise DmpctlError(f"{path}: the header lacks or garbles a field ({error}): not a valid recording") from None
    if header.get("n_samples") != recording.n_samples:
        raise DmpctlError(f"{path}: header says {header.get('n_samples')} samples, t has {recording.n_samples}: lengths are inconsistent")
    recording.validate(str(path))
    stored_columns = {name: header["arrays"].get(name, {}).get("columns") for name in recording.sample_arrays()}
    if stored_columns != {name: recording.columns()[name] for name in recording.sample_arrays()}:
        raise DmpctlError(f"{path}: the header's column names do not match a {recording.arm}-arm recording of this version")
    for what, expected, actual in (("task", expect_task, recording.task), ("step", expect_step, recording.step), ("arm", expect_arm, recording.arm)):
        if expected is not None and expected != actual:
            raise DmpctlError(
                f"{path}: this is a recording of {what} {actual!r} (task {recording.task}, {recording.arm} arm, step {recording.step}), "
                f"expected {what} {expected!r}"
            )
    return recording


def load_object_poses(path: str | Path) -> tuple[tuple[str, ...], np.ndarray]:
    """The tracked objects' names and poses (n, k, 7) of a recording, read alone.

    For ``run``'s reach check, which needs where each demonstration left the objects: a full
    :func:`load` decodes and checks every array (~35 ms a file), and the recordings a run uses
    were already checked against the primitives learned from them (content hash). The archive
    gets the same checks before reading as in :func:`load`; anything unreadable is a
    :class:`DmpctlError` naming the file."""
    path = Path(path)
    with _open_checked(path) as (npz, header, shapes):
        if "objects" not in npz.members:
            raise DmpctlError(f"{path}: the recording has no 'objects' array: the file is incomplete or not written by dmpctl")
        objects = np.asarray(_read_arrays(path, npz, ["objects"], shapes)["objects"], dtype=np.float64)
    names = tuple(str(name) for name in header["object_names"])
    if not np.isfinite(objects).all():
        raise DmpctlError(f"{path}: objects holds NaN or infinity: the file is corrupt")
    return names, objects


class _open_checked:
    """``with _open_checked(path) as (npz, header, shapes)``: the archive of a recording, opened
    only when ``path`` is a regular file of at most ``MAX_RECORDING_BYTES``, with its header read
    (bounded) and checked (format, version, n_samples, object names), and every member checked
    *before anything else is decompressed*: a member the format does not know is refused by name
    (unless the header's ``arrays`` declares it), and so is one whose decompressed size (the zip
    directory's, ``ZipInfo.file_size``) exceeds what its shape from the header can take, or
    archives whose members would decompress to more than ``MAX_DECOMPRESSED_BYTES`` in all.
    ``shapes`` maps each known member to the shape the header gives it (None: a state vector,
    whose length the header does not say)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.npz: NpzReader | None = None

    def __enter__(self) -> tuple[NpzReader, dict[str, Any], dict[str, tuple[int, ...] | None]]:
        path = self.path
        regular_file(path, "recording", MAX_RECORDING_BYTES)
        try:  # non-blocking: a FIFO swapped in since the check must not block here either
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
            try:
                magic = os.read(fd, 4) if stat.S_ISREG(os.fstat(fd).st_mode) else b""
            finally:
                os.close(fd)
        except OSError as error:
            raise DataFileError(f"{path}: cannot read the recording: {error.strerror or error}") from None
        if magic != b"PK\x03\x04":
            raise DmpctlError(f"{path}: not a dmpctl recording (not an .npz archive)")
        try:
            self.npz = NpzReader(path)
            npz = self.npz
            if "header" not in npz.members:
                raise DmpctlError(f"{path}: an .npz archive without a dmpctl header: not a dmpctl recording")
            try:
                text = npz.text("header", MAX_HEADER_BYTES)
            except ValueError as error:
                raise DmpctlError(f"{path}: the recording's header is unreadable ({error}): the file is corrupt") from None
            header = _read_header(path, text)
            shapes = _member_shapes(path, header)
            _check_member_sizes(path, npz, header, shapes)
        except BaseException as error:
            self.__exit__(None, None, None)
            if isinstance(error, DmpctlError) or not isinstance(error, NPZ_ERRORS):
                raise
            raise DmpctlError(f"{path}: the recording is truncated or corrupt ({_describe(error)})") from None
        return npz, header, shapes

    def __exit__(self, *exc: Any) -> None:
        if self.npz is not None:
            self.npz.close()
            self.npz = None


def _describe(error: BaseException) -> str:
    return str(error) or type(error).__name__


def _read_header(path: Path, text: str) -> dict[str, Any]:
    try:
        header = json.loads(text)
    except (json.JSONDecodeError, ValueError, TypeError, RecursionError):
        raise DmpctlError(f"{path}: the recording's header is not valid JSON: the file is corrupt") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        found = header.get("format") if isinstance(header, dict) else None
        raise DmpctlError(f"{path}: not a dmpctl recording (format {_brief(found)}, expected {FORMAT!r})")
    version = header.get("version")
    if version not in READABLE_VERSIONS or isinstance(version, bool):
        newer = isinstance(version, int) and not isinstance(version, bool) and version > VERSION
        hint = "written by a newer dmpctl: upgrade dmpctl" if newer else "record it again"
        readable = " and ".join(map(str, READABLE_VERSIONS))
        raise DmpctlError(f"{path}: recording format version {_brief(version)}, this dmpctl reads versions {readable} ({hint})")
    return header


def _member_shapes(path: Path, header: dict[str, Any]) -> dict[str, tuple[int, ...] | None]:
    """The shape of each member the header implies (None: a state vector of any length)."""
    n = header.get("n_samples")
    if not isinstance(n, int) or isinstance(n, bool) or n < 2:
        raise DmpctlError(f"{path}: the header's n_samples {_brief(n)} is not a number of samples (at least 2): the file is corrupt")
    names = header.get("object_names")
    if not isinstance(names, list) or not all(isinstance(name, str) for name in names):
        raise DmpctlError(f"{path}: the header's object_names {_brief(names)} is not a list of names: the file is corrupt")
    arrays = header.get("arrays")
    if not isinstance(arrays, dict) or not all(isinstance(entry, dict) for entry in arrays.values()):
        raise DmpctlError(f"{path}: the header's arrays {_brief(arrays)} does not describe the arrays: the file is corrupt")
    return {"t": (n,), "arm_q": (n, 7), "hand_q": (n, 15), "tcp_pos": (n, 3), "tcp_quat": (n, 4),
            "objects": (n, len(names), 7), "hand_target": (n, 15), "hand_wrench": (n, 6), "finger_force": (n, 5), "object_names": (len(names),),
            "state_start": None, "state_end": None}


def _check_member_sizes(path: Path, npz: NpzReader, header: dict[str, Any], shapes: dict[str, tuple[int, ...] | None]) -> None:
    """Refuse, from the zip directory alone, members that are unknown or larger than their shape allows."""
    declared = header["arrays"]
    width = max((len(name) for name in header["object_names"]), default=1) or 1
    for name, info in npz.members.items():
        if name == "header":
            continue  # read already, bounded by MAX_HEADER_BYTES
        shape = shapes.get(name)
        if name == "object_names":  # unicode: 4 bytes a character of the longest name
            count = len(header["object_names"])
            limit, what = 4 * width * count, f"{count} names"
        elif name in shapes:
            limit = 8 * (MAX_STATE_VALUES if shape is None else math.prod(shape))
            what = "a state vector" if shape is None else f"an array of shape {shape}"
        elif isinstance(declared.get(name), dict) and isinstance(declared[name].get("columns"), list):
            # an optional array of a later version: never read; as large as its columns allow
            shape = (header["n_samples"], len(declared[name]["columns"]))
            limit, what = 8 * math.prod(shape), f"an array of shape {shape}"
        else:
            raise DmpctlError(
                f"{path}: member {info.filename!r} ({_mib(info.file_size)} decompressed) is not part of a dmpctl recording "
                "(neither a known array nor one the header declares): the file was altered or not written by dmpctl"
            )
        if info.file_size > limit + NPY_HEADER_BYTES:
            raise DmpctlError(
                f"{path}: member {info.filename!r} would decompress to {_mib(info.file_size)}, more than {what} "
                f"can take ({_mib(limit + NPY_HEADER_BYTES)}): the file is corrupt"
            )
    total = npz.total_size()
    if total > MAX_DECOMPRESSED_BYTES:
        raise DmpctlError(
            f"{path}: the recording's arrays would decompress to {_mib(total)}, more than a recording may hold "
            f"({_mib(MAX_DECOMPRESSED_BYTES)})"
        )


def _mib(size: int) -> str:
    return f"{size / 2**20:.1f} MiB" if size >= 2**20 / 10 else f"{size} bytes"


def _read_arrays(path: Path, npz: NpzReader, names: list[str], shapes: dict[str, tuple[int, ...] | None]) -> dict[str, np.ndarray]:
    """The named members, each read only after its .npy header matched its expected shape and
    kind (floats, or text for the names); reading each whole checks its CRC."""
    members: dict[str, np.ndarray] = {}
    for name in sorted(names, key=lambda name: name != "t"):  # t first: it says how many samples there are
        filename = npz.members[name].filename
        try:
            shape, dtype = npz.peek(name)
        except NPZ_ERRORS as error:
            raise DmpctlError(f"{path}: the recording is truncated or corrupt (member {filename!r}: {_describe(error)})") from None
        expected = shapes[name]
        if name != "object_names" and (dtype.kind != "f" or dtype.itemsize not in (4, 8)):
            raise DmpctlError(f"{path}: {name} holds {dtype} values, expected float32 or float64: the file is corrupt or not written by dmpctl")
        if expected is None:  # a state vector
            if len(shape) != 1 or shape[0] > MAX_STATE_VALUES:
                raise DmpctlError(f"{path}: {name} has shape {shape}, expected a state vector of at most {MAX_STATE_VALUES} values")
        elif name == "object_names":
            if dtype.kind != "U" or shape != expected:
                raise DmpctlError(f"{path}: object_names is a {dtype} array of shape {shape}, expected {expected[0]} names: the file is corrupt")
        elif name == "t" and shape != expected:
            found = shape[0] if len(shape) == 1 else f"shape {shape}"
            raise DmpctlError(f"{path}: header says {expected[0]} samples, t has {found}: lengths are inconsistent")
        elif shape != expected:
            n_obj = (shapes["objects"] or (0, 0))[1]
            raise DmpctlError(
                f"{path}: {name} has shape {shape}, expected {expected} ({expected[0]} samples of t, {n_obj} objects): lengths are inconsistent"
            )
        try:
            members[name] = npz.read(name)
        except zipfile.BadZipFile as error:
            if "CRC" in str(error):
                raise DmpctlError(f"{path}: the recording is corrupt (checksum of {filename!r} fails)") from None
            raise DmpctlError(f"{path}: the recording is truncated or corrupt (member {filename!r}: {_describe(error)})") from None
        except NPZ_ERRORS as error:
            raise DmpctlError(f"{path}: the recording is truncated or corrupt (member {filename!r}: {_describe(error)})") from None
    return members


def _check_header_fields(path: Path, header: dict[str, Any]) -> None:
    """The header's scalar fields have the types a recording needs (so that nothing later fails
    on a number where a name belongs, or a text where a list does)."""
    expected: dict[str, type | tuple[type, ...]] = {"task": str, "step": str, "arm": str, "source": str, "created_by": str, "rate_hz": (int, float)}
    for key, kind in expected.items():
        if key not in header:
            raise DmpctlError(f"{path}: the header lacks the field {key!r}: not a valid recording")
        if not isinstance(header[key], kind) or isinstance(header[key], bool):
            raise DmpctlError(f"{path}: the header's {key} is {_brief(header[key])}: not a valid recording")
    for key, kind, what in (("filled", dict, "an object"), ("unknown", list, "a list"), ("extra", dict, "an object")):
        if key in header and not isinstance(header[key], kind):
            raise DmpctlError(f"{path}: the header's {key} must be {what}, got {_brief(header[key])}")
    spec = header.get("state_spec")
    if spec is not None and (not isinstance(spec, int) or isinstance(spec, bool) or not 0 <= spec < 2**31):
        raise DmpctlError(f"{path}: the header's state_spec {_brief(spec)} is not an mjtState bitmask")


def too_fast_steps(t: np.ndarray, positions: np.ndarray, max_speed: float) -> np.ndarray:
    """Indices i where going from sample i to i+1 needs more than ``max_speed`` (m/s): lost samples."""
    speeds = np.linalg.norm(np.diff(positions, axis=0), axis=1) / np.diff(t)
    return np.flatnonzero(speeds > max_speed)


def check_continuity(recording: Recording, where: str, max_tcp_speed: float = 2.0) -> None:
    """Refuse a recording whose TCP moves faster than a hand can (a jump: samples missing)."""
    jumps = too_fast_steps(recording.t, recording.tcp_pos, max_tcp_speed)
    if jumps.size:
        i = int(jumps[0])
        distance = float(np.linalg.norm(recording.tcp_pos[i + 1] - recording.tcp_pos[i]))
        raise DmpctlError(
            f"{where}: discontinuous: the TCP jumps {distance * 1e3:.1f} mm between samples {i} and {i + 1} "
            f"(t = {recording.t[i]:.4f} s), faster than {max_tcp_speed:g} m/s ({jumps.size} such jump(s))"
        )
