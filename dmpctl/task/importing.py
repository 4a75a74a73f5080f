"""Turn a CSV of a real robot's demonstration (end-effector positions) into a :class:`Recording`.

The CSV has a header line naming at least ``t, x, y, z`` (s, m) and optionally ``vx, vy, vz``
(m/s, as the source computed them), one sample a line, like the files of
``shared/datasets/kinesthetic-3d``. Only the position is measured, so the recording says how the
rest was filled: the orientation is a constant (``quat``, identity unless given), the fingers
hold a constant hand shape, the arm joints are unknown (NaN), objects sit at given constant poses.

Real recordings lose samples. Where a source made its time axis uniform anyway, the loss shows as
a position jump far faster than the recorded velocity. ``gaps`` decides what happens then:
``refuse`` (the default) names the line; ``trim`` keeps the longest stretch without a jump;
``retime`` keeps every sample and gives each jump the time the hand needed for it at its
recorded speed (marked in the header).
"""

from __future__ import annotations

import csv
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from dmpctl import __version__
from dmpctl.errors import DmpctlError
from dmpctl.fileio import MAX_CSV_BYTES, read_bytes
from dmpctl.task.recording import Recording
from dmpctl.task.schema import rpy_to_quat

REQUIRED = ("t", "x", "y", "z")
VELOCITY = ("vx", "vy", "vz")
GapPolicy = Literal["refuse", "trim", "retime"]


@dataclass
class CsvDemo:
    """The numbers of a demonstration CSV; ``lines[i]`` is the file line of sample ``i``."""

    path: Path
    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray | None
    lines: np.ndarray
    sha256: str = ""  # of the bytes parsed


def read_csv(path: str | Path) -> CsvDemo:
    """Parse a demonstration CSV, refusing anything malformed by file and line.

    Only a regular file of at most ``MAX_CSV_BYTES`` is read (a FIFO, a device or a directory is
    refused by name before it is opened)."""
    path = Path(path)
    data = read_bytes(path, "CSV file", MAX_CSV_BYTES)
    try:
        text = data.decode("utf-8-sig")  # tolerate a byte-order mark
    except UnicodeDecodeError:
        raise DmpctlError(f"{path}: not a text (UTF-8) CSV file") from None
    reader = csv.reader(text.splitlines())
    try:
        rows = [(number, row) for number, row in enumerate(reader, start=1) if row and any(c.strip() for c in row)]
    except csv.Error as error:
        raise DmpctlError(f"{path}:{reader.line_num}: not a CSV line ({error})") from None
    if not rows:
        raise DmpctlError(f"{path}:1: the CSV is empty (expected a header line: {','.join(REQUIRED + VELOCITY)})")
    header_line, header = rows[0]
    names = [name.strip().lower() for name in header]
    missing = [name for name in REQUIRED if name not in names]
    if missing:
        raise DmpctlError(
            f"{path}:{header_line}: the header names no column {', '.join(map(repr, missing))} "
            f"(found: {', '.join(names)}; expected {','.join(REQUIRED + VELOCITY)})"
        )
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise DmpctlError(f"{path}:{header_line}: column(s) {', '.join(duplicates)} appear twice in the header")
    has_velocity = all(name in names for name in VELOCITY)
    wanted = [names.index(name) for name in REQUIRED + (VELOCITY if has_velocity else ())]
    values = np.empty((len(rows) - 1, len(wanted)))
    lines = np.empty(len(rows) - 1, dtype=int)
    for i, (number, row) in enumerate(rows[1:]):
        if len(row) != len(names):
            raise DmpctlError(f"{path}:{number}: {len(row)} fields, the header has {len(names)}")
        for j, column in enumerate(wanted):
            try:
                values[i, j] = float(row[column])
            except ValueError:
                raise DmpctlError(f"{path}:{number}: column {names[column]!r}: {row[column].strip()!r} is not a number") from None
            if not math.isfinite(values[i, j]):
                raise DmpctlError(f"{path}:{number}: column {names[column]!r}: {row[column].strip()} is not a finite number")
        lines[i] = number
    if len(values) < 2:
        raise DmpctlError(f"{path}: only {len(values)} sample(s): a demonstration needs at least 2")
    steps = np.diff(values[:, 0])
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        raise DmpctlError(f"{path}:{lines[i]}: time does not increase ({values[i - 1, 0]:g} then {values[i, 0]:g} s)")
    return CsvDemo(path=path, t=values[:, 0], pos=values[:, 1:4], vel=values[:, 4:7] if has_velocity else None, lines=lines,
                   sha256=hashlib.sha256(data).hexdigest())


def find_gaps(demo: CsvDemo, max_speed: float = 2.0) -> np.ndarray:
    """Indices i where the step i -> i+1 is a jump: faster than ``max_speed`` (m/s) or, when the CSV
    has velocities, more than three times the faster recorded speed at its ends (plus 0.1 m/s)."""
    speeds = np.linalg.norm(np.diff(demo.pos, axis=0), axis=1) / np.diff(demo.t)
    jump = speeds > max_speed
    if demo.vel is not None:
        recorded = np.linalg.norm(demo.vel, axis=1)
        jump |= speeds > 3.0 * np.maximum(recorded[:-1], recorded[1:]) + 0.1
    return np.flatnonzero(jump)


