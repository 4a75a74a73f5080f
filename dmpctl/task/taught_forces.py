"""Forces taught, not tuned: what the teacher pressed with, turned into the pose the robot aims at.

A taught press leaves no trace in the recorded pose: the palm stopped on the eggplant, the blade
on the uncut flesh, wherever the teacher pushed. The impedance controller presses only by aiming
*beyond* the contact, with the force of its spring, ``F = K (x_d − x)``. So a demonstration's
contact wrench ``F(t)`` (the hand's, :mod:`dmpctl.sim.contact_wrench`, recorded as
``hand_wrench``) says where the controller must aim to press the same way: at the *equilibrium
pose*

    x_eq(t) = x(t) + F(t) / K_t,        q_eq(t) = exp(τ(t) / K_r) ⊗ q(t),

the recorded pose displaced by the compliance of the arm that will execute it. A hand carrying
the eggplant aims its weight's worth higher, a palm pushing down aims lower. Two ways to use it
(``dmp.forces``):

- ``path``: the primitive is learned from the equilibrium path, so the whole force profile is
  learned (the press *during* a sawing stroke as well as at its end);
- ``goal``: the primitive is learned from the recorded path and only its goal moves to the
  equilibrium at the step's end (the force the teacher held still with: a learned goal offset).

The wrench is first smoothed by a zero-phase low-pass filter (:data:`CUTOFF_HZ`; contacts
chatter from one millisecond to the next: unfiltered, a 20 N spike of one sample would be a
2.5 cm jump of the path). A recording without ``hand_wrench`` (imported, older) is learned as it is.
Quasi-static: the arm's inertia and the controller's damping are not part of ``K``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dmpctl.maths import quat_exp, quat_multiply, quat_normalize

FORCE_MODES = ("path", "goal", "none")
#: Hz: cut-off of the filter applied to the recorded wrench. A press builds and eases over a
#: second or more (a sawing stroke lasts 2 s), but where one step ends and the next begins the
#: teacher lets go and takes hold again within 0.1 s: unfiltered, that step of the equilibrium
#: path is a jolt the next step's primitive replays (at 4 Hz, 5 of 50 random grasps lost the
#: eggplant at the lift; at 1 Hz none did, docs/taught_forces.md).
CUTOFF_HZ = 1.0
#: s: the end of a demonstration over which the held force is averaged (``goal`` mode).
HOLD_WINDOW = 0.3
#: N: a press below this is not reported (a resting contact's noise, a hand barely touching)
PRESS_SHOWN_N = 1.0


@dataclass(frozen=True)
class Compliance:
    """How far the executing arm's spring is stretched per newton: 1/K (translation, rotation)."""

    translational_stiffness: float  # N/m
    rotational_stiffness: float  # N·m/rad

    @classmethod
    def of_controller(cls) -> Compliance:
        """The Cartesian stiffness ``dmpctl run`` executes with (the controller's default gains)."""
        from dmpctl.sim.controller import CartesianGains

        gains = CartesianGains()
        return cls(float(gains.translational_stiffness), float(gains.rotational_stiffness))

    def as_list(self) -> list[float]:
        return [self.translational_stiffness, self.rotational_stiffness]


def smoothed_wrench(wrench: np.ndarray, rate_hz: float, cutoff_hz: float = CUTOFF_HZ) -> np.ndarray:
    """The (n, 6) wrench low-passed without delay (2nd-order Butterworth, forward and backward)."""
    from scipy.signal import butter, sosfiltfilt

    wrench = np.asarray(wrench, float)
    sos = butter(2, cutoff_hz, fs=rate_hz, output="sos")
    if len(wrench) <= 3 * (2 * len(sos) + 1):  # too short to filter: padding needs more samples
        return wrench.copy()
    return sosfiltfilt(sos, wrench, axis=0)


def equilibrium_path(position: np.ndarray, quaternion: np.ndarray, wrench: np.ndarray, compliance: Compliance) -> tuple[np.ndarray, np.ndarray]:
    """The poses (n, 3) and (n, 4) the controller must aim at to apply ``wrench`` (n, 6) where
    the hand was (``position``, ``quaternion``): the module docstring's formula, vectorized."""
    shift = wrench[:, :3] / compliance.translational_stiffness
    turn = quat_exp(wrench[:, 3:] / compliance.rotational_stiffness)
    return position + shift, quat_normalize(quat_multiply(turn, quaternion))


def held_wrench(wrench: np.ndarray, rate_hz: float) -> np.ndarray:
    """The wrench held over the demonstration's last :data:`HOLD_WINDOW` seconds (mean)."""
    n = max(1, int(round(HOLD_WINDOW * rate_hz)))
    return np.asarray(wrench, float)[-n:].mean(axis=0)


def held_press(wrench: np.ndarray, rate_hz: float) -> float:
    """How hard a recording ends pressing: the length of its force held at the end, N (the
    recorded force's mean: cheap, no filter, as ``dmpctl record`` prints it after each step)."""
    return float(np.linalg.norm(held_wrench(wrench, rate_hz)[:3]))
