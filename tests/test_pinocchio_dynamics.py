"""The controller's torques from Pinocchio (``dmpctl.robot.dynamics``) equal those it computes from MuJoCo.

On seeded random states of both arms and hands (positions anywhere in their ranges, speeds up to
the limits, each distal finger joint at its medial one, as MuJoCo's joint equality holds it),
MuJoCo's forward pass of the shipped scene gives what the controller reads (``refresh_dynamics``:
``mj_jacSite``, ``mj_solveM``; ``qfrc_bias − qfrc_gravcomp``) and ``ArmDynamics`` computes the same
from the robot's joint state by name. Compared: TCP pose and velocity, J, the arm's blocks of M
and M⁻¹, the bias, the compensated gravity, and the torque of the plain law
(``dmpctl.sim.impedance_law``) from Pinocchio's quantities against the controller's own ``ctrl``,
with random gains, modes and targets. Two Pinocchio models of darias.xml:

- ``mujoco_tree`` (``pin.buildModelFromMJCF``): MuJoCo's own tree, the distal joints free in M as
  in MuJoCo's; everything agrees to rounding.
- ``coupled`` (``build_pinocchio_model``, the robot's model: each distal joint a mimic of its
  medial one, as the hand's tendon couples them). M's arm block, J, the bias agree to rounding;
  M⁻¹ does not: MuJoCo's M has the distal joints free (the equality acts through constraint
  forces, which the controller's M⁻¹ leaves out), the mimic model ties them. Exactly, the tied
  inverse is M⁻¹ − M⁻¹Aᵀ(A M⁻¹ Aᵀ)⁻¹ A M⁻¹ with A MuJoCo's equality rows (``finger_coupling``):
  Pinocchio's M⁻¹ is checked against that to rounding, the torque against the plain law on it,
  and the coupling itself is bounded: ≤ 1e-3 of max |M⁻¹| (seen ≤ 3e-4 over 540 draws), and the
  controller's own torque within 1e-3 of max |τ| of Pinocchio's (seen ≤ 2.4e-4).

Tolerances (``TOLERANCES``, the worst error over the draws as a ratio of them), and why:

- pose, J (absolute: m, unit quaternion, m/rad): 1e-12; J q̇: 1e-11 (q̇ up to 3.6 rad/s). Both
  libraries chain the same 8 rigid transforms in float64, rounding ≈ 8 ε · 1.5 m ≈ 3e-15 (seen
  6e-15). A wrong frame is 0.05 m off; even 1 µm and 1 µrad fail by 1e6.
- M (relative to max |M|): 1e-12. The same CRBA sums (seen 1e-14); the smallest arm armature,
  0.03 kg m², is 1e-2 of max |M|.
- M⁻¹ (relative to max |M⁻¹|): 1e-10: rounding times cond(M) (≲ 1e4; seen 3e-14). One finger
  joint's rotor, 2e-4 kg m² far down the hand, fails it by 1e8.
- bias, compensated gravity (relative to max(1 N m, max |bias|)): 1e-11 (seen 1e-14).
- torque (relative to max |τ|): 1e-9, the controller's layout against the plain law (the bound of
  ``tests/test_impedance_law.py``), Λ = (J M⁻¹ Jᵀ + εI)⁻¹ amplifying its inputs' rounding
  (seen 5e-12).

Last, each tolerance is shown to be a boundary: one mutation each (no armature, a wrong or
slightly shifted frame, the wrong reference frame, no gravity, no gravity compensation, no
Coriolis, massless fingers, a welded hand, ...) fails exactly the checks it should.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from collections.abc import Callable

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pin = pytest.importorskip("pinocchio")

from dmpctl.robot import SIDES, dynamics  # noqa: E402
from dmpctl.robot.dynamics import ArmDynamics, ArmQuantities  # noqa: E402
from dmpctl.robot.index import RobotIndex  # noqa: E402
from dmpctl.robot.model import DEFAULT_ROBOT_XML, DEFAULT_SCENE_XML, build_pinocchio_model  # noqa: E402
from dmpctl.sim import impedance_law as law  # noqa: E402
from dmpctl.sim.controller import (  # noqa: E402
    ArmMode,
    CartesianGains,
    ControllerConfig,
    FingerGains,
    ImpedanceController,
    JointGains,
)
from dmpctl.sim.plant import MujocoPlant  # noqa: E402
from dmpctl.sim.safety import SafetyLimits  # noqa: E402

TOLERANCES = {"position": 1e-12, "rotation": 1e-12, "jacobian": 1e-12, "velocity": 1e-11, "inertia": 1e-12,
              "inverse_inertia": 1e-10, "bias": 1e-11, "compensated_gravity": 1e-11, "torque": 1e-9,
              "coupling": 1e-3, "coupling_torque": 1e-3}
MODELS: dict[str, Callable[[], pin.Model]] = {
    "mujoco_tree": lambda: pin.buildModelFromMJCF(str(DEFAULT_ROBOT_XML)),
    "coupled": build_pinocchio_model,
}
MODE_PAIRS = [(a, b) for a in ArmMode for b in ArmMode]


@dataclasses.dataclass
class Scene:
    model: mujoco.MjModel
    data: mujoco.MjData
    index: RobotIndex
    joints: dict[str, tuple[int, int]]  # robot joint name -> (qpos, dof) address


@pytest.fixture(scope="module")
def scene() -> Scene:
    """The shipped scene: its objects' free joints shift the robot's addresses (all by name)."""
    m = mujoco.MjModel.from_xml_path(str(DEFAULT_SCENE_XML))
    robot = mujoco.MjModel.from_xml_path(str(DEFAULT_ROBOT_XML))
    names = [robot.joint(j).name for j in range(robot.njnt)]
    joints = {n: (int(m.jnt_qposadr[m.joint(n).id]), int(m.jnt_dofadr[m.joint(n).id])) for n in names}
    return Scene(m, mujoco.MjData(m), RobotIndex.from_model(m), joints)


@pytest.fixture(scope="module")
def pinocchio_models() -> dict[str, pin.Model]:
    return {name: build() for name, build in MODELS.items()}


COMPENSATED = dynamics.mjcf_gravity_compensation(DEFAULT_ROBOT_XML)


def random_state(sc: Scene, rng: np.random.Generator) -> None:
    """Arms and hands anywhere in their ranges, speeds up to their limits (some beyond the barrier's
    onset), distal joints at the medial ones; then MuJoCo's forward pass."""
    m, d, ix = sc.model, sc.data, sc.index
    d.qpos[:], d.qvel[:] = m.qpos0, 0.0
    for arm in range(2):
        lower, upper = ix.arm_range[arm].T
        d.qpos[ix.arm_qpos[arm]] = rng.uniform(lower, upper)
        d.qvel[ix.arm_dof[arm]] = rng.uniform(-1.0, 1.0, 7) * ix.arm_velocity_limit[arm]
        d.qpos[ix.hand_qpos[arm]] = rng.uniform(ix.finger_lower, ix.finger_upper)
        d.qvel[ix.hand_dof[arm]] = rng.uniform(-1.0, 1.0, 15) * ix.finger_velocity_limit[arm]
        d.qpos[ix.hand_distal_qpos[arm]] = d.qpos[ix.hand_qpos[arm, 2::3]]
        d.qvel[ix.hand_distal_dof[arm]] = d.qvel[ix.hand_dof[arm, 2::3]]
    mujoco.mj_forward(m, d)


