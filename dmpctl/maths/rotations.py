"""Unit quaternions (w, x, y, z) and rotation vectors, vectorized over leading axes.

Conventions (as MuJoCo): a quaternion is ``(w, x, y, z)``; the product ``quat_multiply(a, b)``
applies ``b`` first, then ``a``; a rotation vector ``r`` is ``angle * axis`` and equals
``2 log(q)``. All functions accept arrays of shape ``(..., 4)`` / ``(..., 3)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Below this angle (rad) the series expansions are used: they are exact to float precision.
_SMALL_ANGLE = 1e-6


def quat_multiply(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product ``a * b`` (rotation ``b`` then ``a``)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> NDArray[np.float64]:
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def quat_normalize(q: ArrayLike) -> NDArray[np.float64]:
    """Scale to unit norm; a zero or non-finite quaternion is refused (it is no rotation)."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(norm)) or np.any(norm < 1e-12):
        raise ValueError("cannot normalize a zero or non-finite quaternion")
    return q / norm


def quat_exp(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion of a rotation vector (``exp(r / 2)``); any angle, also beyond pi."""
    r = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < _SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    # sin(a/2)/a, with its series 1/2 - a^2/48 near zero
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate((np.cos(half), k * r), axis=-1)


def quat_log(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector ``2 log(q)`` of a unit quaternion.

    The sign of ``q`` is respected: for ``w < 0`` the angle lies in (pi, 2 pi], which keeps a
    sign-continuous sequence continuous in rotation-vector space. Use ``quat_log(canonical(q))``
    for the shortest rotation vector (angle in [0, pi]).
    """
    q = np.asarray(q, dtype=float)
    w = np.clip(q[..., :1], -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 0.5 * _SMALL_ANGLE
    safe = np.where(small, 1.0, s)
    # angle / s, with its series 2/w (1 + s^2 ...) near s = 0 (w = +-1 there)
    k = np.where(small, 2.0 / np.where(np.abs(w) < 0.5, 1.0, w), angle / safe)
    return k * v


def canonical(q: ArrayLike) -> NDArray[np.float64]:
    """The representative with ``w >= 0`` (q and -q are one rotation)."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., :1] < 0.0, -q, q)


def make_sign_continuous(quats: ArrayLike, anchor: str = "start") -> NDArray[np.float64]:
    """Flip signs so consecutive quaternions of a sequence ``(n, 4)`` lie in one hemisphere.

    ``anchor="start"`` keeps the first sample's sign; ``"end"`` keeps the last one's sign
    with ``w >= 0``. Vectorized: the sign of sample k is the product of the signs of all
    consecutive dot products up to k.
    """
    q = np.asarray(quats, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"quaternions must have shape (n, 4), got {q.shape}")
    if anchor == "end":
        return make_sign_continuous(canonical(q[::-1]), "start")[::-1].copy()
    if anchor != "start":
        raise ValueError(f"anchor must be 'start' or 'end', got {anchor!r}")
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.concatenate(([1.0], np.cumprod(np.where(dots < 0.0, -1.0, 1.0))))
    return q * flips[:, None]


def quat_angle(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Rotation angle in [0, pi] between two orientations (sign-invariant, accurate near 0)."""
    rel = quat_multiply(quat_normalize(a), quat_conjugate(quat_normalize(b)))
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def quat_slerp(a: ArrayLike, b: ArrayLike, s: ArrayLike) -> NDArray[np.float64]:
    """Spherical interpolation from ``a`` (s = 0) to ``b`` (s = 1) along the shorter arc."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    s = np.asarray(s, dtype=float)[..., None]
    delta = canonical(quat_multiply(b, quat_conjugate(a)))
    return quat_multiply(quat_exp(s * quat_log(delta)), a)


def skew(v: ArrayLike) -> NDArray[np.float64]:
    """Cross-product matrices ``[v]x`` of shape (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    zero = np.zeros(v.shape[:-1])
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        (
            np.stack((zero, -z, y), axis=-1),
            np.stack((z, zero, -x), axis=-1),
            np.stack((-y, x, zero), axis=-1),
        ),
        axis=-2,
    )


def _jacobian_coefficients(r: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    angle = np.linalg.norm(r, axis=-1)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - angle**2 / 120.0, (safe - np.sin(safe)) / safe**3)
    return a, b


def left_jacobian(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Left Jacobian of SO(3): ``omega = J_l(r) dr/dt`` for ``R = exp([r]x)`` (world frame)."""
    r = np.asarray(rotvec, dtype=float)
    a, b = _jacobian_coefficients(r)
    k = skew(r)
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def left_jacobian_inverse(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`left_jacobian`: ``dr/dt = J_l(r)^-1 omega`` (angles below 2 pi)."""
    r = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(r, axis=-1)
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    c = np.where(
        small,
        1.0 / 12.0 + angle**2 / 720.0,
        1.0 / safe**2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.where(small, 1.0, np.sin(safe))),
    )
    k = skew(r)
    return np.eye(3) - 0.5 * k + c[..., None, None] * (k @ k)


def matrix_from_quat(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) of unit quaternions."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    return np.stack(
        (
            np.stack((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)), axis=-1),
            np.stack((2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)), axis=-1),
            np.stack((2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)), axis=-1),
        ),
        axis=-2,
    )


