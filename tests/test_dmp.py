"""Discrete DMP: reproduction, goal convergence, generalization, stepping, bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dmpctl.dmp import DMP, DemonstrationWarning, find_jumps


def reach(n: int = 2001, duration: float = 4.0, amplitude=(0.3, 0.2, -0.1), bump: float = 0.05):
    """A minimum-jerk reach with a lateral bump, starting and ending at rest."""
    t = np.linspace(0.0, duration, n)
    s = t / duration
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    Y = np.outer(mj, amplitude) + np.array([0.4, -0.2, 0.5])
    Y[:, 1] += bump * np.sin(np.pi * s) ** 4
    return t, Y


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def at_demo_times(traj, t):
    return np.stack([np.interp(t, traj.t, traj.y[:, d]) for d in range(traj.y.shape[1])], axis=1)


@pytest.fixture(scope="module")
def demo():
    return reach()


@pytest.fixture(scope="module")
def dmp(demo):
    return DMP.fit(*demo, n_basis=50)


def test_reproduces_clean_demo(demo, dmp) -> None:
    t, Y = demo
    traj = dmp.rollout(dt=t[1] - t[0])
    assert traj.t.shape == t.shape and traj.y.shape == Y.shape
    assert rmse(traj.y, Y) < 1e-5  # metres, for a 0.37 m reach
    assert np.allclose(traj.y[0], Y[0], atol=1e-9)


def test_reaches_goal_at_end_of_duration(demo, dmp) -> None:
    # Stated tolerance: |y(T) - g| <= 1e-5 m for this 0.37 m reach, velocity below 1e-4 m/s.
    traj = dmp.rollout(dt=0.001)
    assert np.isclose(traj.t[-1], dmp.duration)
    assert np.abs(traj.y[-1] - dmp.goal).max() < 1e-5
    assert np.abs(traj.yd[-1]).max() < 1e-4
    assert np.allclose(dmp.goal, demo[1][-1], atol=1e-7)


def test_reproduces_hundred_hertz_demo() -> None:
    t, Y = reach(n=401)
    traj = DMP.fit(t, Y, 50).rollout()
    assert rmse(at_demo_times(traj, t), Y) < 2e-5


def test_noisy_demo_is_smoothed_not_amplified() -> None:
    t, clean = reach(n=10001, duration=10.0)
    noisy = clean + np.random.default_rng(0).normal(0, 1e-4, clean.shape)
    traj = DMP.fit(t, noisy, 50).rollout(dt=0.001)
    assert rmse(traj.y, clean) < 5e-5  # below the 1e-4 noise: the fit averages it out
    assert np.abs(traj.y[-1] - clean[-1]).max() < 1e-4


def test_rollout_fit_beats_paper_lwr_and_lwr_still_works(demo) -> None:
    t, Y = demo
    by_positions = rmse(DMP.fit(t, Y, 50).rollout(dt=t[1]).y, Y)
    lwr = rmse(DMP.fit(t, Y, 50, method="lwr").rollout(dt=t[1]).y, Y)
    assert lwr < 5e-3
    assert by_positions < lwr / 10


def test_temporal_scaling_is_exact(dmp) -> None:
    slow = dmp.rollout(dt=0.002)
    fast = dmp.rollout(dt=0.001, duration=dmp.duration / 2)
    assert len(slow.t) == len(fast.t)
    assert np.allclose(fast.t * 2, slow.t)
    assert np.allclose(fast.y, slow.y, atol=1e-12, rtol=0)
    assert np.allclose(fast.yd, 2 * slow.yd, atol=1e-10, rtol=0)
    assert np.allclose(fast.ydd, 4 * slow.ydd, atol=1e-8, rtol=0)


def test_new_start_and_goal_keep_the_shape_and_converge(dmp, demo) -> None:
    t, Y = demo
    start = dmp.start + np.array([0.05, -0.03, 0.02])
    goal = dmp.goal + np.array([-0.1, 0.08, 0.05])
    traj = dmp.rollout(dt=t[1], start=start, goal=goal)
    assert np.allclose(traj.y[0], start)
    assert np.abs(traj.y[-1] - goal).max() < 2e-5
    # Linear system: the change of the path is the spring's response to the offsets, which is
    # smooth and never larger than the offsets themselves.
    change = traj.y - Y
    assert np.abs(change).max() <= np.abs(np.r_[start - dmp.start, goal - dmp.goal]).max() * 1.05
    assert np.abs(np.diff(change, 2, axis=0)).max() < 1e-5


def test_start_velocity_is_honoured(dmp) -> None:
    v0 = np.array([0.2, -0.1, 0.05])
    traj = dmp.rollout(dt=0.001, start_velocity=v0)
    assert np.allclose(traj.yd[0], v0)
    assert np.abs(traj.y[-1] - dmp.goal).max() < 1e-4


def test_tail_converges_further(dmp) -> None:
    traj = dmp.rollout(dt=0.001, tail=1.0)
    assert np.isclose(traj.t[-1], dmp.duration + 1.0)
    assert np.abs(traj.y[-1] - dmp.goal).max() < 1e-6


def test_duration_not_a_multiple_of_dt_ends_exactly(dmp) -> None:
    traj = dmp.rollout(dt=0.003, duration=1.0)
    assert np.isclose(traj.t[-1], 1.0) and np.all(np.diff(traj.t) > 0)
    assert np.abs(traj.y[-1] - dmp.goal).max() < 1e-4


def test_step_matches_rollout(dmp) -> None:
    traj = dmp.rollout(dt=0.004)
    dmp.reset()
    stepped = np.array([dmp.step(0.004)[0] for _ in range(len(traj.t) - 1)])
    assert np.abs(stepped - traj.y[1:]).max() < 1e-10


def test_phase_stopping_waits_for_a_lagging_arm(dmp) -> None:
    dmp.reset(phase_stop_gain=200.0)
    stuck = dmp.start.copy()
    for _ in range(500):
        dmp.step(0.002, actual=stuck)
    stopped_phase = dmp.phase
    dmp.reset()
    for _ in range(500):
        dmp.step(0.002)
    assert stopped_phase > dmp.phase * 1.5
    dmp.reset()


def test_goal_can_move_while_running(dmp) -> None:
    dmp.reset()
    for _ in range(1000):
        dmp.step(0.002)
    new_goal = dmp.goal + np.array([0.05, 0.0, 0.0])
    dmp.set_goal(new_goal)
    for _ in range(2000):
        y, _, _ = dmp.step(0.002)
    assert np.abs(y - new_goal).max() < 1e-3
    dmp.reset()


def loop(n: int = 1001):
    """A demonstration that returns to its start (g = y0): the scaling's hard case."""
    t = np.linspace(0, 3.0, n)
    s = t / 3.0
    Y = np.c_[0.1 * np.sin(2 * np.pi * s) * np.sin(np.pi * s), 0.08 * np.sin(np.pi * s) ** 2, 0.02 * np.sin(2 * np.pi * s)]
    return t, Y + np.array([0.5, 0.0, 0.3])