def joint_state_by_name(sc: Scene) -> tuple[dict[str, float], dict[str, float]]:
    """What a robot reports: every joint's angle and speed by name."""
    d = sc.data
    return ({n: float(d.qpos[a]) for n, (a, _) in sc.joints.items()},
            {n: float(d.qvel[v]) for n, (_, v) in sc.joints.items()})


def mujoco_quantities(sc: Scene, arm: int) -> ArmQuantities:
    """One arm's quantities as the controller takes them from MuJoCo (``refresh_dynamics``: mj_jacSite
    and mj_solveM on MuJoCo's factorization; ``qfrc_bias`` and ``qfrc_gravcomp``)."""
    m, d, ix = sc.model, sc.data, sc.index
    site, dof = int(ix.tcp_site[arm]), ix.arm_dof[arm]
    jac_p, jac_r = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jac_p, jac_r, site)
    J = np.r_[jac_p, jac_r]
    assert not J[:, np.setdiff1d(np.arange(m.nv), dof)].any()  # the TCP moves with its arm's joints only
    unit = np.zeros((7, m.nv))
    unit[np.arange(7), dof] = 1.0
    minv_rows = np.zeros((7, m.nv))
    mujoco.mj_solveM(m, d, minv_rows, unit)  # rows of M⁻¹ (symmetric): the arm's
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, d.site_xmat[site])
    return ArmQuantities(q=d.qpos[ix.arm_qpos[arm]].copy(), qd=d.qvel[dof].copy(), position=d.site_xpos[site].copy(),
                         quaternion=quat * math.copysign(1.0, quat[0]), jacobian=J[:, dof], velocity=J @ d.qvel,
                         inertia=M[np.ix_(dof, dof)], inverse_inertia=minv_rows[:, dof],
                         bias=d.qfrc_bias[dof].copy(), compensated_gravity=d.qfrc_gravcomp[dof].copy())


