"""Scripted 1 kHz references (minimum-jerk segments) for tests and set-up motions.

The DMPs produce references of the same shape; these stand in for them where a motion is
scripted rather than taught.
"""

from __future__ import annotations

import numpy as np

from dmpctl.sim.commands import CONTROL_PERIOD, Reference


def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Quaternions along the shortest arc at phases s, the arc's world axis and angle."""
    q0 = q0 / np.linalg.norm(q0)
    q1 = q1 / np.linalg.norm(q1)
    if q0 @ q1 < 0:
        q1 = -q1
    # relative rotation r = q1 ⊗ q0⁻¹ (world frame)
    w0, v0 = q0[0], q0[1:]
    w1, v1 = q1[0], q1[1:]
    rw = w1 * w0 + v1 @ v0
    rv = w0 * v1 - w1 * v0 - np.cross(v1, v0)
    angle = 2.0 * np.arctan2(np.linalg.norm(rv), rw)
    axis = rv / np.linalg.norm(rv) if np.linalg.norm(rv) > 1e-12 else np.array([1.0, 0.0, 0.0])
    half = 0.5 * angle * s
    dq = np.column_stack([np.cos(half), np.sin(half)[:, None] * axis])  # (N, 4)
    # dq ⊗ q0
    w, v = dq[:, 0], dq[:, 1:]
    out = np.empty((len(s), 4))
    out[:, 0] = w * w0 - v @ v0
    out[:, 1:] = w[:, None] * v0 + w0 * v + np.cross(v, v0)
    return out, axis, angle


def minimum_jerk_reference(
    start_position: np.ndarray, start_quaternion: np.ndarray,
    goal_position: np.ndarray, goal_quaternion: np.ndarray, duration: float,
    start_fingers: np.ndarray | None = None, goal_fingers: np.ndarray | None = None,
) -> Reference:
    """A straight, minimum-jerk TCP move with slerped orientation, velocities included."""
    if duration <= 0:
        raise ValueError("a reference needs a positive duration")
    n = int(round(duration / CONTROL_PERIOD)) + 1
    tau = np.linspace(0.0, 1.0, n)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / duration
    p0, p1 = np.asarray(start_position, float), np.asarray(goal_position, float)
    position = p0 + s[:, None] * (p1 - p0)
    quaternion, axis, angle = _slerp(np.asarray(start_quaternion, float), np.asarray(goal_quaternion, float), s)
    velocity = np.column_stack([ds[:, None] * (p1 - p0), (ds * angle)[:, None] * axis])
    fingers = None
    if goal_fingers is not None:
        f0 = np.asarray(goal_fingers if start_fingers is None else start_fingers, float)
        fingers = f0 + s[:, None] * (np.asarray(goal_fingers, float) - f0)
    return Reference(position, quaternion, velocity, fingers)


def concatenate(references: list[Reference]) -> Reference:
    """Join references end to end (each starts where the previous one ends)."""
    with_fingers = [r.fingers is not None for r in references]
    if any(with_fingers) and not all(with_fingers):
        raise ValueError("either all references carry finger targets or none does")
    return Reference(
        np.concatenate([r.position for r in references]),
        np.concatenate([r.quaternion for r in references]),
        np.concatenate([r.velocity for r in references]),
        np.concatenate([r.fingers for r in references]) if all(with_fingers) else None,
    )
