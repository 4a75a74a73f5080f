"""The arms' control law written once, in plain numpy: the reference the 1 kHz loop is tested against.

The loop (``dmpctl.sim.controller``) computes the same torques in a layout made for speed (one
matrix G per arm, rebuilt every ``dynamics_period`` ticks, and a compiled kernel τ = G z); this
module states the law the way a textbook does, one formula a line, for one arm at a time. Nothing
in the loop calls it: ``tests/test_impedance_law.py`` checks the loop against it on random gains
and states, and checks it against cases computed by hand.

Symbols (one arm, n = 7 joints; task space [linear 3, angular 3], world frame):

- q, q̇: joint positions and velocities; p, quat, v: TCP position, orientation (unit
  quaternion, w x y z) and twist [ṗ, ω];
- J (6 × n): the TCP Jacobian [J_p; J_r]; M⁻¹ (n × n): the arm's block of the inverse mass matrix
  of the whole tree (the hand's inertia counts);
- Λ = (J M⁻¹ Jᵀ + ε I)⁻¹ the operational-space inertia (ε = 1e-6 regularizes singular postures),
  J̄ = M⁻¹ Jᵀ Λ the dynamically consistent inverse, N = I − Jᵀ J̄ᵀ the null-space projector;
- bias: gravity + Coriolis torques (MuJoCo's ``qfrc_bias``) minus what the model compensates
  itself (``qfrc_gravcomp``, the fingers' weight).

Per arm, one of three modes, then the velocity barrier on top:

- Cartesian impedance with a posture task in the null space:
      e = [p_d − p, 2 sign(w) vec(quat_d ⊗ quat⁻¹)],   D = 2ζ √(K Λ_ii)   (per task axis),
      τ = Jᵀ [K e + D (v_d − v)] + N [K_n (q_n − q) − D_n q̇] + bias;
- joint impedance (``GoToPosture``): τ = K_j (q_d − q) + D_j (q̇_d − q̇) + bias;
- gravity compensation (teaching): τ = bias − D_g q̇;
- velocity barrier: τ ← τ − β (q̇ − clip(q̇, −q̇_s, q̇_s)), q̇_s = margin · limit; the fingers
  (servos run by the hand: K_f (target − q) − D_f q̇) brake through their targets:
  target ← target − (β_f / K_f) (q̇ − clip(q̇, −q̇_s, q̇_s)).

The wrench the safety monitor watches (not part of τ): F = a J̄ᵀ τ_c + (1 − a) F_prev, the
constraint torques of the last step seen at the TCP, low-pass filtered (a = dt / 10 ms).
"""

from __future__ import annotations

import numpy as np

#: ε of Λ = (J M⁻¹ Jᵀ + ε I)⁻¹.
REGULARIZATION = 1e-6


