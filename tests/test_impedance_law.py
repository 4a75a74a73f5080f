"""The 1 kHz loop against its law written once in plain numpy (``dmpctl.sim.impedance_law``).

First the reference itself, on cases computed by hand (so that it is not a copy of the loop);
then the loop's torques, finger targets, wrench and monitor against it, on random gains and
random states, in every mode and with the velocity barrier acting, for each kernel ("compiled",
"python"); then the two kernels against each other, float for float, in a closed loop.
With ``NUMBA_DISABLE_JIT=1`` both kernels are the same Python function and everything still runs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from dmpctl.sim import (  # noqa: E402
    ArmMode,
    CartesianGains,
    ControllerConfig,
    ExecuteReference,
    FingerGains,
    GoToPosture,
    GravityCompensation,
    JointGains,
    SafetyLimits,
    Simulation,
)
from dmpctl.sim import controller as controller_module  # noqa: E402
from dmpctl.sim import impedance_law as law  # noqa: E402
from dmpctl.sim.controller import TICK_KERNELS, ImpedanceController  # noqa: E402
from dmpctl.sim.plant import MujocoPlant  # noqa: E402
from dmpctl.sim.scripted import minimum_jerk_reference  # noqa: E402

JIT_ON = TICK_KERNELS["compiled"] is not TICK_KERNELS["python"]


def _random_rotation(rng, max_angle=math.pi):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(-max_angle, max_angle)
    return axis, angle, np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis]


# --- the reference on cases computed by hand ------------------------------------------------------

def test_identity_jacobian_gives_a_spring_and_a_critical_damper_per_axis():
    """J = I, M = m I, no regularization: Λ = m I, D = 2ζ√(K m), N = 0, τ = K e + D (v_d − v) + bias."""
    rng = np.random.default_rng(0)
    mass, zeta = 2.5, 0.7
    K = rng.uniform(10.0, 1000.0, 6)
    e, v_d, v, bias = (rng.normal(size=6) for _ in range(4))
    tau = law.cartesian_impedance_torque(np.eye(6), np.eye(6) / mass, rng.normal(size=6), rng.normal(size=6),
                                         e, v_d, v, K, zeta, 10.0, 2.0, rng.normal(size=6), bias,
                                         regularization=0.0)
    D = 2.0 * zeta * np.sqrt(K * mass)
    np.testing.assert_allclose(tau, K * e + D * (v_d - v) + bias, rtol=1e-13)


def test_one_dof_lever_closes_the_loop_at_the_damping_ratio():
    """x = l q, inertia m: Λ = m / l², and the closed loop m q̈ = τ − bias has damping ratio ζ."""
    length, mass, K, zeta = 0.4, 1.7, 300.0, 0.6
    J, M_inv = np.array([[length]]), np.array([[1.0 / mass]])
    Lambda, _, N = law.operational_space(J, M_inv, regularization=0.0)
    assert Lambda[0, 0] == pytest.approx(mass / length**2, rel=1e-14)
    assert N[0, 0] == pytest.approx(0.0, abs=1e-14)
    damping = law.cartesian_damping(np.array([K]), Lambda, zeta)[0]
    assert damping == pytest.approx(2 * zeta * math.sqrt(K * mass) / length, rel=1e-14)
    # τ as a linear function of (q, q̇) about q_d = 0 (x = l q, v = l q̇): τ = −k q − d q̇.
    def tau(q, qd):
        return law.cartesian_impedance_torque(J, M_inv, np.array([q]), np.array([qd]), np.array([-length * q]),
                                              np.zeros(1), np.array([length * qd]), np.array([K]), zeta,
                                              0.0, 0.0, np.zeros(1), np.zeros(1), regularization=0.0)[0]
    k, d = -tau(1.0, 0.0), -tau(0.0, 1.0)
    assert k == pytest.approx(length**2 * K, rel=1e-14)
    poles = np.linalg.eigvals(np.array([[0.0, 1.0], [-k / mass, -d / mass]]))
    assert -poles[0].real / abs(poles[0]) == pytest.approx(zeta, rel=1e-12)


def test_the_nullspace_projector_annihilates_task_space_forces():
    """J M⁻¹ N = 0, N Jᵀ = 0, N² = N: the posture task accelerates nothing the TCP can feel."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        J = rng.normal(size=(6, 7))
        A = rng.normal(size=(7, 7))
        M_inv = np.linalg.inv(A @ A.T + 0.5 * np.eye(7))
        _, J_bar, N = law.operational_space(J, M_inv, regularization=0.0)
        scale = np.abs(J @ M_inv).max()
        assert np.abs(J @ M_inv @ N).max() < 1e-10 * scale
        assert np.abs(N @ J.T).max() < 1e-10 * np.abs(J).max()
        np.testing.assert_allclose(N @ N, N, atol=1e-10)
        np.testing.assert_allclose(J @ J_bar, np.eye(6), atol=1e-10)
        # With the task spring and damper off, the whole law's torque minus bias is posture only.
        bias, q, qd = rng.normal(size=7), rng.normal(size=7), rng.normal(size=7)
        tau = law.cartesian_impedance_torque(J, M_inv, q, qd, rng.normal(size=6), rng.normal(size=6),
                                             rng.normal(size=6), np.zeros(6), 0.8, 10.0, 2.0,
                                             rng.normal(size=7), bias, regularization=0.0)
        assert np.abs(J @ M_inv @ (tau - bias)).max() < 1e-10 * scale * np.abs(tau - bias).max()


