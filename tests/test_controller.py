"""The 1 kHz impedance controller on the simulated Darias: gravity compensation, tracking,
pressing force, safety stops. Scripted references (minimum jerk) stand in for DMPs. (The loop's
law against its plain-numpy statement, on random gains and states: tests/test_impedance_law.py.)"""

from __future__ import annotations

from concurrent.futures import Future

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from dmpctl.sim import (  # noqa: E402
    ArmMode,
    ExecuteReference,
    GravityCompensation,
    Reference,
    SetFingers,
    Simulation,
    SimulationDiverged,
    Stop,
)
from dmpctl.sim.scripted import minimum_jerk_reference, move_tcp  # noqa: E402

K_TRANSLATION = 800.0  # the default Cartesian stiffness, N/m


@pytest.fixture
def sim() -> Simulation:
    return Simulation.load()


def test_gravity_compensation_holds_home_within_1_mrad_for_5_s(sim):
    q0 = sim.data.qpos[sim.index.arm_qpos].copy()
    sim.submit(GravityCompensation("left", record=False))
    sim.submit(GravityCompensation("right", record=False))
    sim.run(5.0)
    assert sim.mode("left") is ArmMode.GRAVITY_COMPENSATION
    drift = np.abs(sim.data.qpos[sim.index.arm_qpos] - q0).max()
    assert drift < 1e-3, f"gravity compensation drifted {drift * 1e3:.3f} mrad"
    assert not sim.events


def test_gravity_compensation_yields_to_a_push_and_stays_where_left(sim):
    sim.submit(GravityCompensation("left", record=False))
    sim.run(0.1)
    p0, _ = sim.tcp_pose("left")
    hand = sim.model.body("left_hand").id
    sim.data.xfrc_applied[hand, :3] = [0.0, 10.0, 0.0]  # a 10 N push sideways for 0.25 s
    sim.run(0.25)
    sim.data.xfrc_applied[hand] = 0.0
    sim.run(1.0)
    p1, _ = sim.tcp_pose("left")
    sim.run(1.0)
    p2, _ = sim.tcp_pose("left")
    moved = np.linalg.norm(p1 - p0)
    assert moved > 0.03, f"the arm moved only {moved * 1e3:.1f} mm under a 10 N push"
    assert p1[1] - p0[1] > 0.02  # along the push
    # Left alone it stays (no spring back toward the start).
    assert np.linalg.norm(p2 - p1) < 0.2 * moved, (moved, np.linalg.norm(p2 - p1))


def test_minimum_jerk_move_of_0_3_m_is_tracked_within_10_mm(sim):
    """Both arms move 0.3 m outward in 2 s at 800 N/m: measured max error ~4 mm."""
    futures = {}
    for side, offset in (("left", [0.0, 0.3, 0.0]), ("right", [0.0, -0.3, 0.0])):
        p0, q0 = sim.tcp_pose(side)
        reference = minimum_jerk_reference(p0, q0, p0 + offset, q0, 2.0)
        futures[side] = (reference, Future())
        sim.submit(ExecuteReference(side, reference, record=True, result=futures[side][1]))
    sim.run(2.5)
    for side, (reference, future) in futures.items():
        recording = future.result()
        assert len(recording) == len(reference)
        error = np.linalg.norm(recording.tcp_position - reference.position, axis=1)
        assert error.max() < 0.010, f"{side}: max tracking error {error.max() * 1e3:.1f} mm"
        assert error[-1] < 0.003
        angle = 2 * np.arccos(np.clip(np.abs(np.sum(recording.tcp_quaternion * reference.quaternion, axis=1)), 0, 1))
        assert angle.max() < 0.05
        final, _ = sim.tcp_pose(side)
        assert np.linalg.norm(final - reference.position[-1]) < 0.002
    assert not sim.events


def test_goal_offset_into_a_rigid_surface_presses_with_k_times_d(sim):
    """The right hand is driven 20 and 40 mm below where the board stops it: F = K (x_d − x)."""
    side = "right"
    sim.submit(SetFingers(side, np.zeros(15), 0.5))
    sim.run(0.5)
    _, q0 = sim.tcp_pose(side)
    above = np.array([0.55, -0.10, 0.90])
    move_tcp(sim, side, above, q0, 1.5)
    forces = []
    for goal_z in (0.78, 0.76):
        goal = above.copy()
        goal[2] = goal_z
        move_tcp(sim, side, goal, q0, 1.5, settle=1.5)
        p, _ = sim.tcp_pose(side)
        on_board = -sim.contact_force(["right_hand"], ["cutting_board"])  # what the hand presses with
        expected = K_TRANSLATION * (goal - p)
        assert np.linalg.norm(on_board) > 10.0
        assert np.linalg.norm(on_board - expected) < 0.05 * np.linalg.norm(expected), (on_board, expected)
        # The controller's own estimate of the contact wrench agrees.
        assert np.linalg.norm(sim.external_wrench(side)[:3] + on_board) < 0.05 * np.linalg.norm(on_board)
        forces.append(on_board[2])
    assert forces[1] < forces[0] < 0  # deeper goal, harder press (downward)
    assert not sim.events