def test_scaled_forcing_with_goal_equal_start_stays_bounded() -> None:
    t, Y = loop()
    dmp = DMP.fit(t, Y, 40, scale_forcing=True)
    assert np.all(np.abs(dmp.weights) < 1e4)
    goal = dmp.goal + np.array([0.05, 0.0, 0.0])  # a 5 cm goal shift
    traj = dmp.rollout(goal=goal)
    assert np.all(np.isfinite(traj.y))
    assert np.abs(traj.y - Y.mean(axis=0)).max() < np.ptp(Y, axis=0).max() + 0.05 + 0.01
    assert np.abs(traj.y[-1] - goal).max() < 1e-3


def test_scaled_forcing_scales_the_path_with_the_amplitude(demo) -> None:
    t, Y = demo
    dmp = DMP.fit(t, Y, 50, scale_forcing=True)
    goal = dmp.start + 2.0 * (dmp.goal - dmp.start)
    traj = dmp.rollout(dt=t[1], goal=goal)
    expected = dmp.start + 2.0 * (Y - dmp.start)
    assert rmse(traj.y, expected) < 1e-4
    unscaled = DMP.fit(t, Y, 50).rollout(dt=t[1], goal=goal)
    assert rmse(unscaled.y, expected) > 1e-3  # without scaling the bump keeps its size


