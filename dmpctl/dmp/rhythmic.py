"""Rhythmic (periodic) DMP, Ijspeert et al. 2013, learned from one period of a demonstration.

    tau dz/dt = alpha_z (beta_z (g - y) - z) + f(phi),   tau dy/dt = z,   tau dphi/dt = 1
    f(phi) = sum_i psi_i w_i / sum_i psi_i * r,          psi_i = exp(h (cos(phi - c_i) - 1))

with ``tau = period / (2 pi)``, von Mises kernels ``psi_i`` equally spaced in phase, ``g`` the
anchor (centre) of the oscillation and ``r`` its amplitude (1 reproduces the demonstration).

Learning: the transformation system is linear and time-invariant in the phase, so its
periodic steady state is the input's Fourier series times the frequency response
``1 / (-k^2 + i alpha_z k + alpha_z beta_z)``. The weights make that steady state match the
demonstrated period in the least-squares sense (no derivative of the data is taken).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmpctl.dmp import _lti
from dmpctl.dmp._checks import DemonstrationWarning, as_demo, as_vector, check_jumps, positive
from dmpctl.dmp.discrete import DEFAULT_ALPHA_Z, DEFAULT_MAX_JUMP_SPEED, Trajectory
from dmpctl.dmp.io import Storable

TWO_PI = 2.0 * math.pi


def von_mises_features(phi: NDArray, centres: NDArray, width: float) -> NDArray:
    """Normalized von Mises kernels (n, N) at phases ``phi`` (n,)."""
    psi = np.exp(width * (np.cos(np.subtract.outer(phi, centres)) - 1.0))
    return psi / psi.sum(axis=1, keepdims=True)


class RhythmicDMP(Storable):
    """A periodic primitive over D dimensions: learn with :meth:`fit`, run with :meth:`rollout`."""

    kind = "RhythmicDMP"

    def __init__(
        self,
        weights: ArrayLike,
        goal: ArrayLike,
        period: float,
        *,
        cycle_start: ArrayLike | None = None,
        cycle_start_velocity: ArrayLike | None = None,
        dt: float = 0.001,
        alpha_z: float = DEFAULT_ALPHA_Z,
        beta_z: float | None = None,
        width: float | None = None,
    ) -> None:
        self.weights = np.array(weights, dtype=float)
        if self.weights.ndim != 2:
            raise ValueError(f"weights must have shape (n_basis, D), got {self.weights.shape}")
        n_basis, n_dims = self.weights.shape
        zeros = np.zeros(n_dims)
        self.goal = as_vector(goal, zeros, "goal")
        self.period = positive(period, "period")
        self.dt = positive(dt, "dt")
        self.alpha_z = positive(alpha_z, "alpha_z")
        self.beta_z = positive(self.alpha_z / 4.0 if beta_z is None else beta_z, "beta_z")
        # Neighbouring kernels cross at 84 % of their peak, h (1 - cos(pi / N)) = ln(2) / 4:
        # measured 1000x better reproduction than crossing at half height.
        default_width = 0.25 * math.log(2.0) / (1.0 - math.cos(math.pi / n_basis)) if n_basis > 1 else 1.0
        self.width = positive(default_width if width is None else width, "width")
        self.centres = np.linspace(0.0, TWO_PI, n_basis, endpoint=False)
        # Offset from the anchor and velocity on the limit cycle at phase 0 (amplitude 1).
        self.cycle_start = as_vector(cycle_start, zeros, "cycle_start")
        self.cycle_start_velocity = as_vector(cycle_start_velocity, zeros, "cycle_start_velocity")
        self.reset()

    @property
    def n_basis(self) -> int:
        return self.weights.shape[0]

    @property
    def n_dims(self) -> int:
        return self.weights.shape[1]

    @classmethod
    def fit(
        cls,
        t: ArrayLike,
        Y: ArrayLike,
        n_basis: int = 30,
        *,
        period: float | None = None,
        alpha_z: float = DEFAULT_ALPHA_Z,
        beta_z: float | None = None,
        regularization: float = 1e-9,
        allow_jumps: bool = False,
        max_jump_speed: float = DEFAULT_MAX_JUMP_SPEED,
    ) -> RhythmicDMP:
        """Learn from one period: ``t`` (n,), ``Y`` (n, D).

        Without ``period`` the demonstration spans exactly one period (its last sample is at
        the phase of its first; a warning says so if it does not return near its start).
        With ``period`` the samples may cover one period without repeating the first.
        """
        if not isinstance(n_basis, (int, np.integer)) or n_basis < 2:
            raise ValueError(f"n_basis must be an integer >= 2, got {n_basis!r}")
        t, Y = as_demo(t, Y, max(2 * int(n_basis), 10))
        check_jumps(t, Y, max_jump_speed, allow_jumps)
        span = t[-1] - t[0]
        if period is None:
            period = span
            gap = np.abs(Y[-1] - Y[0])
            size = np.ptp(Y, axis=0)
            if np.any(gap > 0.1 * np.maximum(size, 1e-12)):
                warnings.warn(
                    "the demonstration does not return to its start (gap "
                    f"{gap.max():.3g}); it is taken as one period of {period:.4g} s — pass period= if that is wrong",
                    DemonstrationWarning,
                    stacklevel=2,
                )
        period = positive(period, "period")
        if span > period * (1 + 1e-9):
            raise ValueError(f"the demonstration lasts {span:.6g} s, more than one period ({period:.6g} s)")
        dmp = cls(np.zeros((int(n_basis), Y.shape[1])), Y.mean(axis=0), period, dt=float(np.mean(np.diff(t))), alpha_z=alpha_z, beta_z=beta_z)
        phases = TWO_PI * (t - t[0]) / period
        n_grid = int(2 ** math.ceil(math.log2(max(len(t), 32 * n_basis))))
        grid = np.linspace(0.0, TWO_PI, n_grid, endpoint=False)
        response, response_rate = dmp._periodic_response(von_mises_features(grid, dmp.centres, dmp.width))
        # Linear interpolation from the periodic grid to the demonstrated phases.
        pos = phases / TWO_PI * n_grid
        index = np.floor(pos).astype(np.int64) % n_grid
        frac = (pos - np.floor(pos))[:, None]
        design = (1.0 - frac) * response[index] + frac * response[(index + 1) % n_grid]
        normal = np.dot(design.T, design)
        normal += regularization * np.trace(normal) / n_basis * np.eye(n_basis)
        dmp.weights = np.linalg.solve(normal, np.dot(design.T, Y - dmp.goal))
        dmp.cycle_start = response[0] @ dmp.weights
        dmp.cycle_start_velocity = (response_rate[0] @ dmp.weights) / dmp.tau
        dmp.reset()
        return dmp

    @property
    def tau(self) -> float:
        return self.period / TWO_PI

    def _periodic_response(self, features: NDArray) -> tuple[NDArray, NDArray]:
        """Steady-state ``e`` and ``de/dphi`` (n_grid, N) for periodic inputs sampled on a grid."""
        n_grid = features.shape[0]
        spectrum = np.fft.rfft(features, axis=0)
        k = np.arange(spectrum.shape[0])
        gain = 1.0 / (-(k**2) + 1j * self.alpha_z * k + self.alpha_z * self.beta_z)
        e = np.fft.irfft(spectrum * gain[:, None], n=n_grid, axis=0)
        ed = np.fft.irfft(spectrum * (1j * k * gain)[:, None], n=n_grid, axis=0)
        return e, ed

    def forcing(self, phi: ArrayLike, amplitude: float = 1.0) -> NDArray:
        """f(phi) (n, D) at phases ``phi`` (rad)."""
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        return amplitude * np.dot(von_mises_features(phi, self.centres, self.width), self.weights)

    def rollout(
        self,
        dt: float | None = None,
        duration: float | None = None,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        amplitude: float = 1.0,
        period: float | None = None,
        start_velocity: ArrayLike | None = None,
    ) -> Trajectory:
        """Oscillate for ``duration`` seconds (default one period) about ``goal`` (the anchor).

        ``amplitude`` scales the oscillation (1 = as demonstrated), ``period`` sets its
        frequency. Without ``start`` the motion starts on its limit cycle at phase 0 (the
        demonstration itself); with ``start`` (and ``start_velocity``, default 0) it converges
        to the limit cycle within a few ``2 tau / alpha_z``.
        """
        dt = positive(self.dt if dt is None else dt, "dt")
        period = positive(self.period if period is None else period, "period")
        duration = positive(period if duration is None else duration, "duration")
        r = float(amplitude)
        if not np.isfinite(r):
            raise ValueError(f"amplitude must be finite, got {amplitude}")
        tau = period / TWO_PI
        g = as_vector(goal, self.goal, "goal")
        y0 = as_vector(start, g + r * self.cycle_start, "start")
        default_v0 = r * self.cycle_start_velocity * (self.period / period) if start is None else np.zeros(self.n_dims)
        v0 = as_vector(start_velocity, default_v0, "start_velocity")
        n = int(math.floor(duration / dt + 1e-9)) + 1
        t = np.arange(n, dtype=np.float64) * dt
        f = self.forcing(t / tau, r)
        e, z = _lti.simulate(self.alpha_z, self.beta_z, dt / tau, y0 - g, tau * v0, f)
        ydd = (self.alpha_z * (-self.beta_z * e - z) + f) / tau**2
        return Trajectory(t, e + g, z / tau, ydd)

    def reset(
        self,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        amplitude: float = 1.0,
        period: float | None = None,
        start_velocity: ArrayLike | None = None,
        phase_stop_gain: float = 0.0,
    ) -> None:
        """Prepare :meth:`step` (same arguments as :meth:`rollout`; ``phase_stop_gain`` as in DMP)."""
        self.run_period = positive(self.period if period is None else period, "period")
        self.run_goal = as_vector(goal, self.goal, "goal")
        self.amplitude = float(amplitude)
        self.y = as_vector(start, self.run_goal + self.amplitude * self.cycle_start, "start")
        default_v0 = self.amplitude * self.cycle_start_velocity * (self.period / self.run_period) if start is None else np.zeros(self.n_dims)
        self.yd = as_vector(start_velocity, default_v0, "start_velocity")
        self.phase = 0.0
        self.time = 0.0
        self.phase_stop_gain = float(phase_stop_gain)

    def step(self, dt: float, actual: ArrayLike | None = None) -> tuple[NDArray, NDArray]:
        """Advance one tick; returns ``(y, yd)``. The phase keeps growing (it is not wrapped)."""
        dt = positive(dt, "dt")
        tau = self.run_period / TWO_PI
        slow = 1.0
        if actual is not None and self.phase_stop_gain > 0.0:
            slow = 1.0 + self.phase_stop_gain * float(np.linalg.norm(as_vector(actual, self.y, "actual") - self.y))
        phi1 = self.phase + dt / (tau * slow)
        f = self.forcing(np.array([self.phase, phi1]), self.amplitude)
        e, z = _lti.step_state(self.alpha_z, self.beta_z, dt / tau, self.y - self.run_goal, tau * self.yd, f[0], f[1])
        self.y = e + self.run_goal
        self.yd = z / tau
        self.phase = phi1
        self.time += dt
        return self.y.copy(), self.yd.copy()

    def to_arrays(self) -> tuple[dict, dict[str, NDArray]]:
        params = {"period": self.period, "dt": self.dt, "alpha_z": self.alpha_z, "beta_z": self.beta_z, "width": self.width}
        arrays = {
            "weights": self.weights,
            "goal": self.goal,
            "cycle_start": self.cycle_start,
            "cycle_start_velocity": self.cycle_start_velocity,
        }
        return params, arrays

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict[str, NDArray]) -> RhythmicDMP:
        return cls(
            arrays["weights"],
            arrays["goal"],
            params["period"],
            cycle_start=arrays["cycle_start"],
            cycle_start_velocity=arrays["cycle_start_velocity"],
            dt=params["dt"],
            alpha_z=params["alpha_z"],
            beta_z=params["beta_z"],
            width=params["width"],
        )


    def __repr__(self) -> str:
        return f"RhythmicDMP(n_basis={self.n_basis}, n_dims={self.n_dims}, period={self.period:g})"
