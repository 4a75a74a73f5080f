"""Exact discretization of the DMP transformation system and its loop-free simulation.

In normalized time s = t / tau and error coordinates e = y - g, the transformation system of
the paper's eq. 1 is the linear time-invariant system

    de/ds = z,    dz/ds = -alpha_z beta_z e - alpha_z z + f(s),

with a known input f (the forcing term depends only on the phase, which is closed form). With
f linearly interpolated over each sample (first-order hold), one sample of length h maps the
state exactly: ``state' = Phi state + G0 f_k + G1 (f_{k+1} - f_k)``. That linear recurrence
is evaluated for all samples and dimensions at once by ``scipy.signal.lfilter``'s kernel.

Why the kernel is loaded by hand: ``import scipy.signal`` runs the package's ``__init__``, which
imports scipy.stats, the windows, the LTI classes and more (0.7 s, half of ``dmpctl run``'s
start-up) for the one IIR filter used here. ``lfilter`` itself only checks its arguments and
calls ``scipy.signal._sigtools._linear_filter`` when the denominator has more than one
coefficient, so the rollouts load that extension module directly (same code, same results to
the bit) and fall back to ``scipy.signal.lfilter`` if it cannot be found.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray


@lru_cache(maxsize=1)
def _linear_filter_kernel():
    """``scipy.signal._sigtools._linear_filter`` without importing ``scipy.signal`` (see the
    module's docstring); ``scipy.signal.lfilter`` when the kernel is not where scipy keeps it."""
    name = "scipy.signal._sigtools"
    module = sys.modules.get(name)
    if module is None and "scipy.signal" not in sys.modules:
        import scipy

        folder = Path(scipy.__file__).parent / "signal"
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = folder / f"_sigtools{suffix}"
            if path.is_file():
                spec = importlib.util.spec_from_file_location(name, path)
                assert spec is not None and spec.loader is not None  # an extension module's file always has both
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
                break
    kernel = getattr(module, "_linear_filter", None)
    if kernel is not None:
        return kernel
    import scipy.signal

    return lambda b, a, x, axis, zi: scipy.signal.lfilter(b, a, x, axis=axis, zi=zi)


@lru_cache(maxsize=256)
def discretize(alpha_z: float, beta_z: float, h: float) -> tuple[NDArray, NDArray, NDArray]:
    """``(Phi, G0, G1)`` for one step of normalized length ``h`` (first-order hold input)."""
    aug = np.zeros((4, 4))
    aug[:2, :2] = h * np.array([[0.0, 1.0], [-alpha_z * beta_z, -alpha_z]])
    aug[1, 2] = h
    aug[2, 3] = 1.0
    import scipy.linalg

    big = scipy.linalg.expm(aug)
    return big[:2, :2].copy(), big[:2, 2].copy(), big[:2, 3].copy()


def step_state(
    alpha_z: float, beta_z: float, h: float, e: NDArray, z: NDArray, f0: NDArray, f1: NDArray
) -> tuple[NDArray, NDArray]:
    """One exact step of normalized length ``h`` from state ``(e, z)`` with input ``f0 -> f1``."""
    phi, g0, g1 = discretize(float(alpha_z), float(beta_z), float(h))
    df = f1 - f0
    e_new = phi[0, 0] * e + phi[0, 1] * z + g0[0] * f0 + g1[0] * df
    z_new = phi[1, 0] * e + phi[1, 1] * z + g0[1] * f0 + g1[1] * df
    return e_new, z_new


def simulate(
    alpha_z: float, beta_z: float, h: float, e0: ArrayLike, z0: ArrayLike, forcing: NDArray
) -> tuple[NDArray, NDArray]:
    """States ``(e, z)`` at n uniform samples (spacing ``h`` in normalized time).

    ``forcing`` has shape (n, ...) (the input at the samples), ``e0`` and ``z0`` the shape of
    one sample. With ``P = G0 - G1`` and ``Q = G1`` the state obeys ``s_k = Phi s_{k-1} + Q f_k
    + P f_{k-1}``, whose transfer function ``adj(I - Phi z^-1) / det(I - Phi z^-1)`` gives one
    IIR filter of order 2 per state component; the initial state enters as the filter's
    initial conditions (its past outputs ``Phi^-1 c``, ``Phi^-2 c`` with ``c = s_0 - Q f_0``).
    """
    phi, g0, g1 = discretize(float(alpha_z), float(beta_z), float(h))
    f = np.asarray(forcing, dtype=float)
    p, q = g0 - g1, g1
    a1 = -(phi[0, 0] + phi[1, 1])
    a2 = phi[0, 0] * phi[1, 1] - phi[0, 1] * phi[1, 0]
    denominator = np.array([1.0, a1, a2])
    b_e = np.array([q[0], p[0] - phi[1, 1] * q[0] + phi[0, 1] * q[1], -phi[1, 1] * p[0] + phi[0, 1] * p[1]])
    b_z = np.array([q[1], p[1] - phi[0, 0] * q[1] + phi[1, 0] * q[0], -phi[0, 0] * p[1] + phi[1, 0] * p[0]])
    c = np.stack((np.broadcast_to(e0, f.shape[1:]), np.broadcast_to(z0, f.shape[1:]))) - q[:, None] * f[0][None]
    c = c.reshape(2, -1)
    inv = np.linalg.inv(phi)
    past1 = inv @ c  # state at k = -1 of the free motion
    past2 = inv @ past1
    linear_filter = _linear_filter_kernel()
    outputs = []
    for row, b in ((0, b_e), (1, b_z)):
        # zi has lfilter's expected shape (2, *f.shape[1:]): lfilter would pass it on as it is.
        zi = np.stack((-a1 * past1[row] - a2 * past2[row], -a2 * past1[row])).reshape((2,) + f.shape[1:])
        y, _ = linear_filter(b, denominator, f, 0, zi)
        outputs.append(y)
    return outputs[0], outputs[1]
