"""Darias: MuJoCo and Pinocchio read the same robot and agree on its kinematics and dynamics."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pin = pytest.importorskip("pinocchio")

from dmpctl.robot import FINGERS, SIDES, Darias  # noqa: E402
from dmpctl.robot import darias as spec  # noqa: E402
from dmpctl.robot.model import DEFAULT_ROBOT_XML  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def robot() -> Darias:
    """The robot alone (darias.xml) in both libraries."""
    return Darias.load(scene=DEFAULT_ROBOT_XML)


def random_configurations(robot: Darias, count: int, seed: int = 0):
    """Random robot states within the joint limits, distal joints equal to medial ones."""
    rng = np.random.default_rng(seed)
    m = robot.model
    for _ in range(count):
        qpos = m.qpos0.copy()
        for side in SIDES:
            arm, hand = robot.arms[side], robot.hands[side]
            qpos[arm.qpos] = rng.uniform(arm.lower, arm.upper)
            qpos[hand.qpos] = rng.uniform(hand.lower, hand.upper)
            qpos[hand.distal_qpos] = qpos[hand.qpos[2::3]]
        qvel = rng.normal(0.0, 1.0, m.nv)
        for side in SIDES:
            hand = robot.hands[side]
            qvel[hand.distal_dof] = qvel[hand.dof[2::3]]
        yield qpos, qvel


def set_state(robot: Darias, qpos, qvel) -> None:
    robot.data.qpos[:] = qpos
    robot.data.qvel[:] = qvel
    mujoco.mj_forward(robot.model, robot.data)
    robot.update_kinematics()


def coupling_matrix(robot: Darias) -> np.ndarray:
    """G (MuJoCo nv x Pinocchio nv): MuJoCo velocities of the robot from Pinocchio's."""
    m, pm = robot.model, robot.pin_model
    G = np.zeros((m.nv, pm.nv))
    for j in range(1, pm.njoints):
        name = pm.names[j]
        joint = pm.joints[j]
        mj_dof = m.jnt_dofadr[m.joint(name).id]
        if joint.nv == 1:
            G[mj_dof, joint.idx_v] = 1.0
        else:  # a mimic: follows the medial joint 1:1
            medial = name[:-1] + "2"
            G[mj_dof, pm.joints[pm.getJointId(medial)].idx_v] = 1.0
    return G


def test_both_libraries_read_the_same_robot(robot):
    m, pm = robot.model, robot.pin_model
    assert (m.nq, m.nv, m.nu) == (54, 54, 44)
    assert (pm.nq, pm.nv) == (44, 44)
    pin_names = [pm.names[j] for j in range(1, pm.njoints)]
    mj_names = [m.joint(j).name for j in range(m.njnt)]
    assert sorted(pin_names) == sorted(mj_names)
    for name in pin_names:
        joint = pm.joints[pm.getJointId(name)]
        if joint.nq == 0:
            continue
        j = m.joint(name).id
        assert pm.lowerPositionLimit[joint.idx_q] == pytest.approx(m.jnt_range[j, 0])
        assert pm.upperPositionLimit[joint.idx_q] == pytest.approx(m.jnt_range[j, 1])
        assert pm.effortLimit[joint.idx_v] == pytest.approx(m.jnt_actfrcrange[j, 1])
    for side in SIDES:
        arm = robot.arms[side]
        np.testing.assert_allclose(pm.velocityLimit[arm.pin_v], spec.ARM_VELOCITY_LIMIT)
        np.testing.assert_allclose(m.actuator_ctrlrange[arm.actuators, 1], spec.ARM_TORQUE_LIMIT)
        hand = robot.hands[side]
        assert len(hand.actuators) == 15
        # The hand's firmware impedance: position servos, torque-limited, targets allowed a
        # margin beyond the joint range.
        np.testing.assert_allclose(m.actuator_forcerange[hand.actuators, 1],
                                   np.tile(spec.FINGER_TORQUE_LIMIT, 5))
        assert m.actuator_forcelimited[hand.actuators].all() and m.actuator_ctrllimited[hand.actuators].all()
        np.testing.assert_allclose(m.actuator_ctrlrange[hand.actuators],
                                   np.column_stack([hand.lower, hand.upper]) + [-spec.FINGER_TARGET_MARGIN,
                                                                                spec.FINGER_TARGET_MARGIN])
        np.testing.assert_allclose(m.actuator_gainprm[hand.actuators, 0], spec.FINGER_STIFFNESS)
        np.testing.assert_allclose(m.actuator_biasprm[hand.actuators, :3],
                                   np.tile([0.0, -spec.FINGER_STIFFNESS, -spec.FINGER_SERVO_DAMPING], (15, 1)))
        assert [m.actuator(a).name for a in hand.actuators] == list(hand.joint_names)