def test_safety_stop_on_an_unreachable_target_holds_the_arm(sim):
    p0, q0 = sim.tcp_pose("left")
    # 1 m straight up in 5 s: slow enough for the joint speed limits, far beyond the reach.
    sim.submit(ExecuteReference("left", minimum_jerk_reference(p0, q0, p0 + [0.0, 0.0, 1.0], q0, 5.0)))
    sim.run(5.0)
    assert [e.side for e in sim.events] == ["left"]
    event = sim.events[0]
    # Straight up the arm stretches out: the stop comes from the growing tracking error or from
    # the joint speeds near the stretched (singular) posture, whichever first.
    assert ("tracking error" in event.reason or "speed" in event.reason) and 0.0 < event.time < sim.time
    assert "left arm" in str(event) and f"{event.time:.3f}" in str(event)
    assert not sim.busy("left")  # the reference was dropped
    p_stop, _ = sim.tcp_pose("left")
    sim.run(1.0)
    p_later, _ = sim.tcp_pose("left")
    assert np.linalg.norm(p_later - p_stop) < 0.01  # it holds where it stopped
    assert np.abs(sim.controller.qd[0]).max() < 0.05
    # The other arm was untouched.
    assert sim.mode("right") is ArmMode.CARTESIAN and np.abs(sim.controller.qd[1]).max() < 0.01


def test_safety_stop_on_a_nan_in_the_reference(sim):
    p0, q0 = sim.tcp_pose("right")
    reference = minimum_jerk_reference(p0, q0, p0 + [0.0, -0.1, 0.0], q0, 1.0)
    position = reference.position.copy()
    position[500:] = np.nan
    sim.submit(ExecuteReference("right", Reference(position, reference.quaternion, reference.velocity)))
    sim.run(1.5)
    assert len(sim.events) == 1 and sim.events[0].side == "right"
    assert "NaN" in sim.events[0].reason
    assert abs(sim.events[0].time - 0.5) < 0.01
    assert np.isfinite(sim.data.qpos).all() and np.isfinite(sim.data.ctrl).all()
    assert np.abs(sim.controller.qd[1]).max() < 0.05


def test_nan_in_the_physics_raises_and_nothing_is_reset(sim):
    sim.run(0.1)
    t = sim.time
    sim.data.qvel[sim.index.arm_dof[0, 3]] = np.nan
    with pytest.raises(SimulationDiverged, match="diverged at t = "):
        sim.run(0.1)
    assert sim.time > t  # no silent reset to t = 0
    assert not np.isfinite(sim.data.qvel).all()


def test_teaching_records_until_stop_through_the_command_queue(sim):
    result = Future()
    sim.submit(GravityCompensation("left", record=True, result=result))
    sim.run(0.3)
    assert not result.done()
    sim.submit(Stop("left"))
    sim.step()
    recording = result.result(timeout=0)
    assert len(recording) == 300 and recording.side == "left"
    assert np.allclose(np.diff(recording.time), 0.001)
    assert recording.tcp_quaternion.shape == (300, 4) and recording.fingers.shape == (300, 15)
    assert sim.mode("left") is ArmMode.CARTESIAN  # stopped: holding


