"""Orientation DMPs (so3 and the paper's components) and the 22-value per-arm primitive."""

from __future__ import annotations

import numpy as np
import pytest

from dmpctl.dmp import PoseDMP, QuaternionDMP
from dmpctl.maths import angular_velocity_from_quats, quat_angle, quat_exp, quat_multiply

MODES = ("so3", "components")


def turn(n: int = 2001, duration: float = 4.0, total=(1.2, 0.3, -0.8)):
    """A minimum-jerk rotation with a side wobble, starting and ending at rest."""
    t = np.linspace(0.0, duration, n)
    s = t / duration
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    rotvec = np.outer(mj, total)
    rotvec[:, 1] += 0.3 * np.sin(np.pi * s) ** 4
    return t, quat_multiply(quat_exp(rotvec), quat_exp(np.array([0.3, -0.2, 0.1])))


def angle_rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(quat_angle(a, b) ** 2)))


@pytest.fixture(scope="module")
def demo():
    return turn()


@pytest.mark.parametrize("mode", MODES)
def test_reproduces_and_stays_unit(demo, mode) -> None:
    t, Q = demo
    dmp = QuaternionDMP.fit(t, Q, 50, mode=mode)
    traj = dmp.rollout(dt=t[1] - t[0])
    assert np.allclose(np.linalg.norm(traj.q, axis=1), 1.0, atol=1e-12)
    assert angle_rmse(traj.q, Q) < 2e-5
    assert quat_angle(traj.q[-1], Q[-1]) < 2e-5


@pytest.mark.parametrize("mode", MODES)
def test_sign_flips_in_the_demo_change_nothing(demo, mode) -> None:
    t, Q = demo
    flips = np.where(np.random.default_rng(0).random(len(t)) < 0.5, -1.0, 1.0)
    clean = QuaternionDMP.fit(t, Q, 50, mode=mode).rollout()
    flipped = QuaternionDMP.fit(t, Q * flips[:, None], 50, mode=mode).rollout()
    assert np.all(quat_angle(clean.q, flipped.q) < 1e-9)


@pytest.mark.parametrize("mode", MODES)
def test_noisy_demo(mode) -> None:
    t, Q = turn(n=10001, duration=10.0)
    noisy = quat_multiply(quat_exp(np.random.default_rng(1).normal(0, 1e-4, (len(t), 3))), Q)
    traj = QuaternionDMP.fit(t, noisy, 50, mode=mode).rollout(dt=0.001)
    assert angle_rmse(traj.q, Q) < 5e-5  # issue target: 3e-4 rad


@pytest.mark.parametrize("mode", MODES)
def test_reaches_a_new_goal_and_start(demo, mode) -> None:
    t, Q = demo
    dmp = QuaternionDMP.fit(t, Q, 50, mode=mode)
    goal = quat_multiply(quat_exp(np.array([0.0, 0.0, np.pi / 2])), dmp.goal)  # 90 degrees away
    start = quat_multiply(quat_exp(np.array([0.2, 0.0, 0.0])), dmp.start)
    traj = dmp.rollout(start=start, goal=-goal)  # the goal's sign must not matter either
    assert quat_angle(traj.q[0], start) < 1e-12
    assert quat_angle(traj.q[-1], goal) < 2e-4
    assert np.allclose(np.linalg.norm(traj.q, axis=1), 1.0, atol=1e-12)
    assert np.all(np.isfinite(traj.omega))


@pytest.mark.parametrize("mode", MODES)
def test_angular_velocity_matches_the_path(demo, mode) -> None:
    dmp = QuaternionDMP.fit(*demo, 50, mode=mode)
    traj = dmp.rollout(dt=0.001, duration=2.0)
    numeric = angular_velocity_from_quats(traj.t, traj.q)
    assert np.abs(numeric[1:-1] - traj.omega[1:-1]).max() < 1e-5
    omega0 = np.array([0.3, -0.2, 0.1])
    assert np.allclose(dmp.rollout(start_velocity=omega0).omega[0], omega0)


@pytest.mark.parametrize("mode", MODES)
def test_step_matches_rollout_and_goal_moves(demo, mode) -> None:
    dmp = QuaternionDMP.fit(*demo, 40, mode=mode)
    traj = dmp.rollout(dt=0.01)
    dmp.reset()
    stepped = np.array([dmp.step(0.01)[0] for _ in range(len(traj.t) - 1)])
    assert quat_angle(stepped, traj.q[1:]).max() < 1e-9
    dmp.reset()
    for _ in range(100):
        q_before, _ = dmp.step(0.01)
    goal = quat_multiply(quat_exp(np.array([0.0, 0.3, 0.0])), dmp.goal)
    dmp.set_goal(goal)
    q_after, _ = dmp.step(0.01)
    assert quat_angle(q_before, q_after) < 0.05  # no jump when the goal moves
    for _ in range(600):
        q, _ = dmp.step(0.01)
    assert quat_angle(q, goal) < 1e-3


def test_so3_follows_a_turn_of_more_than_half_a_revolution() -> None:
    t = np.linspace(0, 4, 801)
    s = t / 4
    angle = 1.5 * np.pi * (10 * s**3 - 15 * s**4 + 6 * s**5)  # 270 degrees about z
    Q = quat_exp(np.c_[0 * t, 0 * t, angle])
    traj = QuaternionDMP.fit(t, Q, 50).rollout(dt=t[1])
    assert angle_rmse(traj.q, Q) < 1e-4