def test_masses_are_the_published_ones(robot):
    m = robot.model
    for side in SIDES:
        arm_mass = m.body_subtreemass[m.body(f"{side}_base").id]
        hand_mass = m.body_subtreemass[m.body(f"{side}_hand").id]
        assert hand_mass == pytest.approx(1.5, abs=0.05)
        assert arm_mass - hand_mass == pytest.approx(spec.ARM_BASE_MASS + spec.ARM_LINK_MASSES.sum())
    # The hand compensates its fingers' weight (its firmware, passive gravcomp); the arm's gravity
    # (palm included) is left to the controller.
    finger_body = np.array([any(f"_{finger}_" in m.body(b).name for finger in FINGERS)
                            and not m.body(b).name.endswith("_knuckle") for b in range(m.nbody)])
    assert finger_body.sum() == 30
    np.testing.assert_array_equal(m.body_gravcomp, finger_body.astype(float))
    assert not m.jnt_actgravcomp.any()


def test_frames_jacobians_mass_and_bias_agree(robot):
    m, d = robot.model, robot.data
    pm, pd = robot.pin_model, robot.pin_data
    G = coupling_matrix(robot)
    sites = [m.site(i).name for i in range(m.nsite)]
    M = np.zeros((m.nv, m.nv))
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    worst = dict(pos=0.0, rot=0.0, jac=0.0, mass=0.0, bias=0.0, gravity=0.0, gravcomp=0.0)
    # Pinocchio's gravity of the flexing finger links alone (knuckles out): what MuJoCo's gravcomp
    # must compensate.
    fingers_only = pin.Model(pm)
    for j in range(1, pm.njoints):
        if not any(f"_{finger}_" in pm.names[j] for finger in FINGERS) or pm.names[j].endswith("_j0"):
            fingers_only.inertias[j] = pin.Inertia.Zero()
    fingers_only_data = fingers_only.createData()
    for qpos, qvel in random_configurations(robot, 5):
        set_state(robot, qpos, qvel)
        for name in sites:
            sid, fid = m.site(name).id, pm.getFrameId(name)
            worst["pos"] = max(worst["pos"], abs(pd.oMf[fid].translation - d.site_xpos[sid]).max())
            worst["rot"] = max(worst["rot"],
                               abs(pd.oMf[fid].rotation - d.site_xmat[sid].reshape(3, 3)).max())
            mujoco.mj_jacSite(m, d, jp, jr, sid)
            J = pin.getFrameJacobian(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            worst["jac"] = max(worst["jac"], abs(np.vstack([jp, jr]) @ G - J).max())
        for b in range(1, m.nbody):  # every body frame too
            fid = pm.getFrameId(m.body(b).name, pin.FrameType.BODY)
            assert fid < pm.nframes, m.body(b).name
            worst["pos"] = max(worst["pos"], abs(pd.oMf[fid].translation - d.xpos[b]).max())
            worst["rot"] = max(worst["rot"],
                               abs(pd.oMf[fid].rotation - d.xmat[b].reshape(3, 3)).max())
        mujoco.mj_fullM(m, d, M)
        M_pin = np.triu(pd.M) + np.triu(pd.M, 1).T
        worst["mass"] = max(worst["mass"], abs(G.T @ M @ G - M_pin).max())
        worst["bias"] = max(worst["bias"], abs(G.T @ d.qfrc_bias - pd.nle).max())
        gravity = pin.computeGeneralizedGravity(pm, pd, robot.q)
        finger_gravity = pin.computeGeneralizedGravity(fingers_only, fingers_only_data, robot.q)
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        worst["gravity"] = max(worst["gravity"], abs(G.T @ d.qfrc_bias - gravity).max())
        worst["gravcomp"] = max(worst["gravcomp"], abs(G.T @ d.qfrc_gravcomp - finger_gravity).max())
    assert worst["pos"] < 1e-12 and worst["rot"] < 1e-12, worst
    assert worst["jac"] < 1e-12, worst
    assert worst["mass"] < 1e-10 and worst["bias"] < 1e-9 and worst["gravity"] < 1e-10, worst
    assert worst["gravcomp"] < 1e-10, worst


@pytest.mark.parametrize("backend", ["pinocchio", "mujoco"])
def test_api_of_both_backends_matches_mujoco(backend):
    robot = Darias.load(scene=DEFAULT_ROBOT_XML, backend=backend)
    m, d = robot.model, robot.data
    M = np.zeros((m.nv, m.nv))
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for qpos, qvel in random_configurations(robot, 3, seed=1):
        d.qpos[:], d.qvel[:] = qpos, qvel
        robot.update_kinematics()  # before mj_forward: must not rely on stale MuJoCo data
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        for side in SIDES:
            arm, hand = robot.arms[side], robot.hands[side]
            p, quat = robot.tcp_pose(side)
            np.testing.assert_allclose(p, d.site_xpos[arm.tcp_site], atol=1e-12)
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, quat)
            np.testing.assert_allclose(R, d.site_xmat[arm.tcp_site], atol=1e-12)
            assert np.linalg.norm(quat) == pytest.approx(1.0)
            mujoco.mj_jacSite(m, d, jp, jr, arm.tcp_site)
            np.testing.assert_allclose(robot.tcp_jacobian(side), np.vstack([jp, jr])[:, arm.dof],
                                       atol=1e-12)
            np.testing.assert_allclose(robot.arm_mass_matrix(side), M[np.ix_(arm.dof, arm.dof)],
                                       atol=1e-10)
            np.testing.assert_allclose(robot.arm_bias(side), d.qfrc_bias[arm.dof], atol=1e-9)
            hand_bias = d.qfrc_bias[hand.dof].copy()
            hand_bias[2::3] += d.qfrc_bias[hand.distal_dof]
            np.testing.assert_allclose(robot.hand_bias(side), hand_bias, atol=1e-10)
            velocity = np.zeros(6)
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, arm.tcp_site, velocity, 0)
            np.testing.assert_allclose(robot.tcp_velocity(side), np.r_[velocity[3:], velocity[:3]],
                                       atol=1e-10)


