"""The 1 kHz low-gain impedance controller of both arms and hands (paper, section 5.1).

Per arm, one of three modes:
- gravity compensation (kinesthetic teaching): τ = bias − D_g q̇, the arm yields and stays;
- Cartesian impedance toward a desired TCP pose and velocity, with a posture task in the
  dynamically consistent null space:
  τ = Jᵀ[K e + D (v_d − v)] + (I − Jᵀ J̄ᵀ)(K_n (q_n − q) − D_n q̇) + bias,
  D = 2ζ √(K Λ_ii), Λ = (J M⁻¹ Jᵀ)⁻¹, J̄ = M⁻¹ Jᵀ Λ, orientation error from the quaternion
  difference (world-aligned axis-angle);
- joint impedance (``GoToPosture``): τ = K_j (q_d − q) + D_j (q̇_d − q̇) + bias.
The 15 finger DoF of each hand are always under joint impedance.

Kinematics and dynamics come from MuJoCo's own forward pass of the same tick (``mj_step1``
computes positions, Jacobian inputs, the mass matrix and the bias forces anyway), so a tick does
one kinematics update and no second model (Pinocchio agrees with it to ~1e-13, see the robot's
consistency test). ``bias`` is ``qfrc_bias`` (gravity + Coriolis), minus whatever the model
already compensates passively through ``gravcomp``: never both.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from dmpctl.sim.robot_index import RobotIndex
from dmpctl.sim.safety import SafetyEvent, SafetyLimits


_INV_SQRT3 = 1.0 / np.sqrt(3.0)


def _quaternion_error_tensor() -> np.ndarray:
    """(16, 4) matrix T with (p ⊗ q⁻¹) = outer(p, q).ravel() @ T for unit quaternions (wxyz)."""
    # r = p ⊗ c with c = conj(q): r_k = sum_ij C[k, i, j] p_i c_j.
    C = np.zeros((4, 4, 4))
    for i, j, k, sign in [(0, 0, 0, 1), (1, 1, 0, -1), (2, 2, 0, -1), (3, 3, 0, -1),
                          (0, 1, 1, 1), (1, 0, 1, 1), (2, 3, 1, 1), (3, 2, 1, -1),
                          (0, 2, 2, 1), (1, 3, 2, -1), (2, 0, 2, 1), (3, 1, 2, 1),
                          (0, 3, 3, 1), (1, 2, 3, 1), (2, 1, 3, -1), (3, 0, 3, 1)]:
        C[k, i, j] = sign
    C *= np.array([1.0, -1.0, -1.0, -1.0])[None, None, :]  # conjugate the second factor
    return C.reshape(4, 16).T.copy()


_QUAT_ERROR_TENSOR = _quaternion_error_tensor()


class ArmMode(enum.Enum):
    GRAVITY_COMPENSATION = "gravity_compensation"
    CARTESIAN = "cartesian"
    JOINT = "joint"


@dataclass
class CartesianGains:
    """Low-gain Cartesian impedance (a few hundred to 1000 N/m, 30–80 N·m/rad)."""

    translational_stiffness: float = 800.0  # N/m
    rotational_stiffness: float = 50.0  # N·m/rad
    damping_ratio: float = 0.8
    nullspace_stiffness: float = 10.0  # N·m/rad
    nullspace_damping: float = 2.0  # N·m·s/rad

    def stiffness_vector(self) -> np.ndarray:
        return np.r_[np.full(3, self.translational_stiffness), np.full(3, self.rotational_stiffness)]


@dataclass
class JointGains:
    """Joint impedance of the arm for posture moves."""

    stiffness: np.ndarray = field(default_factory=lambda: np.array([300.0, 300.0, 200.0, 200.0, 100.0, 50.0, 50.0]))
    damping: np.ndarray = field(default_factory=lambda: np.array([30.0, 30.0, 20.0, 20.0, 8.0, 4.0, 4.0]))


@dataclass
class FingerGains:
    """Joint impedance of the 15 finger DoF (a 0.3 rad offset squeezes ~1 N·m ≈ 10 N at a tip)."""

    stiffness: float = 3.0  # N·m/rad
    damping: float = 0.03  # N·m·s/rad (plus the model's passive joint damping)


@dataclass
class ControllerConfig:
    cartesian: CartesianGains = field(default_factory=CartesianGains)
    joint: JointGains = field(default_factory=JointGains)
    fingers: FingerGains = field(default_factory=FingerGains)
    #: Extra joint damping in gravity compensation, N·m·s/rad (on top of the model's own):
    #: the feel of a real arm's friction, so that a taught arm stays where it is left.
    gravity_compensation_damping: float = 5.0
    #: Velocity limiting: a damping barrier from this fraction of each joint's limit on.
    velocity_margin: float = 0.9
    velocity_barrier_damping: float = 20.0  # N·m·s/rad
    #: Ticks between refreshes of the configuration-dependent matrices (J, Λ, J̄, the null-space
    #: projector, D). The pose error from the measured TCP pose, the velocities and the
    #: impedance law are evaluated at every tick.
    dynamics_period: int = 4
    safety: SafetyLimits = field(default_factory=SafetyLimits)


class ImpedanceController:
    """Torques for both arms and hands, computed once a tick between ``mj_step1`` and ``mj_step2``.

    The targets (``position_target`` ...) are plain arrays indexed by arm (0 left, 1 right);
    the simulation's command handling writes them. Work arrays are preallocated once.

    Why the layout: at this size numpy's per-call overhead, not the arithmetic, sets the cost of
    a tick, so both arms are computed together and the whole Cartesian law is one product
    τ = G z with z = [e, v_d − v, q_n − q, q̇] and G = [Jᵀ K, Jᵀ D, N K_n, −N D_n], G rebuilt
    with the configuration-dependent matrices every ``dynamics_period`` ticks.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, index: RobotIndex,
                 config: ControllerConfig | None = None) -> None:
        self.model, self.data, self.index = model, data, index
        self.config = config or ControllerConfig()
        if self.config.dynamics_period < 1:
            raise ValueError("dynamics_period must be at least 1 tick")
        self.sides = index.sides
        n_arms = len(self.sides)
        nv = model.nv
        self.modes = [ArmMode.GRAVITY_COMPENSATION] * n_arms
        # Targets.
        self.position_target = np.zeros((n_arms, 3))
        self.quaternion_target = np.tile([1.0, 0, 0, 0], (n_arms, 1))
        self.velocity_target = np.zeros((n_arms, 6))
        self.nullspace_posture = np.zeros((n_arms, 7))
        self.joint_target = np.zeros((n_arms, 7))
        self.joint_velocity_target = np.zeros((n_arms, 7))
        self.finger_target = np.zeros((n_arms, 15))
        # Gains, per arm.
        self.stiffness = np.tile(self.config.cartesian.stiffness_vector(), (n_arms, 1))
        self.damping_ratio = np.full(n_arms, self.config.cartesian.damping_ratio)
        self.nullspace_stiffness = np.full((n_arms, 1), self.config.cartesian.nullspace_stiffness)
        self.nullspace_damping = np.full((n_arms, 1), self.config.cartesian.nullspace_damping)
        # One row per arm holds everything the tick computes, laid out so that safety checks a
        # single slice (the monitor) and the whole control law is one product with another (z):
        # [ext. wrench 6 | pose error 6 | joint velocities 22 | v_d - v 6 | q_n - q 7 | f_d - f 15]
        self._buffer = np.zeros((n_arms, 62))
        b = self._buffer
        self.external_wrench = b[:, 0:6]  # contact wrench on arm + hand at the TCP, filtered
        self.error = b[:, 6:12]  # pose error (position, axis-angle) in Cartesian mode
        self.joint_velocity = b[:, 12:34]  # 7 arm joints, then 15 finger joints
        self.qd, self.finger_velocity = b[:, 12:19], b[:, 19:34]
        self._velocity_error, self._posture_error, self._finger_error = b[:, 34:40], b[:, 40:47], b[:, 47:62]
        self._monitor = b[:, 0:34]
        self._z = b[:, 6:62]
        self.raw_external_wrench = np.zeros((n_arms, 6))  # unfiltered, last step
        self._wrench_filter = model.opt.timestep / 0.010  # 10 ms low-pass
        self._monitor_abs = np.zeros_like(self._monitor)
        self._monitor_flags = np.zeros(self._monitor.shape, bool)
        limits_v = np.concatenate([index.arm_velocity_limit, index.finger_velocity_limit], axis=1)
        sl = self.config.safety
        self._velocity_soft = self.config.velocity_margin * limits_v
        self._velocity_stop = sl.max_velocity_ratio * limits_v
        # Exceeding a bound / sqrt(3) in one component is necessary for a norm beyond the bound;
        # joint speeds are flagged from the barrier's onset (90 %).
        self._monitor_bound = np.concatenate([
            np.tile(np.r_[np.full(3, sl.max_contact_force * _INV_SQRT3), np.full(3, np.inf)], (n_arms, 1)),
            np.tile(np.r_[np.full(3, sl.max_position_error * _INV_SQRT3),
                          np.full(3, sl.max_orientation_error * _INV_SQRT3)], (n_arms, 1)),
            self._velocity_soft], axis=1)
        # Measured state (read by recorders and callers).
        self.joints = np.zeros((n_arms, 22))
        self.q, self.fingers = self.joints[:, :7], self.joints[:, 7:]
        self.tcp_position = np.zeros((n_arms, 3))
        self.tcp_quaternion = np.zeros((n_arms, 4))
        self.tcp_velocity = np.zeros((n_arms, 6))
        self.joint_error = np.zeros(n_arms)  # max |q_d - q| in joint mode
        self.torques = np.zeros((n_arms, 22))  # commanded: 7 arm joints, 15 finger joints
        self.torque, self.finger_torque = self.torques[:, :7], self.torques[:, 7:]
        # The law's matrix G: 22 torques from z (56); the finger rows are constant.
        self._law = np.zeros((n_arms, 22, 56))
        self._set_finger_law()
        # Index maps.
        self._qpos_index = np.concatenate([index.arm_qpos, index.hand_qpos], axis=1)
        self._dof_index = np.concatenate([index.arm_dof, index.hand_dof], axis=1)
        self._actuator_index = np.concatenate([index.arm_actuator, index.hand_actuator], axis=1)
        self._arm_dof = index.arm_dof
        self._distal_dof = index.hand_distal_dof
        # [0]: the TCP Jacobians (full width), [1]: (M^-1 J^T)^T with M^-1 from MuJoCo's
        # factorization of the whole tree (so the hand's inertia counts).
        self._jac_and_minv = np.zeros((2, n_arms, 6, nv))
        self._jac_full, self._minv_jt_full = self._jac_and_minv
        self._gather_both = (slice(None), np.arange(n_arms)[:, None, None], np.arange(6)[None, :, None],
                             index.arm_dof[:, None, :])
        # Configuration-dependent matrices.
        self.jacobian = np.zeros((n_arms, 6, 7))
        self.operational_inertia = np.zeros((n_arms, 6, 6))  # Λ
        self._jbar_T = np.zeros((n_arms, 6, 7))  # J̄ᵀ = Λ J M⁻¹
        self._nullspace_projector = np.tile(np.eye(7), (n_arms, 1, 1))  # I − Jᵀ J̄ᵀ
        self._damping = np.zeros((n_arms, 6))
        self._regularization = np.eye(6) * 1e-6
        self._eye7 = np.eye(7)
        self._gravcomp = bool(np.any(model.body_gravcomp > 0))
        self._barrier = np.concatenate([np.full(7, self.config.velocity_barrier_damping),
                                        np.full(15, self.config.velocity_barrier_damping * 0.01)])
        self._torque_limit = np.concatenate([index.arm_torque_limit, index.finger_torque_limit], axis=1)
        self._ticks = 0
        #: True while an arm holds after a safety stop (until its next command).
        self.stopped = [False] * n_arms

    def set_mode(self, arm: int, mode: ArmMode) -> None:
        """Switch an arm's mode (a new command: a safety stop is over); errors are cleared."""
        self.modes[arm] = mode
        self.stopped[arm] = False
        self.error[arm] = 0.0
        self.joint_error[arm] = 0.0

    # --- gains ---------------------------------------------------------------------------------

    def set_cartesian_gains(self, arm: int, gains: CartesianGains) -> None:
        self.stiffness[arm] = gains.stiffness_vector()
        self.damping_ratio[arm] = gains.damping_ratio
        self.nullspace_stiffness[arm] = gains.nullspace_stiffness
        self.nullspace_damping[arm] = gains.nullspace_damping
        self._build_law()

    # --- the tick ------------------------------------------------------------------------------

    def measure(self) -> None:
        """Read this tick's state (after ``mj_step1``): joints, TCP pose and velocity."""
        d, ix = self.data, self.index
        np.take(d.qpos, self._qpos_index, out=self.joints)
        self.joint_velocity[:] = d.qvel[self._dof_index]
        np.take(d.site_xpos, ix.tcp_site, axis=0, out=self.tcp_position)
        np.take(d.site_xquat, ix.tcp_site, axis=0, out=self.tcp_quaternion)
        if self._ticks % self.config.dynamics_period == 0:
            self.refresh_dynamics()
        np.matvec(self.jacobian, self.qd, out=self.tcp_velocity)

    def refresh_dynamics(self) -> None:
        """J, Λ = (J M⁻¹ Jᵀ)⁻¹, J̄ᵀ = Λ J M⁻¹, N = I − Jᵀ J̄ᵀ, D = 2ζ√(K Λ_ii), and G."""
        m, d = self.model, self.data
        jac = self._jac_full
        for arm, site in enumerate(self.index.tcp_site):
            mujoco.mj_jacSite(m, d, jac[arm, :3], jac[arm, 3:], site)
        n = len(self.sides) * 6
        mujoco.mj_solveM(m, d, self._minv_jt_full.reshape(n, m.nv), jac.reshape(n, m.nv))
        J, minv_jt_T = self._jac_and_minv[self._gather_both]
        self.jacobian[:] = J
        lam = np.linalg.inv(J @ minv_jt_T.transpose(0, 2, 1) + self._regularization)
        self.operational_inertia[:] = lam
        np.matmul(lam, minv_jt_T, out=self._jbar_T)
        np.subtract(self._eye7, J.transpose(0, 2, 1) @ self._jbar_T, out=self._nullspace_projector)
        self._build_law()

    def _build_law(self) -> None:
        """G for the Cartesian law, z = [e, q̇ (22), v_d − v, q_n − q, f_d − f]:
        τ_arm = Jᵀ K e + Jᵀ D (v_d − v) + N K_n (q_n − q) − N D_n q̇."""
        lam_diag = np.diagonal(self.operational_inertia, axis1=1, axis2=2)
        np.multiply(np.sqrt(self.stiffness * lam_diag), 2.0 * self.damping_ratio[:, None], out=self._damping)
        Jt = self.jacobian.transpose(0, 2, 1)
        G = self._law
        np.multiply(Jt, self.stiffness[:, None, :], out=G[:, 0:7, 0:6])
        np.multiply(self._nullspace_projector, -self.nullspace_damping[:, :, None], out=G[:, 0:7, 6:13])
        np.multiply(Jt, self._damping[:, None, :], out=G[:, 0:7, 28:34])
        np.multiply(self._nullspace_projector, self.nullspace_stiffness[:, :, None], out=G[:, 0:7, 34:41])

    def _set_finger_law(self) -> None:
        """Finger rows of G: τ_f = K_f (f_d − f) − D_f ḟ (joint impedance)."""
        g = self.config.fingers
        eye = np.eye(15)
        self._law[:, 7:22, 13:28] = -g.damping * eye
        self._law[:, 7:22, 41:56] = g.stiffness * eye

    def compute(self) -> list[SafetyEvent]:
        """Torques for this tick into ``data.ctrl``; returns the safety stops it decided."""
        d, cfg = self.data, self.config
        self._ticks += 1
        # External wrench at the TCP from last step's constraint forces (contacts, limits),
        # low-pass filtered (10 ms) so that the one-tick impulse of a stiff impact does not read
        # as a sustained force.
        raw = self.raw_external_wrench
        np.matvec(self._jbar_T, d.qfrc_constraint[self._arm_dof], out=raw)
        wrench = self.external_wrench
        wrench *= 1.0 - self._wrench_filter
        wrench += self._wrench_filter * raw
        err = self.error
        np.subtract(self.position_target, self.tcp_position, out=err[:, :3])
        # q_err = q_d ⊗ q⁻¹ (world frame); error = 2 sign(w) vec(q_err) = 2 sin(θ/2) · axis.
        q_err = (self.quaternion_target[:, :, None] * self.tcp_quaternion[:, None, :]).reshape(-1, 16) @ _QUAT_ERROR_TENSOR
        np.multiply(q_err[:, 1:], np.copysign(2.0, q_err[:, :1]), out=err[:, 3:])
        np.subtract(self.velocity_target, self.tcp_velocity, out=self._velocity_error)
        np.subtract(self.nullspace_posture, self.q, out=self._posture_error)
        np.subtract(self.finger_target, self.fingers, out=self._finger_error)
        tau = self.torques
        np.matvec(self._law, self._z, out=tau)  # Cartesian law for the arms, joint law for fingers
        for arm, mode in enumerate(self.modes):
            if mode is ArmMode.CARTESIAN:
                continue
            err[arm] = 0.0
            if mode is ArmMode.JOINT:
                g = cfg.joint
                joint_error = self.joint_target[arm] - self.q[arm]
                self.joint_error[arm] = np.abs(joint_error).max()
                tau[arm, :7] = g.stiffness * joint_error + g.damping * (self.joint_velocity_target[arm] - self.qd[arm])
            else:
                tau[arm, :7] = -cfg.gravity_compensation_damping * self.qd[arm]
        # Gravity and Coriolis (minus what the model compensates passively); the distal finger
        # joints ride on the medial ones through the coupling, so their share goes to j2.
        tau += d.qfrc_bias[self._dof_index]
        tau[:, 9::3] += d.qfrc_bias[self._distal_dof]
        if self._gravcomp:
            tau -= d.qfrc_gravcomp[self._dof_index]
            tau[:, 9::3] -= d.qfrc_gravcomp[self._distal_dof]
        events = self._check_safety()
        np.clip(tau, -self._torque_limit, self._torque_limit, out=tau)
        d.ctrl[self._actuator_index] = tau
        return events

    # --- safety --------------------------------------------------------------------------------

    def _check_safety(self) -> list[SafetyEvent]:
        """One comparison for the common case; the per-arm diagnosis runs only when it fails."""
        s = self.config.safety
        tau = self.torques
        np.abs(self._monitor, out=self._monitor_abs)
        np.greater(self._monitor_abs, self._monitor_bound, out=self._monitor_flags)
        if math.isfinite(tau.sum()) and not self._monitor_flags.any() and self.joint_error.max() < s.max_joint_error:
            return []
        # Velocity barrier: brake each joint beyond 90 % of its limit.
        qd = self.joint_velocity
        tau -= self._barrier * (qd - np.clip(qd, -self._velocity_soft, self._velocity_soft))
        events = []
        t = self.data.time
        for arm, side in enumerate(self.sides):
            reason = None
            if self.stopped[arm] and np.isfinite(tau[arm]).all():
                continue  # already holding after a stop: one event per stop
            speed_over = np.abs(qd[arm, :7]) > self._velocity_stop[arm, :7]  # fingers only brake
            if not np.isfinite(tau[arm]).all():
                reason = "NaN or inf in the commanded torque (check the reference and the gains)"
            elif np.linalg.norm(self.external_wrench[arm, :3]) > s.max_contact_force \
                    and np.linalg.norm(self._contact_wrench(arm)[:3]) > 0.5 * s.max_contact_force:
                reason = (f"contact force {np.linalg.norm(self.external_wrench[arm, :3]):.1f} N "
                          f"beyond {s.max_contact_force:.1f} N")
            elif speed_over.any():
                j = int(np.argmax(speed_over))
                reason = f"joint a{j + 1} speed {abs(qd[arm, j]):.2f} rad/s beyond its limit"
            elif self.modes[arm] is ArmMode.CARTESIAN:
                e_pos = np.linalg.norm(self.error[arm, :3])
                e_rot = np.linalg.norm(self.error[arm, 3:])
                if e_pos > s.max_position_error:
                    reason = f"tracking error {e_pos * 1e3:.0f} mm beyond {s.max_position_error * 1e3:.0f} mm"
                elif e_rot > s.max_orientation_error:
                    reason = f"orientation error {e_rot:.2f} rad beyond {s.max_orientation_error:.2f} rad"
            elif self.modes[arm] is ArmMode.JOINT:
                e_joint = self.joint_error[arm]
                if e_joint > s.max_joint_error:
                    reason = f"joint tracking error {e_joint:.2f} rad beyond {s.max_joint_error:.2f} rad"
            if reason is not None:
                events.append(SafetyEvent(side, t, reason))
                self.hold(arm)
                self.stopped[arm] = True
                # This tick already holds safely: gravity compensation with joint damping.
                tau[arm, :7] = np.nan_to_num(self._safe_hold_torque(arm))
                if not np.isfinite(tau[arm, 7:]).all():
                    self.finger_target[arm] = np.nan_to_num(self.finger_target[arm])
                    tau[arm, 7:] = 0.0
        return events

    def _contact_wrench(self, arm: int) -> np.ndarray:
        """The external wrench of this step without the reaction of joint limits (no contact)."""
        tau_c = self.data.qfrc_constraint[self._arm_dof[arm]].copy()
        lower, upper = self.index.arm_range[arm].T
        margin = 0.02
        tau_c[(self.q[arm] < lower + margin) | (self.q[arm] > upper - margin)] = 0.0
        return self._jbar_T[arm] @ tau_c

    def _safe_hold_torque(self, arm: int) -> np.ndarray:
        d = self.data
        dof = self._arm_dof[arm]
        bias = d.qfrc_bias[dof] - (d.qfrc_gravcomp[dof] if self._gravcomp else 0.0)
        return bias - self.config.joint.damping * self.qd[arm]

    def hold(self, arm: int) -> None:
        """Hold the current TCP pose at zero velocity (Cartesian impedance), fingers unchanged.

        Holding where the arm is (not where it was told to go) takes the spring force off any
        obstacle; NaN targets are replaced by the measured pose.
        """
        self.set_mode(arm, ArmMode.CARTESIAN)
        self.position_target[arm] = self.tcp_position[arm]
        self.quaternion_target[arm] = self.tcp_quaternion[arm]
        self.velocity_target[arm] = 0.0
        self.nullspace_posture[arm] = self.q[arm]
        if not np.isfinite(self.finger_target[arm]).all():
            self.finger_target[arm] = self.fingers[arm]
        if not np.isfinite(self.stiffness[arm]).all():
            self.set_cartesian_gains(arm, self.config.cartesian)