def random_config(rng: np.random.Generator) -> ControllerConfig:
    """Random gains of every mode (as tests/test_impedance_law.py draws them), no safety stops."""
    return ControllerConfig(
        cartesian=CartesianGains(rng.uniform(50.0, 3000.0), rng.uniform(5.0, 200.0), rng.uniform(0.1, 2.0),
                                 rng.uniform(0.0, 50.0), rng.uniform(0.0, 10.0)),
        joint=JointGains(rng.uniform(10.0, 500.0, 7), rng.uniform(1.0, 50.0, 7)),
        fingers=FingerGains(rng.uniform(0.5, 10.0), rng.uniform(0.01, 0.1)),
        gravity_compensation_damping=rng.uniform(0.0, 20.0), velocity_margin=rng.uniform(0.5, 0.95),
        velocity_barrier_damping=rng.uniform(1.0, 50.0),
        safety=SafetyLimits(math.inf, math.inf, math.inf, math.inf, max_velocity_ratio=10.0))


def random_targets(c: ImpedanceController, arm: int, rng: np.random.Generator) -> None:
    c.position_target[arm] = c.tcp_position[arm] + rng.normal(0.0, 0.05, 3)
    axis = rng.normal(size=3)
    angle = rng.uniform(-math.pi, math.pi)
    rotation = np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis / np.linalg.norm(axis)]
    c.quaternion_target[arm] = law.quaternion_product(rotation, c.tcp_quaternion[arm]) * rng.choice([-1.0, 1.0])
    c.velocity_target[arm] = rng.normal(0.0, 0.3, 6)
    c.joint_target[arm] = c.q[arm] + rng.normal(0.0, 0.3, 7)  # q_n or q_d
    if c.modes[arm] is ArmMode.JOINT:
        c.joint_velocity_target[arm] = rng.normal(0.0, 0.5, 7)


def commanded_torque(x: ArmQuantities, c: ImpedanceController, arm: int) -> np.ndarray:
    """The plain law's torque for the controller ``c``'s mode, gains and targets of ``arm``, from the
    arm's quantities ``x`` (from Pinocchio: the controller's torque where no MuJoCo runs)."""
    cfg, ix = c.config, c.plant.index
    x_err = law.pose_error(c.position_target[arm], c.quaternion_target[arm], x.position, x.quaternion)
    return law.arm_torque(
        c.modes[arm], **x.law_inputs(), x_err=x_err, v_d=c.velocity_target[arm], q_t=c.joint_target[arm],
        qd_t=c.joint_velocity_target[arm], K=c.stiffness[arm], zeta=float(c.damping_ratio[arm]),
        K_null=float(c.nullspace_stiffness[arm, 0]), D_null=float(c.nullspace_damping[arm, 0]),
        K_j=cfg.joint.stiffness, D_j=cfg.joint.damping, D_g=cfg.gravity_compensation_damping,
        qd_soft=cfg.velocity_margin * ix.arm_velocity_limit[arm], beta=cfg.velocity_barrier_damping)