def test_getters_return_copies(robot):
    robot.reset_home()
    robot.update_kinematics()
    p, _ = robot.tcp_pose("left")
    p += 1.0
    J = robot.tcp_jacobian("left")
    J[:] = 0.0
    assert robot.tcp_pose("left")[0][0] < 1.0 and np.abs(robot.tcp_jacobian("left")).max() > 0.1


def test_unknown_backend_is_a_user_error():
    from dmpctl.errors import DmpctlError

    with pytest.raises(DmpctlError, match="backend"):
        Darias.load(scene=DEFAULT_ROBOT_XML, backend="bullet")


def test_home_is_collision_free_within_limits_and_over_the_table(robot):
    m, d = robot.model, robot.data
    robot.reset_home()
    robot.update_kinematics()
    np.testing.assert_allclose(robot.pin_model.referenceConfigurations["home"], robot.q)
    assert d.ncon == 0, [(m.geom(c.geom1).name, m.geom(c.geom2).name) for c in d.contact[: d.ncon]]
    for side in SIDES:
        arm, hand = robot.arms[side], robot.hands[side]
        q = d.qpos[arm.qpos]
        assert np.all(q > arm.lower + 0.1) and np.all(q < arm.upper - 0.1), q
        qh = d.qpos[hand.qpos]
        assert np.all(qh >= hand.lower) and np.all(qh <= hand.upper)
        np.testing.assert_allclose(d.qpos[hand.distal_qpos], qh[2::3])
        p = d.site_xpos[arm.tcp_site]
        assert spec.WORKSPACE_X[0] <= p[0] <= spec.WORKSPACE_X[1]
        assert spec.WORKSPACE_Y[0] <= p[1] <= spec.WORKSPACE_Y[1]
        assert p[2] > spec.TABLE_TOP_Z + 0.1
        palm_normal = d.site_xmat[arm.tcp_site].reshape(3, 3)[:, 0]
        assert palm_normal[2] < -0.95  # palm down
        elbow = d.xpos[m.body(f"{side}_link4").id]
        assert elbow[2] > spec.TABLE_TOP_Z + 0.2 and abs(elbow[1]) > abs(p[1]) + 0.2  # out and up
    # nothing of the robot below the table top except the torso column
    for g in range(m.ngeom):
        if m.geom_contype[g] == 0 or m.geom(g).name.startswith("torso"):
            continue
        assert d.geom_xpos[g][2] - m.geom_rbound[g] > spec.TABLE_TOP_Z, m.geom(g).name