def test_a_joint_the_task_does_not_move_gets_the_posture_torque_alone():
    """J = [1 0], M = I: N = diag(0, 1), τ = [K e + D (v_d − v), K_n (q_n − q) − D_n q̇] + bias."""
    K, zeta, K_n, D_n = 400.0, 0.5, 12.0, 3.0
    q, qd, q_n, bias = np.array([0.1, 0.2]), np.array([0.3, -0.4]), np.array([0.0, 0.5]), np.array([1.0, 2.0])
    _, _, N = law.operational_space(np.array([[1.0, 0.0]]), np.eye(2), regularization=0.0)
    np.testing.assert_array_equal(N, np.diag([0.0, 1.0]))
    tau = law.cartesian_impedance_torque(np.array([[1.0, 0.0]]), np.eye(2), q, qd, np.array([0.05]), np.array([0.2]),
                                         np.array([0.3]), np.array([K]), zeta, K_n, D_n, q_n, bias,
                                         regularization=0.0)
    D = 2 * zeta * math.sqrt(K)
    np.testing.assert_allclose(tau, [K * 0.05 + D * (0.2 - 0.3) + 1.0, K_n * 0.3 - D_n * -0.4 + 2.0], rtol=1e-14)


def test_orientation_error_is_the_world_axis_times_2_sin_half_angle():
    rng = np.random.default_rng(2)
    for _ in range(50):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        axis, angle, rotation = _random_rotation(rng)
        quat_d = np.zeros(4)
        mujoco.mju_mulQuat(quat_d, rotation, quat)  # rotate by angle about the world axis
        np.testing.assert_allclose(law.quaternion_product(rotation, quat), quat_d, atol=1e-15)
        expected = 2.0 * math.sin(abs(angle) / 2) * np.sign(angle) * axis
        for sd in (1, -1):
            for s in (1, -1):
                np.testing.assert_allclose(law.orientation_error(sd * quat_d, s * quat), expected, atol=1e-14)
    # Beyond π the short way round: 1.5π about z is −0.5π about z.
    z = np.array([0.0, 0.0, 1.0])
    quat_d = np.r_[math.cos(0.75 * math.pi), math.sin(0.75 * math.pi) * z]
    np.testing.assert_allclose(law.orientation_error(quat_d, np.r_[1.0, 0, 0, 0]), -math.sqrt(2) * z, atol=1e-15)
    np.testing.assert_allclose(law.pose_error([1.0, 2.0, 3.0], quat_d, [0.5, 2.0, 4.0], np.r_[1.0, 0, 0, 0]),
                               np.r_[0.5, 0.0, -1.0, -math.sqrt(2) * z], atol=1e-15)