def quaternion_distance(a: np.ndarray, b: np.ndarray) -> float:
    return float(min(np.abs(a - b).max(), np.abs(a + b).max()))


def finger_coupling(sc: Scene, arm: int) -> np.ndarray:
    """What tying each distal finger joint rigidly to its medial one takes off the arm's block of M⁻¹:
    [M⁻¹Aᵀ (A M⁻¹ Aᵀ)⁻¹ A M⁻¹]_arm, A the hand's joint equalities (q_j3 − q_j2 = 0) as MuJoCo's model
    states them. (M⁻¹ − M⁻¹Aᵀ(AM⁻¹Aᵀ)⁻¹AM⁻¹ = G (Gᵀ M G)⁻¹ Gᵀ for G spanning A's null space: the
    mimic model's inverse.) Positive semi-definite: the tied hand makes the arm a little heavier."""
    m, d, ix = sc.model, sc.data, sc.index
    hand = set(ix.hand_dof[arm]) | set(ix.hand_distal_dof[arm])
    rows = []
    for e in np.flatnonzero(m.eq_type == mujoco.mjtEq.mjEQ_JOINT):
        j1, j2 = m.eq_obj1id[e], m.eq_obj2id[e]
        if m.jnt_dofadr[j1] not in hand:
            continue
        assert m.eq_active0[e] and m.eq_data[e, 0] == 0.0 and not m.eq_data[e, 2:5].any()  # q1 = c1 q2
        row = np.zeros(m.nv)
        row[m.jnt_dofadr[j1]], row[m.jnt_dofadr[j2]] = 1.0, -m.eq_data[e, 1]
        rows.append(row)
    A = np.array(rows)
    assert A.shape == (5, m.nv)
    minv_at = np.zeros_like(A)
    mujoco.mj_solveM(m, d, minv_at, A)  # rows of A M⁻¹
    dof = ix.arm_dof[arm]
    return minv_at[:, dof].T @ np.linalg.solve(A @ minv_at.T, minv_at[:, dof])