def test_component_mode_needs_renormalization_after_a_goal_change(demo) -> None:
    dmp = QuaternionDMP.fit(*demo, 50, mode="components")
    goal = quat_multiply(quat_exp(np.array([np.pi / 2, 0.0, 0.0])), dmp.goal)
    raw = dmp.inner.rollout(goal=goal if np.dot(goal, dmp.inner.goal) > 0 else -goal)
    assert np.abs(np.linalg.norm(raw.y, axis=1) - 1).max() > 1e-3  # the integrated components leave the sphere
    assert np.allclose(np.linalg.norm(dmp.rollout(goal=goal).q, axis=1), 1.0)


def test_bad_quaternion_input(demo) -> None:
    t, Q = demo
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        QuaternionDMP.fit(t, Q[:, :3])
    with pytest.raises(ValueError, match="not a unit quaternion"):
        QuaternionDMP.fit(t, Q * 2.0)
    with pytest.raises(ValueError, match="mode"):
        QuaternionDMP.fit(t, Q, mode="euler")
    with pytest.raises(ValueError, match="NaN"):
        QuaternionDMP.fit(t, np.where(np.arange(len(t))[:, None] == 3, np.nan, Q))
    dmp = QuaternionDMP.fit(t, Q, 20)
    with pytest.raises(ValueError, match="unit quaternion"):
        dmp.rollout(goal=[1.0, 1.0, 0.0, 0.0])
    jumped = Q.copy()
    jumped[1000:] = quat_multiply(quat_exp(np.array([0.0, 0.0, 0.3])), Q[1000:])
    with pytest.raises(ValueError, match="between samples 999 and 1000.*allow_jumps"):
        QuaternionDMP.fit(t, jumped)


def arm_demo(n: int = 1001, duration: float = 5.0):
    t = np.linspace(0, duration, n)
    s = t / duration
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    position = np.outer(mj, (0.3, 0.1, -0.2)) + np.array([0.5, 0.2, 0.4])
    _, quats = turn(n, duration)
    fingers = np.outer(mj, np.linspace(0.1, 1.2, 15))
    return t, np.hstack((position, quats, fingers))


def test_pose_primitive_handles_the_papers_22_values() -> None:
    t, Y = arm_demo()
    arm = PoseDMP.fit(t, Y, 50)
    assert arm.n_extra == 15 and arm.goal.shape == (22,)
    traj = arm.rollout(dt=0.001, duration=2.5)  # twice as fast, as in the paper
    assert traj.y.shape == (2501, 22) and traj.yd.shape == (2501, 21)
    assert np.abs(traj.y[-1, :3] - Y[-1, :3]).max() < 1e-5
    assert quat_angle(traj.y[-1, 3:7], Y[-1, 3:7]) < 1e-5
    assert np.abs(traj.y[-1, 7:] - Y[-1, 7:]).max() < 1e-5
    goal = Y[-1].copy()
    goal[:3] += [0.1, -0.05, 0.0]
    moved = arm.rollout(goal=goal)
    assert np.abs(moved.y[-1, :3] - goal[:3]).max() < 1e-4
    arm.reset(goal=goal)
    sample, velocity = arm.step(0.01)
    assert sample.shape == (22,) and velocity.shape == (21,)
    with pytest.raises(ValueError, match=r"\(22,\)"):
        arm.rollout(goal=goal[:7])


@pytest.mark.parametrize("mode", MODES)
def test_deterministic(demo, mode) -> None:
    a = QuaternionDMP.fit(*demo, 30, mode=mode).rollout()
    b = QuaternionDMP.fit(*demo, 30, mode=mode).rollout()
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_several_orientation_demos_each_reach_their_goal() -> None:
    t1, Q1 = turn(n=801, duration=4.0)
    t2, Q2 = turn(n=601, duration=3.0)
    Q2 = quat_multiply(Q2, quat_exp(np.array([0.0, 0.0, 0.4])))  # same turn, other tool frame, faster
    dmp = QuaternionDMP.fit_many([(t1, Q1), (t2, Q2)], 40)
    for t, Q in ((t1, Q1), (t2, Q2)):
        traj = dmp.rollout(dt=t[1] - t[0], duration=t[-1], start=Q[0], goal=Q[-1], start_velocity=np.zeros(3))
        assert angle_rmse(traj.q, Q) < 1e-4
        assert quat_angle(traj.q[-1], Q[-1]) < 1e-4


def test_pose_phase_stopping_keeps_one_phase() -> None:
    t, Y = arm_demo(n=501)
    arm = PoseDMP.fit(t, Y, 30)
    arm.reset(phase_stop_gain=100.0)
    held = Y[0].copy()
    for _ in range(200):
        arm.step(0.01, actual=held)  # the arm does not follow
    assert arm.position.phase == arm.orientation.inner.phase
    assert arm.position.phase > np.exp(-arm.position.alpha_x * 2.0 / arm.duration) * 1.2
    quat = QuaternionDMP.fit(t, Y[:, 3:7], 30)
    quat.reset(phase_stop_gain=100.0)
    for _ in range(100):
        quat.step(0.01, actual=quat.start)
    free = QuaternionDMP.fit(t, Y[:, 3:7], 30)
    free.reset()
    for _ in range(100):
        free.step(0.01)
    assert quat.inner.phase > free.inner.phase * 1.1