def test_learns_one_primitive_from_several_demos() -> None:
    t1, Y1 = reach(n=1001, duration=4.0)
    t2, Y2 = reach(n=801, duration=3.0)
    Y2 = Y2 + np.array([0.1, 0.0, -0.05])  # same motion, elsewhere and faster
    dmp = DMP.fit_many([(t1, Y1), (t2, Y2)], n_basis=40)
    assert np.isclose(dmp.duration, 3.5)
    for t, Y in ((t1, Y1), (t2, Y2)):
        traj = dmp.rollout(dt=t[1] - t[0], duration=t[-1], start=Y[0], goal=Y[-1], start_velocity=np.zeros(3))
        assert rmse(traj.y, Y) < 1e-4


def test_non_uniform_timestamps() -> None:
    t, _ = reach(n=500)
    rng = np.random.default_rng(1)
    t = np.sort(np.r_[0.0, rng.uniform(0.0, 4.0, 498), 4.0])
    _, Y = reach(n=500)
    s = t / 4.0
    Y = np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, (0.3, 0.2, -0.1)) + np.array([0.4, -0.2, 0.5])
    for method, tolerance in (("rollout", 1e-4), ("lwr", 5e-3)):
        traj = DMP.fit(t, Y, 30, method=method).rollout(dt=0.001)
        assert rmse(at_demo_times(traj, t), Y) < tolerance


def test_deterministic(demo) -> None:
    a, b = DMP.fit(*demo, 30), DMP.fit(*demo, 30)
    assert np.array_equal(a.weights, b.weights)
    assert all(np.array_equal(x, y) for x, y in zip(a.rollout(), b.rollout()))


def test_forcing_vanishes_with_phase(dmp) -> None:
    f = dmp.forcing(np.array([1.0, 0.5, 1e-6, 0.0]))
    assert np.all(np.isfinite(f))
    assert np.abs(f[-1]).max() == 0.0 and np.abs(f[-2]).max() < np.abs(f[:2]).max() * 1e-3


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda t, Y: (t, np.where(np.arange(len(t))[:, None] == 7, np.nan, Y)), "NaN or inf at sample 7"),
        (lambda t, Y: (t, np.where(np.arange(len(t))[:, None] == 9, np.inf, Y)), "NaN or inf at sample 9"),
        (lambda t, Y: (t[:50], Y[:50]), "too few samples"),
        (lambda t, Y: (t[::-1], Y), "strictly increasing"),
        (lambda t, Y: (np.zeros_like(t), Y), "strictly increasing"),
        (lambda t, Y: (t, Y[:-3]), "shape mismatch"),
        (lambda t, Y: (t[:, None], Y), "t must have shape"),
        (lambda t, Y: (t, Y[:, :, None]), "shape"),
    ],
)
def test_bad_demonstrations_are_refused(demo, mutate, message) -> None:
    t, Y = mutate(*demo)
    with pytest.raises(ValueError, match=message):
        DMP.fit(t, Y, 50)


def test_bad_arguments_are_refused(demo, dmp) -> None:
    with pytest.raises(ValueError, match="n_basis"):
        DMP.fit(*demo, n_basis=0)
    with pytest.raises(ValueError, match="method"):
        DMP.fit(*demo, method="magic")
    with pytest.raises(ValueError, match="duration"):
        dmp.rollout(duration=0.0)
    with pytest.raises(ValueError, match="dt"):
        dmp.rollout(dt=-0.001)
    with pytest.raises(ValueError, match="goal must have shape"):
        dmp.rollout(goal=[0.0, 1.0])
    with pytest.raises(ValueError, match="start has NaN"):
        dmp.rollout(start=[np.nan, 0.0, 0.0])


def test_jump_is_reported_with_its_sample_and_the_option(demo) -> None:
    t, Y = demo
    Y = Y.copy()
    Y[1200:, 0] += 0.02  # 2 cm in 2 ms: no arm does that
    with pytest.raises(ValueError, match=r"between samples 1199 and 1200.*allow_jumps=True"):
        DMP.fit(t, Y, 50)
    with pytest.warns(DemonstrationWarning, match="between samples 1199 and 1200"):
        dmp = DMP.fit(t, Y, 50, allow_jumps=True)
    assert np.all(np.isfinite(dmp.rollout().y))