def quaternion_product(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """p ⊗ r (Hamilton, w x y z): [p_w r_w − p_v · r_v, p_w r_v + r_w p_v + p_v × r_v]."""
    pw, pv = p[0], np.asarray(p[1:])
    rw, rv = r[0], np.asarray(r[1:])
    return np.r_[pw * rw - pv @ rv, pw * rv + rw * pv + np.cross(pv, rv)]


def orientation_error(quat_d: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """e_rot = 2 sign(w) vec(quat_d ⊗ quat⁻¹): world-aligned, 2 sin(θ/2) n for a rotation by θ
    about n from quat to quat_d (≈ θ n), the same for either sign of either quaternion."""
    conjugate = np.r_[quat[0], -np.asarray(quat[1:])]  # quat⁻¹ of a unit quaternion
    error = quaternion_product(quat_d, conjugate)
    return np.copysign(2.0, error[0]) * error[1:]


def pose_error(p_d: np.ndarray, quat_d: np.ndarray, p: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """e = [p_d − p, e_rot] (the rows of J: linear, then angular)."""
    return np.r_[np.asarray(p_d) - p, orientation_error(quat_d, quat)]


def operational_space(J: np.ndarray, M_inv: np.ndarray,
                      regularization: float = REGULARIZATION) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Λ = (J M⁻¹ Jᵀ + ε I)⁻¹, J̄ = M⁻¹ Jᵀ Λ, N = I − Jᵀ J̄ᵀ."""
    m, n = J.shape
    Lambda = np.linalg.inv(J @ M_inv @ J.T + regularization * np.eye(m))
    J_bar = M_inv @ J.T @ Lambda
    N = np.eye(n) - J.T @ J_bar.T
    return Lambda, J_bar, N


def cartesian_damping(K: np.ndarray, Lambda: np.ndarray, zeta: float) -> np.ndarray:
    """D = 2ζ √(K Λ_ii): the damping ratio ζ along each task axis, at the axis' own inertia."""
    return 2.0 * zeta * np.sqrt(K * np.diag(Lambda))


def cartesian_impedance_torque(J: np.ndarray, M_inv: np.ndarray, q: np.ndarray, qd: np.ndarray,
                               x_err: np.ndarray, v_d: np.ndarray, v: np.ndarray, K: np.ndarray,
                               zeta: float, K_null: float, D_null: float, q_null: np.ndarray,
                               bias: np.ndarray, regularization: float = REGULARIZATION) -> np.ndarray:
    """τ = Jᵀ [K e + D (v_d − v)] + N [K_n (q_n − q) − D_n q̇] + bias, D = 2ζ √(K Λ_ii).

    ``x_err`` is e = [p_d − p, e_rot] (``pose_error``), ``K`` the task stiffness per axis
    [K_t, K_t, K_t, K_r, K_r, K_r], ``zeta`` the damping ratio ζ, ``K_null``/``D_null`` the posture
    task's gains (scalars or per joint) toward ``q_null``.
    """
    Lambda, _, N = operational_space(J, M_inv, regularization)
    D = cartesian_damping(K, Lambda, zeta)
    wrench = K * x_err + D * (v_d - v)  # the task-space spring and damper, [force, moment]
    posture = K_null * (q_null - q) - D_null * qd  # the posture task's joint torques
    return J.T @ wrench + N @ posture + bias


def joint_impedance_torque(q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
                           K_j: np.ndarray, D_j: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """τ = K_j (q_d − q) + D_j (q̇_d − q̇) + bias."""
    return K_j * (q_d - q) + D_j * (qd_d - qd) + bias


def gravity_compensation_torque(qd: np.ndarray, D_g: float, bias: np.ndarray) -> np.ndarray:
    """τ = bias − D_g q̇: the arm carries itself and yields to a push, with a little friction."""
    return bias - D_g * qd


def velocity_excess(qd: np.ndarray, qd_soft: np.ndarray) -> np.ndarray:
    """q̇ − clip(q̇, −q̇_s, q̇_s): how far each speed is beyond its barrier's onset (0 within)."""
    return qd - np.clip(qd, -qd_soft, qd_soft)


def velocity_barrier_torque(qd: np.ndarray, qd_soft: np.ndarray, beta: float) -> np.ndarray:
    """−β (q̇ − clip(q̇, −q̇_s, q̇_s)): a damper that acts only beyond q̇_s."""
    return -beta * velocity_excess(qd, qd_soft)


def finger_servo_targets(target: np.ndarray, finger_qd: np.ndarray, qd_soft: np.ndarray,
                         beta: float, K_f: float) -> np.ndarray:
    """target − (β_f / K_f)(q̇ − clip(q̇, −q̇_s, q̇_s)): the barrier's torque −β_f · excess through a
    servo K_f (target − q) − D_f q̇ (unchanged targets when the servos have no stiffness)."""
    if K_f <= 0:
        return np.array(target, float)
    return target - (beta / K_f) * velocity_excess(finger_qd, qd_soft)


def filtered_wrench(J_bar: np.ndarray, tau_c: np.ndarray, previous: np.ndarray, a: float) -> np.ndarray:
    """F = a J̄ᵀ τ_c + (1 − a) F_prev: constraint torques seen at the TCP, low-pass filtered."""
    return a * (J_bar.T @ tau_c) + (1.0 - a) * previous


def arm_torque(mode: str, *, J: np.ndarray, M_inv: np.ndarray, bias: np.ndarray, q: np.ndarray,
               qd: np.ndarray, x_err: np.ndarray, v: np.ndarray, v_d: np.ndarray, q_t: np.ndarray,
               qd_t: np.ndarray, K: np.ndarray, zeta: float, K_null: float, D_null: float,
               K_j: np.ndarray, D_j: np.ndarray, D_g: float, qd_soft: np.ndarray, beta: float,
               regularization: float = REGULARIZATION) -> np.ndarray:
    """One arm's torque in ``mode`` ("cartesian", "joint", "gravity_compensation", or an
    ``ArmMode``), with the velocity barrier: the whole law of a tick in one place.

    ``q_t`` is the posture target (the null-space posture q_n in Cartesian mode, q_d in joint
    mode), ``qd_t`` the joint velocity target q̇_d (joint mode only).
    """
    mode = getattr(mode, "value", mode)
    if mode == "cartesian":
        tau = cartesian_impedance_torque(J, M_inv, q, qd, x_err, v_d, v, K, zeta, K_null, D_null, q_t, bias,
                                         regularization)
    elif mode == "joint":
        tau = joint_impedance_torque(q, qd, q_t, qd_t, K_j, D_j, bias)
    elif mode == "gravity_compensation":
        tau = gravity_compensation_torque(qd, D_g, bias)
    else:
        raise ValueError(f"unknown arm mode {mode!r}")
    return tau + velocity_barrier_torque(qd, qd_soft, beta)