def quat_from_matrix(m: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternions (w >= 0) of rotation matrices (..., 3, 3), stable for every angle."""
    m = np.asarray(m, dtype=float)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Four candidate formulas; each is well conditioned where its denominator is largest.
    cands = np.stack(
        (
            np.stack((1 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]), -1),
            np.stack((m[..., 2, 1] - m[..., 1, 2], 1 + 2 * m[..., 0, 0] - trace, m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]), -1),
            np.stack((m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 + 2 * m[..., 1, 1] - trace, m[..., 1, 2] + m[..., 2, 1]), -1),
            np.stack((m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], 1 + 2 * m[..., 2, 2] - trace), -1),
        ),
        axis=-2,
    )
    diag = np.stack((1 + trace, 1 + 2 * m[..., 0, 0] - trace, 1 + 2 * m[..., 1, 1] - trace, 1 + 2 * m[..., 2, 2] - trace), -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return canonical(quat_normalize(q))


def angular_velocity_from_quats(t: ArrayLike, quats: ArrayLike) -> NDArray[np.float64]:
    """World-frame angular velocity of a sampled orientation path (central differences of the log)."""
    t = np.asarray(t, dtype=float)
    q = make_sign_continuous(quats)
    rel = quat_multiply(q[1:], quat_conjugate(q[:-1]))
    rates = quat_log(canonical(rel)) / np.diff(t)[:, None]
    omega = np.empty((len(t), 3))
    omega[0] = rates[0]
    omega[-1] = rates[-1]
    omega[1:-1] = 0.5 * (rates[1:] + rates[:-1])
    return omega


def carry_motion(position: ArrayLike, quaternion: ArrayLike, velocity: ArrayLike, offset_position: ArrayLike,
                 offset_quaternion: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The motion of a frame rigidly attached to a moving one (a knife in a hand): the attached
    frame sits at ``offset`` in the moving frame, so p' = p + R(q) o_p, q' = q ⊗ o_q, and it turns
    with the same angular velocity, v' = v + ω × (p' − p), ω' = ω. ``velocity`` (..., 6) is linear
    then angular, world-aligned; any leading shape (a single pose or a path)."""
    position = np.asarray(position, dtype=float)
    velocity = np.array(velocity, dtype=float, copy=True)
    moved = position + np.einsum("...ij,j->...i", matrix_from_quat(quaternion), np.asarray(offset_position, dtype=float))
    turned = quat_normalize(quat_multiply(quaternion, offset_quaternion))
    velocity[..., :3] += np.cross(velocity[..., 3:], moved - position)
    return moved, turned, velocity