def test_fast_but_continuous_motions_are_no_jumps() -> None:
    # A stop, a start and a bounce at 100 Hz; 1 kHz data with 0.1 mm noise.
    y = np.r_[np.zeros(50), np.arange(50) * 0.005, np.full(50, 0.245), 0.245 - np.arange(50) * 0.005]
    assert len(find_jumps(np.arange(len(y)) * 0.01, y[:, None], 0.5)) == 0
    t, Y = reach(n=10001, duration=10.0)
    noisy = Y + np.random.default_rng(2).normal(0, 1e-4, Y.shape)
    assert len(find_jumps(t, noisy, 0.5)) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        DMP.fit(t, noisy, 50)


def test_single_outlier_sample_is_a_jump(demo) -> None:
    t, Y = demo
    Y = Y.copy()
    Y[500, 2] += 0.01
    jumps = find_jumps(t, Y, 0.5)
    assert set(jumps[:, 0]) == {499, 500} and set(jumps[:, 1]) == {2}


def test_demo_that_ends_moving_is_not_forced_to_rest() -> None:
    t = np.linspace(0, 2.0, 1001)
    Y = np.c_[0.1 * t**2, 0.05 * np.sin(2 * t), 0.02 * t]  # still moving at the end
    auto = DMP.fit(t, Y, 40).rollout(dt=t[1])
    forced = DMP.fit(t, Y, 40, hold=True).rollout(dt=t[1])
    assert rmse(auto.y, Y) < 1e-5
    assert rmse(forced.y, Y) > 3 * rmse(auto.y, Y)


def test_scaled_forcing_learns_demos_of_different_amplitude() -> None:
    t, Y1 = reach(n=1001, amplitude=(0.3, 0.2, -0.1), bump=0.05)
    _, Y2 = reach(n=1001, amplitude=(0.6, 0.4, -0.2), bump=0.10)  # the same shape, twice as large
    dmp = DMP.fit_many([(t, Y1), (t, Y2)], n_basis=40, scale_forcing=True)
    for Y in (Y1, Y2):
        traj = dmp.rollout(dt=t[1], start=Y[0], goal=Y[-1], start_velocity=np.zeros(3))
        assert rmse(traj.y, Y) < 1e-4


@pytest.mark.parametrize("scaled", [False, True])
def test_a_rollout_continued_from_its_own_state_is_the_rollout(scaled: bool) -> None:
    """``rollout(start_time=t_k, start=y_k, start_velocity=yd_k, scale_start=y_0)``: the motion
    from sample k on, to rounding, with the forcing scaled from the motion's own start (scaled
    from y_k instead, a goal-distance DMP would shrink its forcing as it nears the goal)."""
    from dmpctl.dmp import PoseDMP

    t = np.linspace(0.0, 2.0, 2001)
    Y = np.zeros((len(t), 9))
    Y[:, 0], Y[:, 1], Y[:, 2] = np.sin(t), 0.1 * t**2, 0.3 * t
    Y[:, 3], Y[:, 6] = np.cos(0.25 * t), np.sin(0.25 * t)
    Y[:, 7], Y[:, 8] = 0.2 * t, -0.1 * t
    dmp = PoseDMP.fit(t, Y, n_basis=30, scale_forcing=scaled)
    goal = dmp.goal + np.r_[0.05, -0.03, 0.02, 0, 0, 0, 0, 0.1, 0.0]
    goal[3:7] /= np.linalg.norm(goal[3:7])
    full = dmp.rollout(dt=0.001, duration=3.0, goal=goal)
    for k in (1, 1234, len(full.t) - 2):
        rest = dmp.rollout(dt=0.001, duration=3.0, start=full.y[k], start_velocity=full.yd[k], goal=goal,
                           start_time=full.t[k], scale_start=full.y[0])
        assert len(rest.t) == len(full.t) - k
        np.testing.assert_allclose(rest.y, full.y[k:], atol=1e-10)
        np.testing.assert_allclose(rest.yd, full.yd[k:], atol=1e-8)
    with pytest.raises(ValueError, match="start_time"):
        dmp.rollout(dt=0.001, duration=3.0, start_time=3.5)