def compare(sc: Scene, arms: dict[str, ArmDynamics], kind: str, seed: int, draws: int) -> dict[str, float]:
    """The worst error of each quantity over ``draws`` random states, mode pairs, gains and targets,
    as a ratio of its tolerance (≤ 1: agrees)."""
    rng = np.random.default_rng(seed)
    m, d, ix = sc.model, sc.data, sc.index
    worst = dict.fromkeys(TOLERANCES, 0.0)

    def record(name: str, error: float, tolerance: float) -> None:
        worst[name] = max(worst[name], error / tolerance)

    for draw in range(draws):
        random_state(sc, rng)
        q, v = dynamics.joint_state(arms[SIDES[0]].model, *joint_state_by_name(sc))
        c = ImpedanceController(MujocoPlant(m, d, ix), random_config(rng), kernel="python")
        modes = MODE_PAIRS[draw % len(MODE_PAIRS)]
        for arm, mode in enumerate(modes):
            c.set_cartesian_gains(arm, random_config(rng).cartesian)
            c.set_mode(arm, mode)
            random_targets(c, arm, rng)
        c.refresh_dynamics()
        assert c.compute() == []
        for arm, side in enumerate(SIDES):
            ref, x = mujoco_quantities(sc, arm), arms[side].compute(q, v)
            np.testing.assert_array_equal(x.q, ref.q)
            tau_controller = d.ctrl[ix.arm_actuator[arm]]  # the controller's own torque, from MuJoCo
            tau = commanded_torque(x, c, arm)
            tau_scale = np.abs(tau_controller).max()
            if kind == "coupled":  # MuJoCo's quantities with the fingers' coupling made rigid
                coupling = finger_coupling(sc, arm)
                record("coupling", np.abs(coupling).max() / np.abs(ref.inverse_inertia).max(), TOLERANCES["coupling"])
                ref = dataclasses.replace(ref, inverse_inertia=ref.inverse_inertia - coupling)
                record("coupling_torque", np.abs(tau - tau_controller).max() / tau_scale, TOLERANCES["coupling_torque"])
                tau_controller = commanded_torque(ref, c, arm)
            record("position", np.abs(x.position - ref.position).max(), TOLERANCES["position"])
            record("rotation", quaternion_distance(x.quaternion, ref.quaternion), TOLERANCES["rotation"])
            record("jacobian", np.abs(x.jacobian - ref.jacobian).max(), TOLERANCES["jacobian"])
            record("velocity", np.abs(x.velocity - ref.velocity).max(), TOLERANCES["velocity"])
            record("inertia", np.abs(x.inertia - ref.inertia).max() / np.abs(ref.inertia).max(), TOLERANCES["inertia"])
            record("inverse_inertia", np.abs(x.inverse_inertia - ref.inverse_inertia).max()
                   / np.abs(ref.inverse_inertia).max(), TOLERANCES["inverse_inertia"])
            scale = max(1.0, np.abs(ref.bias).max())
            record("bias", np.abs(x.bias - ref.bias).max() / scale, TOLERANCES["bias"])
            record("compensated_gravity", np.abs(x.compensated_gravity - ref.compensated_gravity).max() / scale,
                   TOLERANCES["compensated_gravity"])
            record("torque", np.abs(tau - tau_controller).max() / tau_scale, TOLERANCES["torque"])
    if kind != "coupled":
        del worst["coupling"], worst["coupling_torque"]
    return worst


def arm_dynamics(model: pin.Model, **kwargs) -> dict[str, ArmDynamics]:
    return {side: ArmDynamics(model, side, COMPENSATED, **kwargs) for side in SIDES}


@pytest.mark.parametrize("kind", list(MODELS))
def test_the_controller_computes_the_same_torques_from_pinocchio_as_from_mujoco(scene, pinocchio_models, kind):
    """Every mode pair, 4 draws each: every quantity and the torque within its tolerance."""
    worst = compare(scene, arm_dynamics(pinocchio_models[kind]), kind, seed=20240612, draws=4 * len(MODE_PAIRS))
    assert max(worst.values()) <= 1.0, worst


def test_the_robot_files_armature_and_gravity_reach_pinocchio(scene, pinocchio_models):
    """M includes the rotor inertia: the arms' armature in Pinocchio is MuJoCo's (both read darias.xml);
    the coupled model's medial joints carry their distal joints' too; gravity is the same."""
    m, ix = scene.model, scene.index
    for kind, model in pinocchio_models.items():
        np.testing.assert_allclose(model.gravity.linear, m.opt.gravity, rtol=0, atol=0)
        for arm, side in enumerate(SIDES):
            v = ArmDynamics(model, side).arm_v
            np.testing.assert_array_equal(model.armature[v], m.dof_armature[ix.arm_dof[arm]])
            assert m.dof_armature[ix.arm_dof[arm]].min() >= 0.03
            medial = [model.joints[model.getJointId(f"{side}_{finger}_j2")].idx_v for finger in ("thumb", "index")]
            distal = m.dof_armature[ix.hand_distal_dof[arm, :2]]
            expected = m.dof_armature[ix.hand_dof[arm, 2::3][:2]] + (distal if kind == "coupled" else 0.0)
            np.testing.assert_allclose(model.armature[medial], expected, rtol=1e-15)
    assert set(COMPENSATED.values()) == {1.0}
    assert set(COMPENSATED) == {scene.model.joint(j).name for j in range(scene.model.njnt)
                                        if scene.model.body_gravcomp[scene.model.jnt_bodyid[j]] > 0}


