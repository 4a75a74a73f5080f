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
of another format or version, of another task, step or arm, or whose arrays are inconsistent.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl import __version__
from dmpctl.errors import DmpctlError
from dmpctl.fileio import atomic_open
from dmpctl.task.schema import ARM_JOINTS, FINGER_JOINTS, SIDES

FORMAT = "dmpctl-recording"
VERSION = 2
READABLE_VERSIONS = (1, 2)
#: Storage type of each array in version 2 for simulated and executed recordings (version 1
#: stored everything as float64; imported recordings still do: ``stored_dtypes``).
STORED_DTYPE = {"t": "float64", "arm_q": "float32", "hand_q": "float32", "tcp_pos": "float32",
                "tcp_quat": "float32", "objects": "float32", "hand_target": "float32",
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
OPTIONAL_UNITS = {"hand_target": "rad"}
QUAT_TOLERANCE = 1e-3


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
            "hand_q": [f"{self.arm}_{joint}" for joint in FINGER_JOINTS],
            "tcp_pos": ["x", "y", "z"],
            "tcp_quat": ["w", "x", "y", "z"],
            "objects": list(POSE_COLUMNS),
            "hand_target": [f"{self.arm}_{joint}" for joint in FINGER_JOINTS],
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
                    "hand_target": (n, 15)}
        for name, shape in expected.items():
            if getattr(self, name) is None:
                continue
            actual = getattr(self, name).shape
            if actual != shape:
                fail(f"{name} has shape {actual}, expected {shape} ({n} samples of t, {n_obj} objects): lengths are inconsistent")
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
                np.savez_compressed(handle, **arrays)
            elif compress is False or compress == 0:
                np.savez(handle, **arrays)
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
    """Read and check a recording; with ``expect_*`` also refuse one of another task, step or arm."""
    path = Path(path)
    members = _read_members(path)
    header = _read_header(path, members)
    for name in ARRAYS:
        if name not in members:
            raise DmpctlError(f"{path}: the recording has no {name!r} array: the file is incomplete or not written by dmpctl")
    if header.get("object_names") != [str(s) for s in members.get("object_names", np.array([], dtype=str)).tolist()]:
        raise DmpctlError(f"{path}: object names in the header and the array disagree: the file is corrupt")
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
            **{name: members.get(name) for name in OPTIONAL_UNITS},
            filled=header.get("filled", {}),
            unknown=tuple(header.get("unknown", ())),
            extra=header.get("extra", {}),
        )
    except (KeyError, TypeError, ValueError) as error:
        raise DmpctlError(f"{path}: the header lacks or garbles a field ({error}): not a valid recording") from None
    if header.get("n_samples") != recording.n_samples:
        raise DmpctlError(f"{path}: header says {header.get('n_samples')} samples, t has {recording.n_samples}: lengths are inconsistent")
    recording.validate(str(path))
    stored_columns = {name: (header.get("arrays") or {}).get(name, {}).get("columns") for name in recording.sample_arrays()}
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
    were already checked against the primitives learned from them (content hash). Anything
    unreadable is a :class:`DmpctlError` naming the file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            header = _read_header(path, {"header": archive["header"]})
            objects = np.asarray(archive["objects"], dtype=np.float64)
    except DmpctlError:
        raise
    except (KeyError, zipfile.BadZipFile, EOFError, OSError, ValueError, zlib.error) as error:
        raise DmpctlError(f"{path}: the recording is truncated or corrupt ({error})") from None
    names = tuple(str(name) for name in header.get("object_names", ()))
    if objects.ndim != 3 or objects.shape[1:] != (len(names), 7):
        raise DmpctlError(f"{path}: objects of shape {objects.shape} for {len(names)} named objects: the file is corrupt")
    return names, objects


def _read_members(path: Path) -> dict[str, np.ndarray]:
    """Every array of the archive, CRC-checked, so a damaged file fails here and by name."""
    try:
        with path.open("rb") as handle:
            magic = handle.read(4)
    except FileNotFoundError:
        raise DmpctlError(f"{path}: no such recording") from None
    except IsADirectoryError:
        raise DmpctlError(f"{path}: is a directory, not a recording") from None
    except OSError as error:
        raise DmpctlError(f"{path}: cannot read: {error.strerror}") from None
    if magic != b"PK\x03\x04":
        raise DmpctlError(f"{path}: not a dmpctl recording (not an .npz archive)")
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
            if damaged is not None:
                raise DmpctlError(f"{path}: the recording is corrupt (checksum of {damaged!r} fails)")
        with np.load(path, allow_pickle=False) as archive:
            return {name: archive[name] for name in archive.files}
    except DmpctlError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, zlib.error) as error:
        raise DmpctlError(f"{path}: the recording is truncated or corrupt ({error})") from None


def _read_header(path: Path, members: dict[str, np.ndarray]) -> dict[str, Any]:
    if "header" not in members:
        raise DmpctlError(f"{path}: an .npz archive without a dmpctl header: not a dmpctl recording")
    try:
        header = json.loads(str(members["header"][()]))
    except (json.JSONDecodeError, ValueError, TypeError):
        raise DmpctlError(f"{path}: the recording's header is not valid JSON: the file is corrupt") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        found = header.get("format") if isinstance(header, dict) else None
        raise DmpctlError(f"{path}: not a dmpctl recording (format {found!r}, expected {FORMAT!r})")
    version = header.get("version")
    if version not in READABLE_VERSIONS or isinstance(version, bool):
        newer = isinstance(version, int) and not isinstance(version, bool) and version > VERSION
        hint = "written by a newer dmpctl: upgrade dmpctl" if newer else "record it again"
        readable = " and ".join(map(str, READABLE_VERSIONS))
        raise DmpctlError(f"{path}: recording format version {version!r}, this dmpctl reads versions {readable} ({hint})")
    return header


def find_jumps(t: np.ndarray, positions: np.ndarray, max_speed: float) -> np.ndarray:
    """Indices i where going from sample i to i+1 needs more than ``max_speed`` (m/s): lost samples."""
    speeds = np.linalg.norm(np.diff(positions, axis=0), axis=1) / np.diff(t)
    return np.flatnonzero(speeds > max_speed)


def check_continuity(recording: Recording, where: str, max_tcp_speed: float = 2.0) -> None:
    """Refuse a recording whose TCP moves faster than a hand can (a jump: samples missing)."""
    jumps = find_jumps(recording.t, recording.tcp_pos, max_tcp_speed)
    if jumps.size:
        i = int(jumps[0])
        distance = float(np.linalg.norm(recording.tcp_pos[i + 1] - recording.tcp_pos[i]))
        raise DmpctlError(
            f"{where}: discontinuous: the TCP jumps {distance * 1e3:.1f} mm between samples {i} and {i + 1} "
            f"(t = {recording.t[i]:.4f} s), faster than {max_tcp_speed:g} m/s ({jumps.size} such jump(s))"
        )
