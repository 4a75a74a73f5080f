"""Dynamical movement primitives, pure numpy (no MuJoCo, no YAML).

- :class:`DMP`: discrete DMP over D dimensions (the paper's eqs. 1-6), learned from one or
  several demonstrations, rolled out loop-free or stepped per tick (with phase stopping).
- :class:`QuaternionDMP`: orientation, ``so3`` (default) or the paper's ``components`` mode.
- :class:`PoseDMP`: the paper's per-arm primitive (position, orientation, finger joints).
- :class:`RhythmicDMP`: periodic primitive learned from one period.
- :func:`save` / :func:`load`: versioned ``.npz`` files (see :mod:`dmpctl.dmp.io`).
"""

from dmpctl.dmp._checks import DemonstrationWarning, find_jumps
from dmpctl.dmp.discrete import DMP, Trajectory
from dmpctl.dmp.io import load, save
from dmpctl.dmp.pose import PoseDMP, PoseTrajectory
from dmpctl.dmp.quaternion import QuaternionDMP, QuaternionTrajectory
from dmpctl.dmp.rhythmic import RhythmicDMP

__all__ = [
    "DMP",
    "DemonstrationWarning",
    "PoseDMP",
    "PoseTrajectory",
    "QuaternionDMP",
    "QuaternionTrajectory",
    "RhythmicDMP",
    "Trajectory",
    "find_jumps",
    "load",
    "save",
]