def test_joint_state_is_by_name_and_refuses_a_missing_joint(pinocchio_models):
    model = pinocchio_models["coupled"]
    names = dynamics.independent_joints(model)
    assert len(names) == model.nq == 44 and "left_thumb_j3" not in names
    positions = {name: 0.01 * k for k, name in enumerate(names)} | {"left_thumb_j3": 9.0, "eggplant": 1.0}
    q, v = dynamics.joint_state(model, positions, {"right_a2": 0.5})
    np.testing.assert_array_equal(q, 0.01 * np.arange(44))  # independent joints are in q order
    assert v[model.joints[model.getJointId("right_a2")].idx_v] == 0.5 and np.count_nonzero(v) == 1
    del positions["right_a7"]
    with pytest.raises(KeyError, match="right_a7"):
        dynamics.joint_state(model, positions)
    with pytest.raises(ValueError, match="no frame 'left_wrist'"):
        ArmDynamics(model, "left", tcp_frame="left_wrist")
    with pytest.raises(ValueError, match="shapes"):
        ArmDynamics(model, "left").compute(q[:-1], v)


def test_the_module_runs_where_no_mujoco_does():
    """Importing it loads neither MuJoCo nor the layers above the robot's."""
    code = ("import sys, dmpctl.robot.dynamics; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'numba') or m.startswith('dmpctl.sim')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_gravity_compensation_is_read_per_joint_or_refused(tmp_path):
    robot = tmp_path / "robot.xml"
    robot.write_text('<mujoco><worldbody><body name="a" gravcomp="0.5"><joint name="ja"/>'
                     '<body name="b" gravcomp="1"><joint name="jb"/></body></body></worldbody></mujoco>')
    assert dynamics.mjcf_gravity_compensation(robot) == {"ja": 0.5, "jb": 1.0}
    robot.write_text('<mujoco><worldbody><body name="a" gravcomp="1"><joint name="ja"/>'
                     '<body name="welded"/></body></worldbody></mujoco>')  # Pinocchio merges 'welded' into ja
    with pytest.raises(ValueError, match="body 'a' has gravcomp"):
        dynamics.mjcf_gravity_compensation(robot)


# --- each tolerance is a boundary: one thing broken, its check fails --------------------------------

def _no_armature(model, monkeypatch):
    model.armature[:] = 0.0
    return arm_dynamics(model)


def _no_arm_armature(model, monkeypatch):
    for side in SIDES:
        model.armature[ArmDynamics(model, side).arm_v] = 0.0
    return arm_dynamics(model)


def _one_finger_armature_dropped(model, monkeypatch):  # 2e-4 kg m² on one finger joint
    model.armature[model.joints[model.getJointId("right_index_j1")].idx_v] = 0.0
    model.armature[model.joints[model.getJointId("left_index_j1")].idx_v] = 0.0
    return arm_dynamics(model)


def _flange_frame(model, monkeypatch):
    return {side: ArmDynamics(model, side, COMPENSATED, tcp_frame=f"{side}_flange") for side in SIDES}


def _palm_frame(model, monkeypatch):  # 5.6 cm from the TCP, on the same body
    return {side: ArmDynamics(model, side, COMPENSATED, tcp_frame=f"{side}_palm") for side in SIDES}


def _local_frame(model, monkeypatch):
    monkeypatch.setattr(dynamics, "WORLD_ALIGNED", pin.ReferenceFrame.LOCAL)
    return arm_dynamics(model)


def _no_gravity(model, monkeypatch):
    model.gravity = pin.Motion.Zero()
    return arm_dynamics(model)


def _no_gravity_compensation(model, monkeypatch):
    return {side: ArmDynamics(model, side, {}) for side in SIDES}


def _fingers_massless(model, monkeypatch):  # the hands' flexing links (0.5 kg a hand) off the arm
    for name in COMPENSATED:
        model.inertias[model.getJointId(name)] = pin.Inertia.Zero()
    return arm_dynamics(model)


def _no_coriolis(model, monkeypatch):
    arms = arm_dynamics(model)
    for dyn in arms.values():
        compute = dyn.compute

        def gravity_only(q, v, compute=compute):
            return dataclasses.replace(compute(q, v), bias=compute(q, np.zeros_like(v)).bias)
        monkeypatch.setattr(dyn, "compute", gravity_only)
    return arms


def _welded_hand_inverse(model, monkeypatch):  # M_aa⁻¹ for the block of M⁻¹: the fingers' coupling ignored
    arms = arm_dynamics(model)
    for dyn in arms.values():
        compute = dyn.compute

        def welded(q, v, compute=compute):
            x = compute(q, v)
            return dataclasses.replace(x, inverse_inertia=np.linalg.inv(x.inertia))
        monkeypatch.setattr(dyn, "compute", welded)
    return arms


def _tcp_a_micrometre_and_microradian_off(model, monkeypatch):  # the smallest frame error the checks see
    for side in SIDES:
        frame = model.frames[model.getFrameId(f"{side}_tcp")]
        frame.placement = frame.placement * pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, 1e-6), np.array([1e-6, 0.0, 0.0]))
        model.frames[model.getFrameId(f"{side}_tcp")] = frame
    return arm_dynamics(model)