def test_joint_modes_and_the_velocity_barrier_by_hand():
    q, qd, q_d, qd_d = np.array([0.1, -0.2]), np.array([0.5, -1.5]), np.array([0.3, 0.0]), np.array([0.1, 0.2])
    bias = np.array([1.0, -2.0])
    np.testing.assert_allclose(law.joint_impedance_torque(q, qd, q_d, qd_d, np.array([100.0, 50.0]),
                                                          np.array([10.0, 4.0]), bias),
                               [100 * 0.2 + 10 * -0.4 + 1.0, 50 * 0.2 + 4 * 1.7 - 2.0], rtol=1e-14)
    np.testing.assert_allclose(law.gravity_compensation_torque(qd, 5.0, bias), [1.0 - 2.5, -2.0 + 7.5])
    # Barrier from 1 rad/s on: nothing below, β × excess above, in both directions.
    np.testing.assert_allclose(law.velocity_barrier_torque(np.array([0.5, 1.2, -1.5, -0.9]), np.ones(4), 20.0),
                               [0.0, -4.0, 10.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(law.finger_servo_targets(np.array([0.2, 0.3]), np.array([4.0, -1.0]),
                                                        np.array([3.0, 3.0]), 0.2, 2.0), [0.1, 0.3])
    np.testing.assert_array_equal(law.finger_servo_targets(np.array([0.2]), np.array([9.0]), np.ones(1), 0.2, 0.0),
                                  [0.2])
    gravity = law.arm_torque("gravity_compensation", J=None, M_inv=None, bias=bias, q=q, qd=np.array([0.5, -1.5]),
                             x_err=None, v=None, v_d=None, q_t=q_d, qd_t=qd_d, K=None, zeta=0.0, K_null=0.0,
                             D_null=0.0, K_j=None, D_j=None, D_g=5.0, qd_soft=np.ones(2), beta=20.0)
    np.testing.assert_allclose(gravity, [1.0 - 2.5, -2.0 + 7.5 + 10.0])
    with pytest.raises(ValueError, match="unknown arm mode"):
        law.arm_torque("limp", J=None, M_inv=None, bias=bias, q=q, qd=qd, x_err=None, v=None, v_d=None, q_t=q,
                       qd_t=qd, K=None, zeta=0.0, K_null=0.0, D_null=0.0, K_j=None, D_j=None, D_g=0.0,
                       qd_soft=np.ones(2), beta=0.0)


# --- the loop against the reference on random gains and states -----------------------------------

@pytest.fixture(scope="module")
def bare_sim() -> Simulation:
    return Simulation.load()


def _random_config(rng) -> ControllerConfig:
    return ControllerConfig(
        cartesian=CartesianGains(rng.uniform(50.0, 3000.0), rng.uniform(5.0, 200.0), rng.uniform(0.1, 2.0),
                                 rng.uniform(0.0, 50.0), rng.uniform(0.0, 10.0)),
        joint=JointGains(rng.uniform(10.0, 500.0, 7), rng.uniform(1.0, 50.0, 7)),
        fingers=FingerGains(0.0 if rng.random() < 0.1 else rng.uniform(0.5, 10.0), rng.uniform(0.01, 0.1)),
        gravity_compensation_damping=rng.uniform(0.0, 20.0),
        velocity_margin=rng.uniform(0.5, 0.95),
        velocity_barrier_damping=rng.uniform(1.0, 50.0),
        # No stops: the law alone (the barrier's onset still flags the speeds).
        safety=SafetyLimits(math.inf, math.inf, math.inf, math.inf, max_velocity_ratio=10.0),
    )


def _random_state(sim, rng) -> None:
    """Random arm and finger positions and velocities (some beyond the barrier's onset), then the
    forward pass of a tick."""
    m, d, ix = sim.model, sim.data, sim.index
    d.qvel[:] = 0.0
    for arm in range(2):
        lower, upper = ix.arm_range[arm].T
        d.qpos[ix.arm_qpos[arm]] = rng.uniform(0.9 * lower, 0.9 * upper)
        d.qvel[ix.arm_dof[arm]] = rng.uniform(-1.0, 1.0, 7) * ix.arm_velocity_limit[arm]
        d.qpos[ix.hand_qpos[arm]] = rng.uniform(ix.finger_lower, ix.finger_upper)
        d.qvel[ix.hand_dof[arm]] = rng.uniform(-1.0, 1.0, 15) * ix.finger_velocity_limit[arm]
    mujoco.mj_step1(m, d)


def _mujoco_state(sim, arm) -> dict:
    """One arm's quantities straight from MuJoCo's data (not through the controller's arrays)."""
    m, d, ix = sim.model, sim.data, sim.index
    site, dof = int(ix.tcp_site[arm]), ix.arm_dof[arm]
    jac_p, jac_r = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jac_p, jac_r, site)
    J_full = np.r_[jac_p, jac_r]
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, d.site_xmat[site])
    return dict(J=J_full[:, dof], M_inv=np.linalg.inv(M)[np.ix_(dof, dof)],
                bias=d.qfrc_bias[dof] - d.qfrc_gravcomp[dof], q=d.qpos[ix.arm_qpos[arm]].copy(),
                qd=d.qvel[dof].copy(), p=d.site_xpos[site].copy(), quat=quat, v=J_full @ d.qvel,
                finger_qd=d.qvel[ix.hand_dof[arm]].copy())


