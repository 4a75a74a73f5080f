"""What learning a step yields: :class:`LearnedStep`, a step's primitive with what executing it
needs, its :class:`FitErrors` and the :class:`RecordingStamp` of the recording it came from.

:mod:`dmpctl.task.learning` makes them, :mod:`dmpctl.task.primitives_file` stores and reads
them, :mod:`dmpctl.task.staleness` tells whether they still belong to the task file and its
recordings. Also here: the limits both learning and reading a primitives file hold a step to
(:data:`MAX_DURATION`, the hand's range of a finger goal: :func:`fingers_outside`).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl import __version__
from dmpctl.dmp import PoseDMP
from dmpctl.errors import DataFileError
from dmpctl.fileio import MAX_RECORDING_BYTES, regular_file
from dmpctl.maths import quat_angle
from dmpctl.robot.contract import HAND_JOINTS
from dmpctl.task.frames import Pose
from dmpctl.task.recording import FINGER_HIGH, FINGER_LOW

N_FINGERS = len(HAND_JOINTS)
#: s: the longest a step's primitive may last (demonstration and rollout duration), the task
#: schema's longest execution ``duration``; taught steps last 10-18 s. A primitives file saying
#: more is refused on load (a rollout of it would take millions of samples), and so is learning
#: from a longer recording.
MAX_DURATION = 120.0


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
    taught_press: float = float("nan")  # N, not stored: the force the demonstration held at its end, when learned

    @property
    def name(self) -> str:
        return f"{self.arm}.{self.step}"

    @property
    def tool(self) -> str | None:
        """The held object whose pose the primitive is of (the step's ``tool``), or None: the TCP's."""
        return self.settings.get("tool")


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


def fingers_outside(values: np.ndarray, what: str) -> str | None:
    """Why finger values lie outside the hand's range widened by the largest finger offset (None: inside)."""
    outside = np.flatnonzero((values < FINGER_LOW) | (values > FINGER_HIGH))
    if outside.size == 0:
        return None
    k = int(outside[0])
    return (
        f"{what} of {HAND_JOINTS[k]} is {values[k]:.4g} rad, outside the hand's range "
        f"({FINGER_LOW[k]:.2f} to {FINGER_HIGH[k]:.2f} rad: the joint's range widened by the largest finger offset)"
    )