def test_the_controller_model_agrees_with_the_robot_contract(sim):
    """The loop uses MuJoCo's quantities of the tick; the contract's Darias (Pinocchio) agrees."""
    from dmpctl.robot import Darias

    robot = Darias.load()
    sim.submit(SetFingers("left", np.full(15, 0.4), 0.2))
    p0, q0 = sim.tcp_pose("right")
    sim.submit(ExecuteReference("right", minimum_jerk_reference(p0, q0, p0 + [0.05, 0.05, 0.0], q0, 0.3)))
    sim.run(0.2)
    robot.data.qpos[:] = sim.data.qpos
    robot.data.qvel[:] = sim.data.qvel
    robot.update_kinematics()
    mujoco.mj_step1(sim.model, sim.data)
    sim.controller.refresh_dynamics()
    sim.controller.measure()
    for arm, side in enumerate(("left", "right")):
        # The state sensors the loop reads are the MuJoCo state.
        assert np.array_equal(sim.controller.q[arm], sim.data.qpos[sim.index.arm_qpos[arm]])
        assert np.array_equal(sim.controller.qd[arm], sim.data.qvel[sim.index.arm_dof[arm]])
        assert np.array_equal(sim.controller.fingers[arm], sim.data.qpos[sim.index.hand_qpos[arm]])
        p, q = robot.tcp_pose(side)
        assert np.allclose(p, sim.controller.tcp_position[arm], atol=1e-9)
        assert abs(abs(q @ sim.controller.tcp_quaternion[arm]) - 1.0) < 1e-9
        assert np.allclose(robot.tcp_jacobian(side), sim.controller.jacobian[arm], atol=1e-9)
        assert np.allclose(robot.tcp_velocity(side), sim.controller.tcp_velocity[arm], atol=1e-8)
        bias = sim.data.qfrc_bias[sim.index.arm_dof[arm]]
        # (Pinocchio treats the distal finger joints as exact mimics; MuJoCo's coupling is stiff but
        # soft, so velocity-dependent terms differ by ~1e-6 N·m.)
        assert np.allclose(robot.arm_bias(side), bias, atol=1e-5)


def test_go_to_posture_moves_in_joint_space_and_holds(sim):
    from dmpctl.sim import GoToPosture

    q0 = sim.data.qpos[sim.index.arm_qpos[0]].copy()
    goal = q0 + np.array([0.2, -0.1, 0.1, 0.15, -0.2, 0.1, 0.3])
    fingers = np.tile([0.0, 0.5, 0.4], 5)
    sim.submit(GoToPosture("left", goal, fingers, duration=2.0))
    assert sim.run_until_idle("left", timeout=3.0)
    sim.run(0.5)
    assert sim.mode("left") is ArmMode.JOINT
    assert np.abs(sim.data.qpos[sim.index.arm_qpos[0]] - goal).max() < 0.01
    # (thumb and index touch each other in this pre-shape; the other three reach their targets)
    assert np.abs(sim.controller.fingers[0, 6:] - fingers[6:]).max() < 0.01
    assert not sim.events


def test_finger_gains_of_the_config_set_the_hand_servos():
    """The hands' firmware impedance: K (target − q) − D q̇, K and D from FingerGains."""
    from dmpctl.sim import ControllerConfig, FingerGains

    sim = Simulation.load(config=ControllerConfig(fingers=FingerGains(stiffness=2.0, damping=0.05)))
    m, d = sim.model, sim.data
    actuators = sim.index.hand_actuator[0]
    assert np.all(m.actuator_gainprm[actuators, 0] == 2.0) and np.all(m.actuator_biasprm[actuators, 2] == -0.05)
    sim.submit(SetFingers("left", np.tile([0.0, 0.3, 0.3], 5), 0.3))
    sim.run(0.6)
    target = sim.controller.finger_target[0].copy()
    sim.controller.finger_target[0, 7] += 0.1  # index j1: 0.1 rad more
    sim.step()
    # The state the step's forces came from (the sensors hold it until the next tick).
    q, qd = sim.controller.fingers[0], sim.controller.finger_velocity[0]
    expected = 2.0 * (sim.controller.finger_target[0] - q) - 0.05 * qd
    np.testing.assert_allclose(d.actuator_force[actuators], expected, atol=1e-12)
    assert d.actuator_force[actuators[7]] > 0.15  # ~K · 0.1 rad
    assert np.allclose(sim.controller.finger_target[0, :7], target[:7])


def test_the_refresh_inverse_is_numpys_to_the_bit():
    from dmpctl.sim.controller import _inverse_into

    rng = np.random.default_rng(7)
    out = np.empty((2, 6, 6))
    for _ in range(200):
        a = rng.normal(size=(2, 6, 6))
        a = a @ a.transpose(0, 2, 1) + 1e-6 * np.eye(6)
        _inverse_into(a, out)
        assert np.array_equal(out, np.linalg.inv(a))


def test_a_source_ending_on_one_arm_leaves_the_other_running(sim):
    """The tick runs only the active sources: the left reference ends (its recording with it),
    the right one goes on to its own end."""
    left, right = Future(), Future()
    for side, future, seconds in (("left", left, 0.3), ("right", right, 0.6)):
        p, q = sim.tcp_pose(side)
        sim.submit(ExecuteReference(side, minimum_jerk_reference(p, q, p + [0.0, 0.0, 0.03], q, seconds),
                                    record=True, result=future))
    sim.run(0.45)
    assert left.done() and not right.done() and not sim.busy("left") and sim.busy("right")
    sim.run(0.3)
    assert right.done() and not sim.busy("right")
    assert len(left.result().time) == 301 and len(right.result().time) == 601

