"""Real kinesthetic demonstrations (../shared/datasets/kinesthetic-3d, skipped when absent).

Every recording there has one or two discontinuities (the position jumps by 1-18 cm between
two samples, 10 ms apart, while the arm moves at under 0.5 m/s): the learner must name them,
refuse to fit them silently, and learn the clean parts well.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dmpctl.dmp import DMP, DemonstrationWarning, find_jumps


def demos(shared):
    files = sorted((shared / "datasets" / "kinesthetic-3d").glob("*/*.csv"))
    if not files:
        pytest.skip("kinesthetic-3d dataset not present")
    out = []
    for path in files:
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        out.append((f"{path.parent.name}/{path.name}", data[:, 0], data[:, 1:4]))
    return out


def largest_step(Y):
    """Independent check: the sample step with the largest displacement."""
    return int(np.argmax(np.linalg.norm(np.diff(Y, axis=0), axis=1)))


def test_every_jump_is_reported_with_its_sample(shared) -> None:
    for name, t, Y in demos(shared):
        k = largest_step(Y)
        with pytest.raises(ValueError, match=rf"between samples {k} and {k + 1}.*allow_jumps=True"):
            DMP.fit(t, Y, 50)


def test_allow_jumps_warns_and_still_fits(shared) -> None:
    name, t, Y = demos(shared)[0]
    with pytest.warns(DemonstrationWarning, match="allow_jumps=True"):
        dmp = DMP.fit(t, Y, 50, allow_jumps=True)
    traj = dmp.rollout()
    assert np.all(np.isfinite(traj.y))
    assert np.abs(traj.y[-1] - Y[-1]).max() < 1e-3


def test_clean_parts_are_learned_well(shared) -> None:
    # The part after the last jump is clean: it starts moving and ends at rest at the target.
    errors = []
    for name, t, Y in demos(shared):
        k = int(find_jumps(t, Y, 0.5)[:, 0].max()) + 1
        t_clean, Y_clean = t[k:] - t[k], Y[k:]
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no warning on clean data
            dmp = DMP.fit(t_clean, Y_clean, 50)
        traj = dmp.rollout()
        y = np.stack([np.interp(t_clean, traj.t, traj.y[:, d]) for d in range(3)], axis=1)
        errors.append(np.sqrt(np.mean(np.sum((y - Y_clean) ** 2, axis=1))))
        assert np.abs(traj.y[-1] - Y_clean[-1]).max() < 2e-4, name
    assert max(errors) < 5e-4  # metres; measured 0.01-0.2 mm
    assert np.median(errors) < 1e-4


def test_several_demonstrations_of_one_step(shared) -> None:
    clean = []
    for name, t, Y in demos(shared):
        if name.startswith("pick-box/"):
            k = int(find_jumps(t, Y, 0.5)[:, 0].max()) + 1
            clean.append((t[k:] - t[k], Y[k:]))
    dmp = DMP.fit_many(clean, n_basis=30)
    goals = np.array([Y[-1] for _, Y in clean])
    assert np.abs(dmp.goal - goals.mean(axis=0)).max() < 1e-3
    for t, Y in clean:  # from each demo's own start to its own target, at the mean speed
        traj = dmp.rollout(start=Y[0], goal=Y[-1], start_velocity=np.zeros(3))
        assert np.abs(traj.y[-1] - Y[-1]).max() < 1e-3
        assert np.all(np.isfinite(traj.y))
