"""Messages the 1 kHz control loop takes between ticks, as the paper's SL_robcom commands.

A caller (``dmpctl record``'s teaching, ``dmpctl run``'s execution, the knife-in-hand start, a
script) hands these small dataclasses to ``Simulation.submit``, which puts them on
``Simulation.commands`` (a ``queue.Queue``); the loop drains the queue at the start of a tick, so
a command never lands in the middle of a control computation. Results that take time (a
recording) are delivered through an optional ``concurrent.futures.Future`` in the command.
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from dmpctl.robot.contract import CONTROL_PERIOD  # every reference is sampled at it

if TYPE_CHECKING:
    from dmpctl.sim.controller import CartesianGains

__all__ = ["CONTROL_PERIOD", "ArmRecording", "Command", "ExecuteReference", "GoToPosture", "GravityCompensation",
           "Reference", "SetFingers", "Stop"]


@dataclass(frozen=True)
class Reference:
    """Desired motion of one arm sampled at 1 kHz: what a DMP rollout produces.

    position (N, 3) and quaternion (N, 4, wxyz) of the tool centre point in the world, its
    velocity (N, 6: linear then angular, world-aligned) and optionally the 15 finger joint
    positions (N, 15, contract order). Sample k is commanded at k ms after the command starts;
    after the last sample the arm holds the last pose at zero velocity.
    """

    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray | None = None
    fingers: np.ndarray | None = None

    def __post_init__(self) -> None:
        position = np.ascontiguousarray(self.position, dtype=float)
        quaternion = np.ascontiguousarray(self.quaternion, dtype=float)
        n = len(position)
        if n == 0 or position.shape != (n, 3) or quaternion.shape != (n, 4):
            raise ValueError(
                f"a reference needs position (N, 3) and quaternion (N, 4) with N > 0, "
                f"got {position.shape} and {quaternion.shape}"
            )
        norms = np.linalg.norm(quaternion, axis=1, keepdims=True)
        if np.any(norms < 1e-9):
            raise ValueError("a reference quaternion has (near) zero norm")
        quaternion = quaternion / norms  # DMP rollouts need not stay unit (paper, section 5.2)
        if self.velocity is None:
            velocity = np.zeros((n, 6))
        else:
            velocity = np.ascontiguousarray(self.velocity, dtype=float)
            if velocity.shape != (n, 6):
                raise ValueError(f"reference velocity must be ({n}, 6), got {velocity.shape}")
        fingers = None
        if self.fingers is not None:
            fingers = np.ascontiguousarray(self.fingers, dtype=float)
            if fingers.shape != (n, 15):
                raise ValueError(f"reference fingers must be ({n}, 15), got {fingers.shape}")
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "quaternion", quaternion)
        object.__setattr__(self, "velocity", velocity)
        object.__setattr__(self, "fingers", fingers)

    def __len__(self) -> int:
        return len(self.position)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, s."""
        return (len(self) - 1) * CONTROL_PERIOD


@dataclass
class ArmRecording:
    """What one arm did at 1 kHz: time, joints, tool centre point and fingers."""

    time: np.ndarray  # (N,)
    joint_position: np.ndarray  # (N, 7)
    joint_velocity: np.ndarray  # (N, 7)
    tcp_position: np.ndarray  # (N, 3)
    tcp_quaternion: np.ndarray  # (N, 4) wxyz
    tcp_velocity: np.ndarray  # (N, 6)
    fingers: np.ndarray  # (N, 15)
    side: str = ""

    def __len__(self) -> int:
        return len(self.time)


# --- commands ---------------------------------------------------------------------------------


@dataclass
class GoToPosture:
    """Move one arm in joint space (minimum jerk, joint impedance) to a posture and hold it."""

    side: str
    arm: np.ndarray  # (7,) joint positions, rad
    fingers: np.ndarray | None = None  # (15,) finger joint positions, rad
    duration: float = 3.0


@dataclass
class GravityCompensation:
    """Gravity compensation for kinesthetic teaching, recording at 1 kHz until ``Stop``.

    ``result`` receives the ``ArmRecording`` when the teaching ends.
    """

    side: str
    record: bool = True
    result: Future | None = field(default=None, repr=False)


@dataclass
class ExecuteReference:
    """Track a 1 kHz reference under Cartesian impedance (fingers under joint impedance).

    ``nullspace_posture`` (7,) is the posture the redundancy resolves toward (default: the
    posture at the start). ``record`` delivers a ``ArmRecording`` to ``result`` at the end.
    ``gains`` optionally replaces the arm's Cartesian gains for this reference.
    """

    side: str
    reference: Reference
    nullspace_posture: np.ndarray | None = None
    record: bool = False
    result: Future | None = field(default=None, repr=False)
    gains: CartesianGains | None = None


@dataclass
class SetFingers:
    """Move one hand's 15 finger joints (minimum jerk) to a target and hold it there."""

    side: str
    fingers: np.ndarray  # (15,)
    duration: float = 0.5


@dataclass
class Stop:
    """Stop the arm (both when ``side`` is None): hold the current pose, end any recording."""

    side: str | None = None


Command = GoToPosture | GravityCompensation | ExecuteReference | SetFingers | Stop
