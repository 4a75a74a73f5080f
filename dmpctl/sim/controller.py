"""The 1 kHz low-gain impedance controller of both arms and hands (paper, section 5.1).

Per arm, one of three modes:
- gravity compensation (kinesthetic teaching): τ = bias − D_g q̇, the arm yields and stays;
- Cartesian impedance toward a desired TCP pose and velocity, with a posture task in the
  dynamically consistent null space:
  τ = Jᵀ[K e + D (v_d − v)] + (I − Jᵀ J̄ᵀ)(K_n (q_n − q) − D_n q̇) + bias,
  D = 2ζ √(K Λ_ii), Λ = (J M⁻¹ Jᵀ)⁻¹, J̄ = M⁻¹ Jᵀ Λ, orientation error from the quaternion
  difference (world-aligned axis-angle);
- joint impedance (``GoToPosture``): τ = K_j (q_d − q) + D_j (q̇_d − q̇) + bias.
The 15 finger DoF of each hand are always under joint impedance, run by the hand itself as on
the DLR-HIT II (its firmware): the model's finger actuators are position servos, the loop writes
their targets into ``ctrl``, and ``FingerGains`` sets the servos' gains.

Its inputs and outputs are a *plant*'s arrays (``dmpctl.sim.plant``). In the simulator
(``MujocoPlant``) kinematics and dynamics come from MuJoCo's own forward pass of the same tick
(``mj_step1`` computes positions, Jacobian inputs, the mass matrix and the bias forces anyway, and
fills the model's state sensors: joints, TCP pose and velocity), so a tick does one kinematics
update and no second model. Behind a robot interface (``InterfacePlant``: joint state in, torques
and finger targets out, as on a real Darias) they come from Pinocchio instead, which agrees with
MuJoCo to ~1e-13 (``tests/test_pinocchio_dynamics.py``, ``tests/test_plant.py``). ``bias`` is
gravity + Coriolis minus what the robot already carries itself (``gravcomp``: the fingers'
weight, by the hand): never both.

The same law written once in plain numpy, one formula a line, is ``dmpctl.sim.impedance_law``:
the reference this loop is tested against (``tests/test_impedance_law.py``, random gains and
states, every mode). The tick's kernel is chosen by name (``ImpedanceController(kernel=...)``,
``TICK_KERNELS``): "compiled" (numba, the default) or "python", the same function run by the
interpreter, float for float. ``NUMBA_DISABLE_JIT=1`` runs every kernel as Python (for CI and
debuggers); the recordings stay the same.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numba
import numpy as np

from dmpctl.robot.contract import CONTROL_PERIOD
from dmpctl.sim import plant as _plant
from dmpctl.sim.plant import Plant
from dmpctl.sim.safety import SafetyEvent, SafetyLimits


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


_lapack_inverse: np.ufunc | None
try:
    from numpy.linalg._umath_linalg import inv as _lapack_inverse
except ImportError:  # a numpy that moved it: the public function below
    _lapack_inverse = None


def _inverse_into(a: np.ndarray, out: np.ndarray) -> None:
    """``out[:] = np.linalg.inv(a)`` for a stack of float matrices, through the same LAPACK call.

    ``np.linalg.inv`` wraps numpy's gufunc in argument checks and an error-state context that
    cost more than the 6×6 inverses themselves at the controller's rate (about 20 µs of a
    refresh in place); Λ⁻¹ is regularized and positive definite, so none of its checks can fire.
    """
    if _lapack_inverse is None:
        np.copyto(out, np.linalg.inv(a))
    else:
        _lapack_inverse(a, out, signature="d->d")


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
    """Joint impedance of the 15 finger DoF (a 0.3 rad offset squeezes ~1 N·m ≈ 10 N at a tip),
    set into the hand's servos (the model's finger actuators) when the controller starts."""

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
    dynamics_period: int = 16
    safety: SafetyLimits = field(default_factory=SafetyLimits)


# Column layout of the per-arm rows (see ImpedanceController).
#   targets:  [fingers 15 | quat 4 | p_d 3 | v_d 6 | q_t 7 | q̇_t 7 | 0 7 | 0 15]
#   measured: [quat 4 | fingers 15 | p 3 | v 6 | q 7 | q̇ 7 | arm motor speeds 7 | finger servo speeds 15]
#             (MuJoCo's state sensors, darias.state_sensors)
#   law input z, then the rest of the monitor:
#             [bias 7 | 0 7 | F 3 | M 3 | e_rot 3 | e_p 3 | v_d−v 6 | q_t−q 7 | q̇_t−q̇ 7 | −speeds 7
#              | −finger speeds 15 | |F|² |M|² |e_rot|² |e_p|²]   (0: a zero block where τ_c was, see __init__)
# q_t is the null-space posture in Cartesian mode and the joint target in joint mode; q̇_t is 0
# outside joint mode.
_T_FINGERS, _T_QUAT, _T_PD, _T_VD, _T_Q, _T_QD, _T_END = 0, 15, 19, 22, 28, 35, 64
_M_QUAT, _M_FINGERS, _M_P, _M_V, _M_Q, _M_QD, _M_SPEED, _M_FSPEED, _M_END = (  # the plant's measured row
    _plant.ROW_QUAT, _plant.ROW_FINGERS, _plant.ROW_POSITION, _plant.ROW_VELOCITY, _plant.ROW_Q, _plant.ROW_QD,
    _plant.ROW_MOTOR_SPEED, _plant.ROW_SERVO_SPEED, _plant.ROW_END)
_B_BIAS, _B_TAUC, _B_WRENCH, _B_EROT, _B_EP, _B_VERR, _B_QERR, _B_QDERR = 0, 7, 14, 20, 23, 26, 32, 39
_B_SPEED, _B_FSPEED, _B_NORMS, _B_END = 46, 53, 68, 72
_Z_END = _B_SPEED  # the law reads z = row[:, :_Z_END]
_MONITOR = slice(_B_WRENCH, _B_END)
#: The columns of a measured row a recorder keeps: quaternion, fingers, p, v, q, q̇.
MEASURED_COLUMNS = {"tcp_quaternion": slice(_M_QUAT, _M_FINGERS), "fingers": slice(_M_FINGERS, _M_P),
                    "tcp_position": slice(_M_P, _M_V), "tcp_velocity": slice(_M_V, _M_Q),
                    "joint_position": slice(_M_Q, _M_QD), "joint_velocity": slice(_M_QD, _M_SPEED)}
MEASURED_WIDTH = _M_SPEED
#: The columns of a target row a reference sample fills: [fingers] quaternion, position, velocity.
REFERENCE_COLUMNS = slice(_T_FINGERS, _T_Q)


@numba.njit(cache=True, nogil=True)
def _impedance_tick(target, measured, row, wrench_input, wrench_law, constraint, bias, gravcomp, law,
                    quat_error_tensor, ctrl_arm, ctrl_fingers, monitor_bound, monitor_flags, ctrl_robot) -> bool:
    """One tick of the law for every arm, compiled: the same operations as the layout comment
    above describes (wrench low-pass, differences, orientation error, squared norms, bias,
    τ = G z, finger targets, monitor). Why compiled: the numpy version was sixteen calls on
    arrays of 6 to 70 numbers, ~1 µs each with the caches cold after ``mj_step``, 15 % of a tick.
    Returns True when the monitor or the finite check tripped (the diagnosis stays in Python)."""
    tripped = False
    for a in range(row.shape[0]):
        r = row[a]
        # Wrench at the TCP from last step's constraint forces, low-pass: [a J̄ᵀ, (1 − a) I] [τ_c, w].
        w_in = wrench_input[a]
        for j in range(7):
            w_in[j] = constraint[a, j]
        for i in range(6):
            total = 0.0
            for j in range(13):
                total += wrench_law[a, i, j] * w_in[j]
            r[_B_WRENCH + i] = total
        for i in range(6):
            w_in[7 + i] = r[_B_WRENCH + i]
        # e_p, v_d − v, q_t − q, q̇_t − q̇, −speeds: target tail − measured tail.
        for k in range(_B_NORMS - _B_EP):
            r[_B_EP + k] = target[a, _T_PD + k] - measured[a, _M_P + k]
        # e_rot = 2 sign(w) vec(q_d ⊗ q⁻¹).
        error = np.zeros(4)
        for i in range(4):
            for j in range(4):
                product = target[a, _T_QUAT + i] * measured[a, _M_QUAT + j]
                for k in range(4):
                    error[k] += product * quat_error_tensor[4 * i + j, k]
        sign = math.copysign(2.0, error[0])
        for k in range(3):
            r[_B_EROT + k] = error[1 + k] * sign
        # |F|², |M|², |e_rot|², |e_p|².
        for v in range(4):
            total = 0.0
            for k in range(3):
                x = r[_B_WRENCH + 3 * v + k]
                total += x * x
            r[_B_NORMS + v] = total
        # Gravity and Coriolis, minus what the model compensates itself (the fingers' weight).
        for j in range(7):
            r[_B_BIAS + j] = bias[a, j] - gravcomp[a, j]
        for i in range(7):
            total = 0.0
            for j in range(_Z_END):
                total += law[a, i, j] * r[j]
            ctrl_arm[a, i] = total
        for k in range(15):
            ctrl_fingers[a, k] = target[a, _T_FINGERS + k]
        for k in range(_B_END - _B_WRENCH):
            flag = abs(r[_B_WRENCH + k]) > monitor_bound[a, k]
            monitor_flags[a, k] = flag
            tripped = tripped or flag
    total = 0.0
    for k in range(ctrl_robot.shape[0]):
        total += ctrl_robot[k]
    return tripped or not math.isfinite(total)


#: The tick's kernels by name: the compiled one and the same function run by the interpreter (with
#: ``NUMBA_DISABLE_JIT=1`` numba returns the plain function, and both names run it).
TICK_KERNELS = {"compiled": _impedance_tick, "python": getattr(_impedance_tick, "py_func", _impedance_tick)}


class ImpedanceController:
    """Torques for both arms, finger targets for both hands, once a tick between ``mj_step1`` and
    ``mj_step2``.

    The targets (``position_target`` ...) are plain arrays indexed by arm (0 left, 1 right);
    the simulation's command handling writes them. Work arrays are preallocated once.

    Why the layout: at this size the per-call overhead, not the arithmetic, sets the cost of a
    tick, so both arms are computed together, every mode is one law τ = G z, and the tick is one
    compiled call (``_impedance_tick``, numba):

        z = [bias, 0, wrench, e_rot, e_p, v_d − v, q_t − q, q̇_t − q̇]   (0: 7 zeros, see __init__)
        Cartesian: G = [I, 0, 0, Jᵀ K_r, Jᵀ K_t, Jᵀ D, N K_n, N D_n]   (q_t = q_n, q̇_t = 0)
        joint:     G = [I, 0, 0, 0, 0, 0, K_j, D_j]                     (q_t = q_d, q̇_t = q̇_d)
        gravity compensation: G = [I, 0, 0, 0, 0, 0, 0, D_g]            (q̇_t = 0)

    The Cartesian blocks are one product [Jᵀ N] S (S holds the gains) every ``dynamics_period``
    ticks, the joint blocks are set on a mode change; the wrench's low-pass is one product
    [a J̄ᵀ, (1 − a) I] [τ_c, last wrench] too. The measured state is the model's state
    sensors (``darias.state_sensors``, filled by ``mj_step1``), read in place; the targets sit in
    rows laid out like them, so that all the differences in z (and the speeds the monitor
    watches) are one subtraction; the safety monitor is one comparison of a slice of z's row
    (bounds per mode, squared norms for forces and pose errors), the finite check one dot product
    over ``ctrl``; the diagnosis per arm runs only when either trips.
    """

    def __init__(self, plant: Plant, config: ControllerConfig | None = None, kernel: str = "compiled") -> None:
        self.plant = plant
        self.config = config or ControllerConfig()
        if kernel not in TICK_KERNELS:
            raise ValueError(f"unknown kernel {kernel!r}: one of {sorted(TICK_KERNELS)}")
        self.kernel = kernel
        self._tick_kernel = TICK_KERNELS[kernel]
        if self.config.dynamics_period < 1:
            raise ValueError("dynamics_period must be at least 1 tick")
        self.sides = plant.sides
        n_arms = len(self.sides)
        self.modes = [ArmMode.GRAVITY_COMPENSATION] * n_arms
        # Targets: one row per arm.
        self.target_rows = np.zeros((n_arms, _T_END))
        t = self.target_rows
        self.finger_target = t[:, _T_FINGERS:_T_QUAT]
        self.quaternion_target = t[:, _T_QUAT:_T_PD]
        self.quaternion_target[:, 0] = 1.0
        self.position_target = t[:, _T_PD:_T_VD]
        self.velocity_target = t[:, _T_VD:_T_Q]
        self.nullspace_posture = self.joint_target = t[:, _T_Q:_T_QD]  # one slot: see the layout
        self.joint_velocity_target = t[:, _T_QD:_T_QD + 7]
        # Measured state of this tick (read by recorders and callers): one row per arm, the plant's
        # (in the simulator: MuJoCo's state sensors in place, mj_step1 fills them, mj_step2 leaves them).
        self.measured_rows = plant.measured_rows
        ms = self.measured_rows
        self.tcp_quaternion = ms[:, _M_QUAT:_M_FINGERS]
        self.fingers = ms[:, _M_FINGERS:_M_P]
        self.tcp_position = ms[:, _M_P:_M_V]
        self.tcp_velocity = ms[:, _M_V:_M_Q]
        self.q = ms[:, _M_Q:_M_QD]
        self.qd = ms[:, _M_QD:_M_SPEED]
        self.finger_velocity = ms[:, _M_FSPEED:_M_END]
        # Law input and monitor.
        self._row = np.zeros((n_arms, _B_END))
        b = self._row
        # The wrench filter's input [τ_c, last wrench] (its state between ticks) in an array of
        # its own; the row's τ_c block stays zero (G's τ_c columns are zero).
        self._wrench_input = np.zeros((n_arms, 13))
        self.external_wrench = b[:, _B_WRENCH:_B_EROT]  # contact wrench on arm + hand at the TCP, filtered
        self.orientation_error = b[:, _B_EROT:_B_EP]
        self.position_error = b[:, _B_EP:_B_VERR]
        self._joint_error = b[:, _B_QERR:_B_QDERR]
        self._external_force2 = b[:, _B_NORMS]
        self._monitor = b[:, _MONITOR]
        self._monitor_flags = np.zeros(self._monitor.shape, bool)
        self._monitor_bound = np.full(self._monitor.shape, np.inf)
        self._wrench_filter = CONTROL_PERIOD / 0.010  # 10 ms low-pass
        # [a J̄ᵀ, (1 − a) I]: the filtered wrench from τ_c and itself.
        self._wrench_law = np.zeros((n_arms, 6, 13))
        self._wrench_law[:, :, 7:] = (1.0 - self._wrench_filter) * np.eye(6)
        self._jbar_T_filter = self._wrench_law[:, :, :7]
        # The plant's arrays (in the simulator: views into MuJoCo's, no gathering).
        self._mj_bias, self._mj_gravcomp, self._mj_constraint = plant.bias, plant.gravcomp, plant.constraint
        self._ctrl_arm, self._ctrl_fingers, self._ctrl_robot = plant.ctrl_arm, plant.ctrl_fingers, plant.ctrl_robot
        # Gains, per arm.
        self.stiffness = np.tile(self.config.cartesian.stiffness_vector(), (n_arms, 1))
        self.damping_ratio = np.full(n_arms, self.config.cartesian.damping_ratio)
        self.nullspace_stiffness = np.full((n_arms, 1), self.config.cartesian.nullspace_stiffness)
        self.nullspace_damping = np.full((n_arms, 1), self.config.cartesian.nullspace_damping)
        # The law's matrix G: 7 arm torques from z; its blocks from e_rot on are [Jᵀ N] S + G_joint.
        self._law = np.zeros((n_arms, 7, _Z_END))
        self._law[:, :, _B_BIAS:_B_TAUC] = np.eye(7)
        self._law_blocks = self._law[:, :, _B_EROT:_Z_END]
        self._joint_law = np.zeros_like(self._law_blocks)  # K_j, D_j or D_g of the mode
        self._jt_and_nullspace = np.zeros((n_arms, 7, 13))  # [Jᵀ, N = I − Jᵀ J̄ᵀ]
        self._jacobian_T = self._jt_and_nullspace[:, :, :6]
        self._nullspace_projector = self._jt_and_nullspace[:, :, 6:]
        self._nullspace_projector[:] = np.eye(7)
        #: rows: task (linear 3, angular 3), then joints (7); columns: z from e_rot on. Zero for
        #: an arm not in Cartesian mode.
        self._gains = np.zeros((n_arms, 13, _Z_END - _B_EROT))
        g = self._gains.strides
        self._gains_damping = np.lib.stride_tricks.as_strided(  # the diagonal D (task × v_d − v)
            self._gains[:, 0, _B_VERR - _B_EROT:], shape=(n_arms, 6), strides=(g[0], g[1] + g[2]))
        self._stiffness = np.zeros((n_arms, 6))  # K, zero for an arm in another mode
        self._two_zeta = np.zeros((n_arms, 6))
        self._damping_work = np.zeros((n_arms, 6))
        # The arms' TCP Jacobians and (M⁻¹ Jᵀ)ᵀ, the plant's at each refresh.
        self._jac_and_minv_arm = np.zeros((2, n_arms, 6, 7))
        self._arm_jacobian, self._arm_minv_jt_T = self._jac_and_minv_arm
        self._arm_minv_jt = self._arm_minv_jt_T.transpose(0, 2, 1)
        # Configuration-dependent matrices.
        self.jacobian = self._jacobian_T.transpose(0, 2, 1)  # (arms, 6, 7)
        self.operational_inertia = np.tile(np.eye(6), (n_arms, 1, 1))  # Λ, refreshed in place
        self._operational_inertia_diagonal = self.operational_inertia.diagonal(axis1=1, axis2=2)
        self._jbar_T = np.zeros((n_arms, 6, 7))  # J̄ᵀ = Λ J M⁻¹
        self._jt_jbar_T = np.zeros((n_arms, 7, 7))
        self._regularization = np.eye(6) * 1e-6
        self._inverse_inertia = np.zeros((n_arms, 6, 6))  # Λ⁻¹ = J M⁻¹ Jᵀ
        self._eye7 = np.eye(7)
        # Limits and the velocity barrier (arms: torque; fingers: a shift of the servo target).
        sl = self.config.safety
        self._velocity_soft = self.config.velocity_margin * plant.arm_velocity_limit
        self._velocity_stop = sl.max_velocity_ratio * plant.arm_velocity_limit
        self._finger_velocity_soft = self.config.velocity_margin * plant.finger_velocity_limit
        self._barrier = self.config.velocity_barrier_damping
        self._finger_barrier = self.config.velocity_barrier_damping * 0.01
        self._set_finger_gains(self.config.fingers)
        self._ticks = 0
        #: True while an arm holds after a safety stop (until its next command).
        self.stopped = [False] * n_arms
        for arm in range(n_arms):
            self._set_law_for_mode(arm)

    # --- modes and gains -------------------------------------------------------------------------

    def set_mode(self, arm: int, mode: ArmMode) -> None:
        """Switch an arm's mode (a new command: a safety stop is over).

        The targets are set to the measured state (the command then writes its own): the other
        modes' gains are zero, and finite values keep their columns out of the law (0 · NaN would
        not be). Outside joint mode q̇_t = 0: the damping then acts on q̇_t − q̇ = −q̇.
        """
        self.modes[arm] = mode
        self.stopped[arm] = False
        self.joint_target[arm] = self.q[arm]
        self.joint_velocity_target[arm] = 0.0
        if mode is not ArmMode.CARTESIAN:
            self.position_target[arm] = self.tcp_position[arm]
            self.quaternion_target[arm] = self.tcp_quaternion[arm]
            self.velocity_target[arm] = 0.0
        self._set_law_for_mode(arm)

    def _set_law_for_mode(self, arm: int) -> None:
        """G's joint blocks and the Cartesian gains of one arm, and the monitor's bounds, for its mode."""
        mode, cfg, sl = self.modes[arm], self.config, self.config.safety
        G = self._joint_law[arm]
        G[:] = 0.0
        qerr, qderr = _B_QERR - _B_EROT, _B_QDERR - _B_EROT
        if mode is ArmMode.JOINT:
            G[:, qerr:qerr + 7] = np.diag(cfg.joint.stiffness)
            G[:, qderr:qderr + 7] = np.diag(cfg.joint.damping)
        elif mode is ArmMode.GRAVITY_COMPENSATION:
            G[:, qderr:qderr + 7] = cfg.gravity_compensation_damping * self._eye7
        bound = self._monitor_bound[arm]
        base = _MONITOR.start
        bound[:] = np.inf
        norms = _B_NORMS - base
        bound[norms] = sl.max_contact_force**2
        if mode is ArmMode.CARTESIAN:
            bound[norms + 2] = sl.max_orientation_error**2
            bound[norms + 3] = sl.max_position_error**2
        if mode is ArmMode.JOINT:
            bound[_B_QERR - base:_B_QDERR - base] = sl.max_joint_error
        # Joint speeds are flagged from the barrier's onset (90 %).
        bound[_B_SPEED - base:_B_FSPEED - base] = self._velocity_soft[arm]
        bound[_B_FSPEED - base:_B_NORMS - base] = self._finger_velocity_soft[arm]
        self._set_cartesian_law(arm)

    def _set_cartesian_law(self, arm: int) -> None:
        """The gain matrix S of one arm (zero unless Cartesian), then G."""
        on = float(self.modes[arm] is ArmMode.CARTESIAN)
        k = self.stiffness[arm] * on
        self._stiffness[arm] = k
        self._two_zeta[arm] = 2.0 * self.damping_ratio[arm] * on
        S = self._gains[arm]
        S[:] = 0.0
        e_rot, e_p, qerr, qderr = 0, _B_EP - _B_EROT, _B_QERR - _B_EROT, _B_QDERR - _B_EROT
        for i in range(3):
            S[3 + i, e_rot + i] = k[3 + i]
            S[i, e_p + i] = k[i]
        for j in range(7):
            S[6 + j, qerr + j] = self.nullspace_stiffness[arm, 0] * on
            S[6 + j, qderr + j] = self.nullspace_damping[arm, 0] * on
        self._build_law()

    def set_cartesian_gains(self, arm: int, gains: CartesianGains) -> None:
        self.stiffness[arm] = gains.stiffness_vector()
        self.damping_ratio[arm] = gains.damping_ratio
        self.nullspace_stiffness[arm] = gains.nullspace_stiffness
        self.nullspace_damping[arm] = gains.nullspace_damping
        self._set_cartesian_law(arm)

    def _set_finger_gains(self, gains: FingerGains) -> None:
        """Set the hand servos' gains: force = K (target − q) − D q̇ (the hand's own impedance)."""
        self.plant.set_finger_gains(gains.stiffness, gains.damping)
        self._finger_stiffness = float(gains.stiffness)

    # --- the tick ------------------------------------------------------------------------------

    def measure(self) -> None:
        """This tick's state (after ``mj_step1``) is in the state sensors; refresh the
        configuration-dependent matrices when due."""
        if self._ticks % self.config.dynamics_period == 0:
            self.refresh_dynamics()

    def refresh_dynamics(self) -> None:
        """J, Λ = (J M⁻¹ Jᵀ)⁻¹, J̄ᵀ = Λ J M⁻¹, N = I − Jᵀ J̄ᵀ, D = 2ζ√(K Λ_ii), and G."""
        J, minv_jt_T = self._arm_jacobian, self._arm_minv_jt_T
        self.plant.refresh_kinematics(J, minv_jt_T)
        np.copyto(self.jacobian, J)
        inverse_inertia = self._inverse_inertia
        np.matmul(J, self._arm_minv_jt, inverse_inertia)
        inverse_inertia += self._regularization
        lam = self.operational_inertia
        _inverse_into(inverse_inertia, lam)
        np.matmul(lam, minv_jt_T, self._jbar_T)
        np.multiply(self._jbar_T, self._wrench_filter, self._jbar_T_filter)
        np.matmul(self._jacobian_T, self._jbar_T, self._jt_jbar_T)
        np.subtract(self._eye7, self._jt_jbar_T, self._nullspace_projector)
        self._build_law()

    def _build_law(self) -> None:
        """G's blocks from e_rot on: [Jᵀ K_r, Jᵀ K_t, Jᵀ D, N K_n, N D_n] = [Jᵀ N] S with the
        damping D = 2ζ √(K Λ_ii) (zero for an arm in another mode), plus the joint blocks."""
        work = self._damping_work
        np.multiply(self._stiffness, self._operational_inertia_diagonal, work)
        np.sqrt(work, work)
        np.multiply(work, self._two_zeta, self._gains_damping)
        np.matmul(self._jt_and_nullspace, self._gains, self._law_blocks)
        self._law_blocks += self._joint_law

    def compute(self) -> list[SafetyEvent]:
        """Arm torques and finger targets for this tick into ``data.ctrl``; returns the safety
        stops it decided."""
        self._ticks += 1
        # The external wrench at the TCP is last step's constraint forces low-pass filtered
        # (10 ms), so that the one-tick impulse of a stiff impact does not read as a sustained force.
        if self._tick_kernel(self.target_rows, self.measured_rows, self._row, self._wrench_input, self._wrench_law,
                             self._mj_constraint, self._mj_bias, self._mj_gravcomp, self._law, _QUAT_ERROR_TENSOR,
                             self._ctrl_arm, self._ctrl_fingers, self._monitor_bound, self._monitor_flags,
                             self._ctrl_robot):
            return self._check_safety()
        return []

    @property
    def joint_error(self) -> np.ndarray:
        """Per arm, max |q_d − q| in joint mode (0 in the other modes)."""
        joint = np.array([mode is ArmMode.JOINT for mode in self.modes])
        return np.abs(self._joint_error).max(axis=1) * joint

    # --- safety --------------------------------------------------------------------------------

    def _check_safety(self) -> list[SafetyEvent]:
        """The per-arm diagnosis, when the monitor or the finite check tripped."""
        s = self.config.safety
        tau, fingers, flags = self._ctrl_arm, self._ctrl_fingers, self._monitor_flags
        base = _MONITOR.start
        # Velocity barrier: brake each joint beyond 90 % of its limit (the fingers through their
        # servo targets: the hand runs its own impedance).
        qd = self.qd
        if flags[:, _B_SPEED - base:_B_FSPEED - base].any():
            tau -= self._barrier * (qd - np.clip(qd, -self._velocity_soft, self._velocity_soft))
        fqd = self.finger_velocity
        if self._finger_stiffness > 0 and flags[:, _B_FSPEED - base:_B_NORMS - base].any():
            excess = fqd - np.clip(fqd, -self._finger_velocity_soft, self._finger_velocity_soft)
            fingers -= (self._finger_barrier / self._finger_stiffness) * excess
        events = []
        for arm, side in enumerate(self.sides):
            finite = math.isfinite(tau[arm].sum() + fingers[arm].sum())
            if finite and (self.stopped[arm] or not flags[arm].any()):
                continue  # within bounds, or already holding after a stop: one event per stop
            reason = None
            speed_over = np.abs(qd[arm]) > self._velocity_stop[arm]  # fingers only brake
            force = math.sqrt(self._external_force2[arm])
            if not finite:
                reason = "NaN or inf in the commanded torque (check the reference and the gains)"
            elif force > s.max_contact_force and np.linalg.norm(self._contact_wrench(arm)[:3]) > 0.5 * s.max_contact_force:
                reason = f"contact force {force:.1f} N beyond {s.max_contact_force:.1f} N"
            elif speed_over.any():
                j = int(np.argmax(speed_over))
                reason = f"joint a{j + 1} speed {abs(qd[arm, j]):.2f} rad/s beyond its limit"
            elif self.modes[arm] is ArmMode.CARTESIAN:
                e_pos = np.linalg.norm(self.position_error[arm])
                e_rot = np.linalg.norm(self.orientation_error[arm])
                if e_pos > s.max_position_error:
                    reason = f"tracking error {e_pos * 1e3:.0f} mm beyond {s.max_position_error * 1e3:.0f} mm"
                elif e_rot > s.max_orientation_error:
                    reason = f"orientation error {e_rot:.2f} rad beyond {s.max_orientation_error:.2f} rad"
            elif self.modes[arm] is ArmMode.JOINT:
                e_joint = float(np.abs(self._joint_error[arm]).max())
                if e_joint > s.max_joint_error:
                    reason = f"joint tracking error {e_joint:.2f} rad beyond {s.max_joint_error:.2f} rad"
            if reason is not None:
                events.append(SafetyEvent(side, self.plant.time, reason))
                self.hold(arm)
                self.stopped[arm] = True
                # This tick already holds safely: gravity compensation with joint damping, the
                # fingers at their (finite) targets.
                tau[arm] = np.nan_to_num(self._safe_hold_torque(arm))
                fingers[arm] = self.finger_target[arm]
        return events

    def _contact_wrench(self, arm: int) -> np.ndarray:
        """The external wrench of this step without the reaction of joint limits (no contact)."""
        tau_c = self._mj_constraint[arm].copy()
        lower, upper = self.plant.arm_range[arm].T
        margin = 0.02
        tau_c[(self.q[arm] < lower + margin) | (self.q[arm] > upper - margin)] = 0.0
        return self._jbar_T[arm] @ tau_c

    def _safe_hold_torque(self, arm: int) -> np.ndarray:
        bias = self._mj_bias[arm] - self._mj_gravcomp[arm]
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