def _distal_armature_not_carried(model, monkeypatch):  # the mimic drops j3's rotor; j2 must carry it
    for side in SIDES:
        for finger in ("thumb", "index", "middle", "ring", "little"):
            model.armature[model.joints[model.getJointId(f"{side}_{finger}_j2")].idx_v] -= 2e-4
    return arm_dynamics(model)


#: (mutation, model, the checks that must fail). In the coupled model a torque off by more than
#: 1e-3 also fails the coupling's bound on the controller's torque.
MUTATIONS = [
    (_no_armature, "coupled", {"inertia", "inverse_inertia", "torque", "coupling_torque"}),
    (_no_arm_armature, "coupled", {"inertia", "inverse_inertia", "torque", "coupling_torque"}),
    (_no_arm_armature, "mujoco_tree", {"inertia", "inverse_inertia", "torque"}),
    (_one_finger_armature_dropped, "mujoco_tree", {"inverse_inertia", "torque"}),
    (_distal_armature_not_carried, "coupled", {"inverse_inertia", "torque"}),
    (_flange_frame, "coupled", {"position", "jacobian", "velocity", "torque", "coupling_torque"}),  # same axes
    (_palm_frame, "coupled", {"position", "jacobian", "velocity", "torque", "coupling_torque"}),
    (_tcp_a_micrometre_and_microradian_off, "coupled", {"position", "rotation", "jacobian", "velocity", "torque"}),
    (_local_frame, "coupled", {"jacobian", "velocity", "torque", "coupling_torque"}),
    (_no_gravity, "coupled", {"bias", "compensated_gravity", "torque", "coupling_torque"}),
    (_no_gravity_compensation, "coupled", {"compensated_gravity", "torque", "coupling_torque"}),
    (_fingers_massless, "coupled", {"inertia", "inverse_inertia", "bias", "compensated_gravity", "torque",
                                    "coupling_torque"}),
    (_no_coriolis, "coupled", {"bias", "torque", "coupling_torque"}),
    (_welded_hand_inverse, "mujoco_tree", {"inverse_inertia", "torque"}),
    (_welded_hand_inverse, "coupled", {"inverse_inertia", "torque", "coupling_torque"}),
]


@pytest.mark.parametrize(("mutation", "kind", "failing"), MUTATIONS, ids=[f"{m.__name__[1:]}-{k}" for m, k, _ in MUTATIONS])
def test_each_mutation_fails_its_check(scene, pinocchio_models, monkeypatch, mutation, kind, failing):
    arms = mutation(pin.Model(pinocchio_models[kind]), monkeypatch)
    worst = compare(scene, arms, kind, seed=7, draws=len(MODE_PAIRS))
    failed = {name for name, ratio in worst.items() if ratio > 1.0}
    assert failed == failing, worst
