"""Safety bounds of the control loop and the stop events it raises.

A stop never resets anything: the arm switches to holding its current pose (fingers keep their
targets, so a held knife stays held) and the event says which arm, when and why.
"""

from __future__ import annotations

from dataclasses import dataclass

from dmpctl.errors import SimulationDiverged

__all__ = ["SafetyEvent", "SafetyLimits", "SimulationDiverged"]


@dataclass
class SafetyLimits:
    """Bounds beyond which an arm stops and holds."""

    #: Cartesian tracking error, m and rad (a target the arm cannot reach).
    max_position_error: float = 0.10
    max_orientation_error: float = 0.6
    #: Joint-space tracking error of ``GoToPosture``, rad.
    max_joint_error: float = 0.35
    #: External force on the arm and hand estimated at the TCP from the constraint forces, N.
    max_contact_force: float = 80.0
    #: Joint speed as a multiple of the velocity limit (the loop brakes from 90 % on).
    max_velocity_ratio: float = 1.1


@dataclass(frozen=True)
class SafetyEvent:
    """One safety stop: which arm, simulated time, why."""

    side: str
    time: float
    reason: str

    def __str__(self) -> str:
        return f"safety stop of the {self.side} arm at t = {self.time:.3f} s: {self.reason}"
