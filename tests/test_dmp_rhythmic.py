"""Rhythmic DMP learned from one period: reproduction, period, amplitude, convergence."""

from __future__ import annotations

import numpy as np
import pytest

from dmpctl.dmp import DemonstrationWarning, RhythmicDMP

PERIOD = 0.8


def one_period(n: int = 161):
    t = np.linspace(0.0, PERIOD, n)
    phase = 2 * np.pi * t / PERIOD
    Y = np.c_[0.05 * np.sin(phase) + 0.02 * np.sin(2 * phase), 0.03 * np.cos(phase) ** 3, 0.01 * np.sin(3 * phase)]
    return t, Y + np.array([0.5, 0.1, 0.3])


@pytest.fixture(scope="module")
def rhythm():
    return RhythmicDMP.fit(*one_period(), n_basis=30)


def test_reproduces_the_period(rhythm) -> None:
    t, Y = one_period()
    traj = rhythm.rollout(dt=0.0005, duration=2 * PERIOD)
    for k in range(2):  # the same period twice in a row
        y = np.stack([np.interp(t + k * PERIOD, traj.t, traj.y[:, d]) for d in range(3)], axis=1)
        assert np.abs(y - Y).max() < 1e-5


def dominant_period(t, y):
    centred = y - y.mean()
    crossings = t[1:][(centred[:-1] < 0) & (centred[1:] >= 0)]
    return np.diff(crossings).mean()


def test_new_period_and_amplitude(rhythm) -> None:
    _, Y = one_period()
    traj = rhythm.rollout(dt=0.001, duration=6.0, period=0.5, amplitude=2.0, start=rhythm.goal)
    late = traj.t > 2.0  # after the transient from rest
    assert np.isclose(dominant_period(traj.t[late], traj.y[late, 0]), 0.5, rtol=2e-3)
    ratio = np.ptp(traj.y[late], axis=0) / np.ptp(Y, axis=0)
    assert np.allclose(ratio, 2.0, rtol=2e-3)
    assert np.allclose(traj.y[late].mean(axis=0), Y.mean(axis=0), atol=2e-3)


def test_converges_to_the_limit_cycle_from_rest(rhythm) -> None:
    on_cycle = rhythm.rollout(dt=0.001, duration=3 * PERIOD)
    from_rest = rhythm.rollout(dt=0.001, duration=3 * PERIOD, start=rhythm.goal + 0.02)
    assert np.abs(from_rest.y[0] - on_cycle.y[0]).max() > 0.01
    assert np.abs(from_rest.y[-500:] - on_cycle.y[-500:]).max() < 1e-5


def test_step_matches_rollout(rhythm) -> None:
    traj = rhythm.rollout(dt=0.005, duration=1.0)
    rhythm.reset()
    stepped = np.array([rhythm.step(0.005)[0] for _ in range(len(traj.t) - 1)])
    assert np.abs(stepped - traj.y[1:]).max() < 1e-12


def test_open_demo_warns_and_too_long_demo_is_refused() -> None:
    t, Y = one_period()
    with pytest.warns(DemonstrationWarning, match="does not return to its start"):
        RhythmicDMP.fit(t[:100], Y[:100], 20)
    with pytest.raises(ValueError, match="more than one period"):
        RhythmicDMP.fit(t, Y, 20, period=0.5)
    with pytest.raises(ValueError, match="too few samples"):
        RhythmicDMP.fit(t[:30], Y[:30], 20)
    # samples that do not repeat the first one, with the period given
    open_t, open_Y = t[:-1], Y[:-1]
    dmp = RhythmicDMP.fit(open_t, open_Y, 30, period=PERIOD)
    assert np.abs(dmp.rollout(dt=t[1]).y[:-1] - open_Y).max() < 5e-5  # 200 Hz rollout
