"""The rollouts' filter kernel: scipy.signal.lfilter's own, loaded without scipy.signal."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from dmpctl.dmp import _lti


def test_kernel_matches_lfilter_to_the_bit():
    import scipy.signal

    rng = np.random.default_rng(3)
    b = rng.normal(size=3)
    a = np.r_[1.0, -1.9, 0.905]
    x = rng.normal(size=(3000, 7))
    zi = rng.normal(size=(2, 7))
    y, zf = _lti._linear_filter_kernel()(b, a, x, 0, zi)
    y_ref, zf_ref = scipy.signal.lfilter(b, a, x, axis=0, zi=zi)
    assert np.array_equal(y, y_ref) and np.array_equal(zf, zf_ref)


def test_simulate_matches_the_exact_step():
    """simulate (the filter) and step_state (one exact step at a time) give the same states."""
    rng = np.random.default_rng(4)
    f = rng.normal(size=(200, 3))
    e0, z0 = rng.normal(size=3), rng.normal(size=3)
    e, z = _lti.simulate(25.0, 6.25, 0.01, e0, z0, f)
    state = (e0, z0)
    for k in range(1, len(f)):
        state = _lti.step_state(25.0, 6.25, 0.01, *state, f[k - 1], f[k])
        np.testing.assert_allclose(e[k], state[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(z[k], state[1], rtol=0, atol=1e-12)


def test_a_rollout_does_not_import_scipy_signal():
    """What a run's planning does (import the primitives, roll out) leaves scipy.signal out (0.7 s)."""
    code = ("import sys, numpy as np; import dmpctl.dmp, dmpctl.task.planning; from dmpctl.dmp import _lti; "
            "_lti.simulate(25.0, 6.25, 0.01, 0.0, 0.0, np.ones((10, 2))); print('scipy.signal' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