def _random_targets(c: ImpedanceController, arm: int, rng) -> None:
    c.position_target[arm] = c.tcp_position[arm] + rng.normal(0.0, 0.05, 3)
    _, _, rotation = _random_rotation(rng)
    target = np.zeros(4)
    mujoco.mju_mulQuat(target, rotation, c.tcp_quaternion[arm])
    c.quaternion_target[arm] = target * rng.choice([-1.0, 1.0])
    c.velocity_target[arm] = rng.normal(0.0, 0.3, 6)
    c.joint_target[arm] = c.q[arm] + rng.normal(0.0, 0.3, 7)  # q_n or q_d
    if c.modes[arm] is ArmMode.JOINT:  # q̇_t = 0 in the other modes (set_mode's contract)
        c.joint_velocity_target[arm] = rng.normal(0.0, 0.5, 7)
    c.finger_target[arm] = rng.uniform(c.plant.index.finger_lower, c.plant.index.finger_upper)


def _expected(c: ImpedanceController, gains: CartesianGains, state: dict, arm: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference's torque and finger targets for one arm of the controller ``c``."""
    cfg, ix = c.config, c.plant.index
    K = np.r_[np.full(3, gains.translational_stiffness), np.full(3, gains.rotational_stiffness)]
    x_err = law.pose_error(c.position_target[arm], c.quaternion_target[arm], state["p"], state["quat"])
    tau = law.arm_torque(
        c.modes[arm], J=state["J"], M_inv=state["M_inv"], bias=state["bias"], q=state["q"], qd=state["qd"],
        x_err=x_err, v=state["v"], v_d=c.velocity_target[arm], q_t=c.joint_target[arm],
        qd_t=c.joint_velocity_target[arm], K=K, zeta=gains.damping_ratio, K_null=gains.nullspace_stiffness,
        D_null=gains.nullspace_damping, K_j=cfg.joint.stiffness, D_j=cfg.joint.damping,
        D_g=cfg.gravity_compensation_damping, qd_soft=cfg.velocity_margin * ix.arm_velocity_limit[arm],
        beta=cfg.velocity_barrier_damping)
    fingers = law.finger_servo_targets(c.finger_target[arm], state["finger_qd"],
                                       cfg.velocity_margin * ix.finger_velocity_limit[arm],
                                       0.01 * cfg.velocity_barrier_damping, cfg.fingers.stiffness)
    return tau, fingers


MODE_PAIRS = [(a, b) for a in ArmMode for b in ArmMode]


@pytest.mark.parametrize("kernel", ["compiled", "python"])
def test_the_loop_computes_the_reference_law_on_random_gains_and_states(bare_sim, kernel):
    """Every mode pair, 12 draws each: τ and the finger targets to 1e-9 of their size, the filtered
    wrench, the orientation error and the monitor's squared norms likewise."""
    if kernel == "compiled" and not JIT_ON:
        pytest.skip("NUMBA_DISABLE_JIT=1: the compiled kernel is the Python one")
    sim, rng = bare_sim, np.random.default_rng(20240611)
    d, ix = sim.data, sim.index
    a = sim.model.opt.timestep / 0.010
    barrier_active = finger_barrier_active = 0
    for draw in range(12 * len(MODE_PAIRS)):
        modes = MODE_PAIRS[draw % len(MODE_PAIRS)]
        _random_state(sim, rng)
        c = ImpedanceController(MujocoPlant(sim.model, d, ix), _random_config(rng), kernel=kernel)
        gains = [_random_config(rng).cartesian for _ in modes]  # per arm, not the config's
        for arm, mode in enumerate(modes):
            c.set_cartesian_gains(arm, gains[arm])
            c.set_mode(arm, mode)
            _random_targets(c, arm, rng)
        c.refresh_dynamics()
        states = [_mujoco_state(sim, arm) for arm in range(2)]
        # Two ticks, so that the wrench filter has a past: F = a J̄ᵀ τ_c + (1 − a) F_prev.
        d.qfrc_constraint[ix.arm_dof] = rng.normal(0.0, 5.0, (2, 7))
        assert c.compute() == []
        previous = c.external_wrench.copy()
        d.qfrc_constraint[ix.arm_dof] = rng.normal(0.0, 5.0, (2, 7))
        assert c.compute() == []
        for arm, state in enumerate(states):
            tau, fingers = _expected(c, gains[arm], state, arm)
            got = d.ctrl[ix.arm_actuator[arm]]
            assert np.abs(got - tau).max() <= 1e-9 * np.abs(tau).max(), (draw, modes, arm, got - tau)
            np.testing.assert_allclose(d.ctrl[ix.hand_actuator[arm]], fingers, rtol=1e-12, atol=1e-12)
            _, J_bar, _ = law.operational_space(state["J"], state["M_inv"])
            wrench = law.filtered_wrench(J_bar, d.qfrc_constraint[ix.arm_dof[arm]], previous[arm], a)
            np.testing.assert_allclose(c.external_wrench[arm], wrench, rtol=1e-9, atol=1e-9 * np.abs(wrench).max())
            e_rot = law.orientation_error(c.quaternion_target[arm], state["quat"])
            np.testing.assert_allclose(c.orientation_error[arm], e_rot, atol=1e-12)
            e_p = c.position_target[arm] - state["p"]
            norms = [wrench[:3] @ wrench[:3], wrench[3:] @ wrench[3:], e_rot @ e_rot, e_p @ e_p]
            np.testing.assert_allclose(c._row[arm, controller_module._B_NORMS:], norms, rtol=1e-8, atol=1e-12)
            soft = c.config.velocity_margin * ix.arm_velocity_limit[arm]
            barrier_active += bool(np.any(np.abs(state["qd"]) > soft))
            finger_barrier_active += bool(np.any(np.abs(state["finger_qd"]) > c.config.velocity_margin * 3.0)
                                          and c.config.fingers.stiffness > 0)
    assert barrier_active > 50 and finger_barrier_active > 50  # the barrier was part of most draws


def test_the_monitor_flags_exactly_the_values_beyond_their_bounds(bare_sim):
    sim, rng = bare_sim, np.random.default_rng(5)
    _random_state(sim, rng)
    c = ImpedanceController(MujocoPlant(sim.model, sim.data, sim.index), _random_config(rng))
    for arm in range(2):
        c.set_mode(arm, ArmMode.CARTESIAN)
        _random_targets(c, arm, rng)
    c.refresh_dynamics()
    sim.data.qfrc_constraint[sim.index.arm_dof] = rng.normal(0.0, 5.0, (2, 7))
    c.compute()
    monitored = np.abs(c._monitor.copy())
    c._monitor_bound[:] = monitored * rng.choice([0.5, 2.0], monitored.shape)  # about half beyond
    sim.data.qfrc_constraint[sim.index.arm_dof] = 0.0
    c._wrench_input[:, 7:] = c.external_wrench / (1.0 - c._wrench_filter)  # the same F again
    c.compute()
    np.testing.assert_allclose(np.abs(c._monitor), monitored, rtol=1e-12, atol=1e-15)
    expected = monitored > c._monitor_bound
    assert 0 < expected.sum() < expected.size
    np.testing.assert_array_equal(c._monitor_flags, expected)


def test_an_unknown_kernel_is_refused(bare_sim):
    with pytest.raises(ValueError, match="unknown kernel 'fast'"):
        ImpedanceController(MujocoPlant(bare_sim.model, bare_sim.data, bare_sim.index), kernel="fast")


# --- the two kernels against each other -------------------------------------------------------------

def _closed_loop_run(monkeypatch, kernel: str) -> np.ndarray:
    """Every tick's ctrl and qpos through all three modes, a contact and the velocity barrier."""
    with monkeypatch.context() as patch:
        patch.setitem(TICK_KERNELS, "compiled", TICK_KERNELS[kernel])  # what Simulation builds
        sim = Simulation.load()
    out = []

    def run(ticks):
        for _ in range(ticks):
            sim.step()
            out.append(np.r_[sim.data.ctrl, sim.data.qpos])

    p, q = sim.tcp_pose("right")
    sim.submit(ExecuteReference("right", minimum_jerk_reference(p, q, p + [0.05, 0.0, -0.1], q, 0.3)))
    sim.submit(GoToPosture("left", sim.controller.q[0] + 0.2, np.full(15, 0.3), duration=0.2))
    run(250)
    sim.submit(GravityCompensation("left", record=False))
    sim.data.qvel[sim.index.arm_dof[0, 2]] = 0.95 * sim.index.arm_velocity_limit[0, 2]
    sim.data.qvel[sim.index.hand_dof[1, 4]] = 0.95 * sim.index.finger_velocity_limit[1, 4]
    run(50)
    assert not sim.events
    return np.array(out)


@pytest.mark.skipif(not JIT_ON, reason="NUMBA_DISABLE_JIT=1: one kernel only")
def test_the_compiled_and_python_kernels_agree_to_the_bit(monkeypatch):
    """So a run with the JIT off (CI, a debugger) gives the recordings of a compiled run."""
    np.testing.assert_array_equal(_closed_loop_run(monkeypatch, "compiled"), _closed_loop_run(monkeypatch, "python"))