def test_home_is_mirror_symmetric(robot):
    m, d = robot.model, robot.data
    robot.reset_home()
    M = np.diag([1.0, -1.0, 1.0])
    for b in range(m.nbody):
        name = m.body(b).name
        if not name.startswith("left_"):
            continue
        other = m.body("right_" + name[5:]).id
        np.testing.assert_allclose(d.xpos[b], M @ d.xpos[other], atol=1e-9)
        np.testing.assert_allclose(d.xmat[b].reshape(3, 3),
                                   M @ d.xmat[other].reshape(3, 3) @ M, atol=1e-9)
    signs = np.array([-1, 1, -1, 1, -1, 1, -1])
    np.testing.assert_allclose(d.qpos[robot.arms["left"].qpos], signs * d.qpos[robot.arms["right"].qpos])


def test_distal_joint_follows_medial_while_fingers_close(robot):
    m, d = robot.model, robot.data
    robot.reset_home()
    worst = 0.0
    start = {side: d.qpos[robot.hands[side].qpos].copy() for side in SIDES}
    for i in range(400):
        ramp = min(1.0, i / 300)  # the servo targets close in 0.3 s, as SetFingers moves them
        for side in SIDES:
            hand = robot.hands[side]
            d.ctrl[hand.actuators[1::3]] = start[side][1::3] + ramp * (0.8 - start[side][1::3])  # proximal, rad
            # medial (drives the distal through the coupling)
            d.ctrl[hand.actuators[2::3]] = start[side][2::3] + ramp * (0.9 - start[side][2::3])
        mujoco.mj_step(m, d)
        for side in SIDES:
            hand = robot.hands[side]
            worst = max(worst, abs(d.qpos[hand.distal_qpos] - d.qpos[hand.qpos[2::3]]).max())
    for side in SIDES:  # the fingers did close
        assert (d.qpos[robot.hands[side].qpos[2::3]] > 0.5).all()
    assert worst < 1e-3
    d.ctrl[:] = 0.0


def test_excluded_contacts_keep_the_hands_and_the_arms_apart_from_each_other(robot):
    """Within one arm (and arm against torso) contacts are excluded; hands and fingers against
    the other side, and fingers among themselves, are not."""
    m = robot.model
    excluded = {frozenset((m.body(b1).name, m.body(b2).name))
                for b1, b2 in ((s >> 16, s & 0xFFFF) for s in m.exclude_signature)}
    assert frozenset(("left_link2", "left_link5")) in excluded
    assert frozenset(("torso", "right_hand")) in excluded
    for side, other in (("left", "right"), ("right", "left")):
        for body in [f"{other}_hand", f"{other}_link5", f"{other}_index_distal", f"{other}_thumb_distal"]:
            for mine in (f"{side}_hand", f"{side}_index_distal", f"{side}_thumb_medial"):
                assert frozenset((mine, body)) not in excluded, (mine, body)
        assert frozenset((f"{side}_index_distal", f"{side}_middle_distal")) not in excluded
        assert frozenset((f"{side}_thumb_distal", f"{side}_index_distal")) not in excluded


def test_committed_xml_is_what_the_generator_writes():
    sys.path.insert(0, str(REPO_ROOT / "robots" / "darias"))
    try:
        import generate
    finally:
        sys.path.pop(0)
    assert generate.generate() == DEFAULT_ROBOT_XML.read_text(), (
        "darias.xml is stale: run python robots/darias/generate.py")


def test_load_works_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    robot = Darias.load(scene=DEFAULT_ROBOT_XML)
    assert robot.arms["right"].joint_names[0] == "right_a1"
    assert [robot.model.joint(j).name for j in robot.model.jnt_qposadr.argsort()[:1]]
    assert set(robot.hands) == set(SIDES) and len(FINGERS) == 5


def test_missing_file_is_a_user_error(tmp_path):
    from dmpctl.errors import DmpctlError

    with pytest.raises(DmpctlError):
        Darias.load(scene=tmp_path / "nope.xml")
