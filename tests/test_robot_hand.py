"""The DLR-HIT II model can hold an eggplant-sized object by friction in a wrap grasp."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("pinocchio")

from dmpctl.robot import SIDES  # noqa: E402
from dmpctl.robot.model import DEFAULT_ROBOT_XML, Darias, build_pinocchio_model  # noqa: E402

#: Where the object starts, in the right TCP frame, and the closing torques (j0, j1, j2), commanded
#: through the hand's joint servos (target = q + (τ + D q̇) / K: the servo then pushes with τ).
OBJECT_IN_TCP = np.array([0.0, 0.0, 0.0])
FINGER_TORQUE = np.array([0.0, 0.9, 0.5])


def grasp_and_shake(finger_torque: np.ndarray, seconds: float = 2.0) -> float:
    """Close the palm-down right hand around a 0.3 kg capsule (r 0.03 m, 0.2 m long, across the
    fingers), take its support away, shake the arm; return the object's drift from the TCP (m)."""
    home = Darias.load(scene=DEFAULT_ROBOT_XML)
    home.reset_home()
    d0 = home.data
    tcp = home.arms["right"].tcp_site
    R = d0.site_xmat[tcp].reshape(3, 3)
    pos = d0.site_xpos[tcp] + R @ OBJECT_IN_TCP
    quat = np.zeros(4)  # capsule axis (local z) along the TCP's y: across the fingers
    mujoco.mju_mat2Quat(quat, np.column_stack([R[:, 0], np.cross(R[:, 1], R[:, 0]), R[:, 1]]).ravel())
    objects = (
        f'<body name="object" pos="{pos[0]} {pos[1]} {pos[2]}" quat="{quat[0]} {quat[1]} {quat[2]} {quat[3]}">'
        '<freejoint/><geom name="object" type="capsule" size="0.03 0.07" mass="0.3" '
        'friction="1 0.005 0.0001" solref="0.004 1"/></body>'
        f'<body name="support" pos="{pos[0]} {pos[1]} {pos[2] - 0.08}">'
        '<geom name="support" type="box" size="0.15 0.15 0.05"/></body>')
    xml = DEFAULT_ROBOT_XML.read_text().replace("</worldbody>", objects + "</worldbody>")
    xml = xml.replace('impratio="10"', 'impratio="10" noslip_iterations="2"')
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    robot = Darias(model, data, build_pinocchio_model(), home.home_qpos(), backend="mujoco")
    robot.reset_home()
    hand = robot.hands["right"]
    tcp = robot.arms["right"].tcp_site
    q_home = {side: data.qpos[robot.arms[side].qpos].copy() for side in SIDES}
    kp, kv = model.actuator_gainprm[hand.actuators, 0], -model.actuator_biasprm[hand.actuators, 2]
    torques = np.tile(finger_torque, 5)
    support = model.geom("support").id
    body = model.body("object").id
    shake = np.array([1.0, 0, 0, 0, 0, 0, 1.0])
    drift = 0.0
    for i in range(int(seconds / model.opt.timestep)):
        t = i * model.opt.timestep
        mujoco.mj_step1(model, data)
        robot.update_kinematics(mujoco_is_current=True)
        for side in SIDES:  # stiff joint PD plus gravity: the arms only carry the hand around
            arm = robot.arms[side]
            target = q_home[side] + (0.15 * np.sin(4 * np.pi * (t - 0.8)) * shake
                                     if side == "right" and t > 0.8 else 0.0)
            # (the hand compensates its fingers' weight itself: gravcomp, not twice)
            bias = robot.arm_bias(side) - data.qfrc_gravcomp[arm.dof]
            tau = bias + 800 * (target - data.qpos[arm.qpos]) - 40 * data.qvel[arm.dof]
            data.ctrl[arm.actuators] = np.clip(tau, -arm.torque_limit, arm.torque_limit)
        closing = torques * min(1.0, t / 0.2)
        data.ctrl[hand.actuators] = data.qpos[hand.qpos] + (closing + kv * data.qvel[hand.dof]) / kp
        if t > 0.4:
            model.geom_contype[support] = model.geom_conaffinity[support] = 0
        mujoco.mj_step2(model, data)
        if t > 0.4:
            Rt = data.site_xmat[tcp].reshape(3, 3)
            offset = Rt.T @ (data.xpos[body] - data.site_xpos[tcp])
            if i == int(0.4 / model.opt.timestep) + 1:
                held_at = offset
            drift = max(drift, float(np.linalg.norm(offset - held_at)))
    return drift


def test_wrap_grasp_holds_an_eggplant_while_shaken():
    # Measured: 6.7 mm in 2 s (about 6 mm of it settling when the support goes, then ~1 mm/s
    # creep while a1 and a7 swing +-0.15 rad at 2 Hz).
    assert grasp_and_shake(FINGER_TORQUE) < 0.015


def test_open_hand_drops_it():
    assert grasp_and_shake(np.zeros(3), seconds=0.8) > 0.05
