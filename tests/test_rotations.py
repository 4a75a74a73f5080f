"""Quaternion maths (w, x, y, z): products, log/exp, sign continuity, Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

from dmpctl.maths import (
    angular_velocity_from_quats,
    canonical,
    left_jacobian,
    left_jacobian_inverse,
    make_sign_continuous,
    matrix_from_quat,
    quat_angle,
    quat_conjugate,
    quat_exp,
    quat_from_matrix,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_slerp,
)


def random_rotvecs(n: int, seed: int = 0, max_angle: float = np.pi) -> np.ndarray:
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * rng.uniform(0, max_angle, (n, 1))


def test_exp_log_round_trip_including_tiny_angles() -> None:
    r = np.vstack((random_rotvecs(200), [[0, 0, 0], [1e-9, 0, 0], [0, -3e-7, 1e-8]]))
    q = quat_exp(r)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    assert np.allclose(quat_log(q), r, atol=1e-12)


def test_log_keeps_sign_so_negative_hemisphere_gives_angles_beyond_pi() -> None:
    r = np.array([0.0, 0.0, 0.5])
    beyond = quat_log(-quat_exp(r))  # same rotation, other sign: angle 2 pi - 0.5 about -z
    assert np.isclose(np.linalg.norm(beyond), 2 * np.pi - 0.5)
    assert np.allclose(quat_exp(beyond), -quat_exp(r))
    assert np.allclose(quat_log(canonical(-quat_exp(r))), r)


def test_product_matches_rotation_matrices() -> None:
    a, b = quat_exp(random_rotvecs(50, 1)), quat_exp(random_rotvecs(50, 2))
    assert np.allclose(matrix_from_quat(quat_multiply(a, b)), matrix_from_quat(a) @ matrix_from_quat(b), atol=1e-12)
    identity = quat_multiply(a, quat_conjugate(a))
    assert np.allclose(identity, [1, 0, 0, 0], atol=1e-15)


def test_matrix_round_trip_near_half_turn() -> None:
    r = np.vstack((random_rotvecs(100, 3), [[np.pi, 0, 0], [0, np.pi - 1e-9, 0]]))
    q = canonical(quat_exp(r))
    back = quat_from_matrix(matrix_from_quat(q))
    assert np.all(quat_angle(back, q) < 1e-7)


def test_sign_continuity_repairs_random_flips() -> None:
    t = np.linspace(0, 1, 300)
    q = quat_exp(np.c_[2 * t, np.sin(3 * t), -t])
    signs = np.where(np.random.default_rng(4).random(len(t)) < 0.5, -1.0, 1.0)
    fixed = make_sign_continuous(q * signs[:, None])
    assert np.all(np.einsum("ij,ij->i", fixed[1:], fixed[:-1]) > 0)
    assert np.allclose(fixed, q) or np.allclose(fixed, -q)
    end = make_sign_continuous(q * signs[:, None], anchor="end")
    assert end[-1, 0] >= 0 and np.allclose(np.abs(np.einsum("ij,ij->i", end, q)), 1.0)


def test_left_jacobian_maps_rotvec_rate_to_angular_velocity() -> None:
    r = random_rotvecs(20, 5, max_angle=3.0)
    rdot = np.random.default_rng(6).normal(size=(20, 3))
    h = 1e-6
    q1, q0 = quat_exp(r + h * rdot), quat_exp(r - h * rdot)
    omega_numeric = quat_log(canonical(quat_multiply(q1, quat_conjugate(q0)))) / (2 * h)
    omega = np.einsum("nij,nj->ni", left_jacobian(r), rdot)
    assert np.allclose(omega, omega_numeric, atol=1e-6)
    assert np.allclose(left_jacobian_inverse(r) @ left_jacobian(r), np.eye(3), atol=1e-10)
    assert np.allclose(left_jacobian(np.zeros(3)), np.eye(3))


def test_angle_is_accurate_for_tiny_differences() -> None:
    q = quat_exp(np.array([0.3, 0.2, -0.1]))
    tiny = quat_multiply(quat_exp(np.array([1e-9, 0, 0])), q)
    assert np.isclose(quat_angle(tiny, q), 1e-9, rtol=1e-5)
    assert np.isclose(quat_angle(-tiny, q), 1e-9, rtol=1e-5)


def test_slerp_endpoints_and_midpoint() -> None:
    a = quat_exp(np.array([0.0, 0.0, 0.2]))
    b = quat_exp(np.array([0.0, 0.0, 1.2]))
    assert np.allclose(quat_slerp(a, b, 0.0), a)
    assert np.allclose(quat_slerp(a, b, 1.0), b)
    assert np.allclose(quat_slerp(a, -b, 0.5), quat_exp(np.array([0.0, 0.0, 0.7])))


def test_angular_velocity_from_samples() -> None:
    t = np.linspace(0, 1, 1001)
    q = quat_exp(np.c_[0.5 * t, 0 * t, 0 * t])
    assert np.allclose(angular_velocity_from_quats(t, q), [0.5, 0, 0], atol=1e-9)


def test_normalize_refuses_zero() -> None:
    with pytest.raises(ValueError, match="zero"):
        quat_normalize(np.zeros(4))