def import_csv(
    path: str | Path,
    *,
    task: str,
    step: str,
    arm: str,
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
    hand: np.ndarray | None = None,
    hand_name: str = "open",
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0),
    objects: dict[str, tuple[float, ...]] | None = None,
    gaps: GapPolicy = "refuse",
    max_speed: float = 2.0,
) -> Recording:
    """A recording of ``task``/``arm``/``step`` from a CSV of positions.

    ``origin`` and ``rpy_deg`` place the CSV's frame in the world (p_world = origin + R p_csv);
    ``objects`` maps names to constant world poses (x, y, z, qw, qx, qy, qz).
    """
    demo = read_csv(path)
    gap_rows = find_gaps(demo, max_speed)
    t, pos, vel, lines = demo.t, demo.pos, demo.vel, demo.lines
    notes: list[dict] = []
    if gap_rows.size and gaps == "refuse":
        i = int(gap_rows[0])
        distance = float(np.linalg.norm(pos[i + 1] - pos[i]))
        raise DmpctlError(
            f"{demo.path}:{lines[i + 1]}: the position jumps {distance * 1e3:.0f} mm from the line before in "
            f"{(t[i + 1] - t[i]) * 1e3:.1f} ms: samples are missing here ({gap_rows.size} jump(s) in all); "
            "use --gaps trim to keep the longest stretch without a jump, or --gaps retime"
        )
    if gap_rows.size and gaps == "trim":
        bounds = np.concatenate([[0], gap_rows + 1, [len(t)]])
        longest = int(np.argmax(np.diff(bounds)))
        start, stop = int(bounds[longest]), int(bounds[longest + 1])
        if stop - start < 2:
            raise DmpctlError(f"{demo.path}: no two consecutive samples without a jump: nothing to import")
        notes = [{"kept_lines": [int(lines[start]), int(lines[stop - 1])], "dropped_samples": int(len(t) - (stop - start))}]
        t, pos, lines = t[start:stop] - t[start], pos[start:stop], lines[start:stop]
        vel = None if vel is None else vel[start:stop]
    elif gap_rows.size and gaps == "retime":
        t = t.copy()
        for i in gap_rows:
            distance = float(np.linalg.norm(pos[i + 1] - pos[i]))
            speed = float(np.mean(np.linalg.norm(vel[i : i + 2], axis=1))) if vel is not None else 0.0
            needed = distance / max(speed, 0.05)  # a hand moving at least 5 cm/s
            inserted = max(needed - (t[i + 1] - t[i]), 0.0)
            t[i + 1 :] += inserted
            notes.append({"line": int(lines[i + 1]), "jump_m": round(distance, 6), "inserted_s": round(float(inserted), 6)})

    rotation = _rotation(rpy_deg)
    world_pos = np.asarray(origin, dtype=float) + pos @ rotation.T
    unit = np.asarray(quat, dtype=float)
    norm = float(np.linalg.norm(unit))
    if abs(norm - 1.0) > 0.01:
        raise DmpctlError(f"--quat {list(quat)} is not a unit quaternion (norm {norm:.3f})")
    n = len(t)
    object_names = tuple(objects or {})
    object_poses = np.empty((n, len(object_names), 7))
    for k, name in enumerate(object_names):
        assert objects is not None  # object_names is empty without objects
        object_poses[:, k] = np.asarray(objects[name], dtype=float)
    hand_q = np.zeros(15) if hand is None else np.asarray(hand, dtype=float)
    filled = {
        "tcp_quat": f"constant {', '.join(f'{c:g}' for c in unit / norm)} (orientation not in the CSV)",
        "hand_q": f"constant hand shape {hand_name!r} (fingers not in the CSV)",
    }
    if object_names:
        filled["objects"] = "constant poses given when importing (objects not in the CSV)"
    sha256 = demo.sha256 or hashlib.sha256(read_bytes(demo.path, "CSV file", MAX_CSV_BYTES)).hexdigest()
    extra = {
        "csv": {"file": demo.path.name, "sha256": sha256, "lines": [int(lines[0]), int(lines[-1])]},
        "frame": {"origin": list(map(float, origin)), "rpy_deg": list(map(float, rpy_deg))},
        "gaps": {"policy": gaps, "found": int(gap_rows.size), "details": notes},
    }
    recording = Recording(
        task=task,
        step=step,
        arm=arm,
        t=t,
        arm_q=np.full((n, 7), np.nan),
        hand_q=np.tile(hand_q, (n, 1)),
        tcp_pos=world_pos,
        tcp_quat=np.tile(unit / norm, (n, 1)),
        objects=object_poses,
        object_names=object_names,
        rate_hz=1.0 / float(np.median(np.diff(t))),
        source="imported",
        created_by=f"dmpctl {__version__} import",
        filled=filled,
        unknown=("arm_q",),
        extra=extra,
    )
    recording.validate(str(demo.path))
    return recording


def _rotation(rpy_deg: tuple[float, float, float]) -> np.ndarray:
    w, x, y, z = rpy_to_quat(rpy_deg)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
