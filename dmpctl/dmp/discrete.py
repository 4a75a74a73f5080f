"""Discrete dynamical movement primitive over D dimensions (the paper's eqs. 1-6).

Transformation system (eq. 1), per dimension, with duration ``tau``::

    tau dz/dt = alpha_z (beta_z (g - y) - z) + f(x),     tau dy/dt = z

canonical system (eq. 3) ``tau dx/dt = -alpha_x x`` (so ``x = exp(-alpha_x t / tau)``), and the
forcing term (eqs. 2, 4) ``f(x) = sum_i psi_i(x) w_i / sum_i psi_i(x) * x`` with Gaussian
kernels ``psi_i = exp(-h_i (x - c_i)^2)``. Optionally ``f`` is multiplied by
``(g - y0) / (g_demo - y0_demo)`` per dimension (Ijspeert et al. 2013), with a floor.

Defaults: ``alpha_z = 25``, ``beta_z = alpha_z / 4`` (critically damped), ``alpha_x = ln 100`` so
the phase is 0.01 at the end of the duration, kernel centres equally spaced in time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmpctl.dmp import _lti
from dmpctl.dmp._checks import as_demo, as_vector, check_jumps, end_estimates, positive
from dmpctl.dmp.io import Storable

#: Default stiffness term; ``beta_z = alpha_z / 4`` makes the spring-damper critically damped.
DEFAULT_ALPHA_Z = 25.0
#: Phase at the end of the duration (the forcing term has faded to 1 % by then).
DEFAULT_FINAL_PHASE = 0.01
#: Default velocity change within one sample above which a sample step counts as a jump.
DEFAULT_MAX_JUMP_SPEED = 0.5
#: The (g - y0) scaling only applies where the demo's |g - y0| is at least this fraction of its range.
DEFAULT_AMPLITUDE_FLOOR = 0.05


class Trajectory(NamedTuple):
    """A sampled motion: times (n,), positions (n, D), velocities and accelerations (n, D)."""

    t: NDArray[np.float64]
    y: NDArray[np.float64]
    yd: NDArray[np.float64]
    ydd: NDArray[np.float64]


def kernel_centres(n_basis: int, alpha_x: float, width_scale: float = 1.0) -> tuple[NDArray, NDArray]:
    """Centres (equally spaced in time) and widths ``h_i = 1 / (s (c_{i+1} - c_i))^2`` in phase,
    ``s = width_scale`` (1: the default; 2: kernels twice as wide, a smoother forcing term).

    Neighbouring kernels then cross at exp(-1/4) of their peak: enough overlap for a smooth
    forcing term, narrow enough for the paper's per-kernel regression (measured: best
    reproduction for both fitting methods within a factor of 2 of this width).
    """
    centres = np.exp(-alpha_x * np.linspace(0.0, 1.0, n_basis))
    if n_basis == 1:
        return centres, np.ones(1)
    gaps = np.abs(np.diff(centres))
    gaps = np.append(gaps, gaps[-1])
    widths = 1.0 / (width_scale * gaps) ** 2
    return centres, widths


def _kernels(x: NDArray, centres: NDArray, widths: NDArray) -> NDArray:
    """Unnormalized Gaussian kernels (n, N); phases below the last centre use that centre.

    During the duration the phase never goes below the last centre; holding the kernels
    there afterwards avoids 0/0 when every kernel underflows far past the end. Exponents are
    clipped at -230 (exp = 1e-100, nothing next to the nearest kernel): products of smaller
    values are subnormal numbers, which make every matrix product several times slower.
    """
    x = np.maximum(np.asarray(x, dtype=float), centres[-1])
    psi = np.subtract.outer(x, centres)
    np.multiply(psi, psi, out=psi)
    psi *= -widths
    np.maximum(psi, -230.0, out=psi)
    return np.exp(psi, out=psi)


def phase_features(x: NDArray, centres: NDArray, widths: NDArray) -> NDArray:
    """``psi_i(x) / sum_j psi_j(x) * x`` for phases ``x`` (n,): the regressors of the weights (n, N)."""
    psi = _kernels(x, centres, widths)
    psi *= (np.asarray(x, dtype=float) / psi.sum(axis=1))[:, None]
    return psi


#: The fit also asks the DMP to rest at the goal for this fraction of the duration after its end.
HOLD_FRACTION = 0.2


@lru_cache(maxsize=32)
def _grid_response(alpha_z: float, beta_z: float, alpha_x: float, n_basis: int, n_grid: int,
                   width_scale: float = 1.0) -> tuple[NDArray, NDArray]:
    """Rollout response to each weight and free responses to e0 and z0 on a uniform grid.

    The grid covers the normalized duration [0, 1] with ``n_grid`` samples and continues with
    the same spacing over the hold [1, 1 + HOLD_FRACTION]; shapes (n_grid + n_hold, N) and
    (n_grid + n_hold, 2). Both depend only on the DMP's constants, not on the data, so
    demonstrations on the same grid share them (the cached arrays are read-only).
    """
    centres, widths = kernel_centres(n_basis, alpha_x, width_scale)
    h = 1.0 / (n_grid - 1)
    n_hold = int(round(HOLD_FRACTION / h))
    grid = np.arange(n_grid + n_hold) * h
    features = phase_features(np.exp(-alpha_x * grid), centres, widths)
    response, _ = _lti.simulate(alpha_z, beta_z, h, 0.0, 0.0, features)
    free, _ = _lti.simulate(alpha_z, beta_z, h, np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.zeros((len(grid), 2)))
    response.setflags(write=False)
    free.setflags(write=False)
    return response, free


class DMP(Storable):
    """A discrete DMP over D dimensions, learned from one or several demonstrations.

    Create one with :meth:`DMP.fit` or :meth:`DMP.fit_many`; generate motions with
    :meth:`rollout` (whole trajectory, loop-free) or :meth:`reset` + :meth:`step` (per tick).
    """

    kind = "DMP"

    def __init__(
        self,
        weights: ArrayLike,
        start: ArrayLike,
        goal: ArrayLike,
        duration: float,
        *,
        start_velocity: ArrayLike | None = None,
        dt: float = 0.001,
        alpha_z: float = DEFAULT_ALPHA_Z,
        beta_z: float | None = None,
        alpha_x: float | None = None,
        scale_forcing: bool = False,
        amplitude: ArrayLike | None = None,
        amplitude_floor: ArrayLike | None = None,
        width_scale: float = 1.0,
    ) -> None:
        self.weights = np.array(weights, dtype=float)
        if self.weights.ndim != 2 or self.weights.shape[0] < 1:
            raise ValueError(f"weights must have shape (n_basis, D), got {self.weights.shape}")
        n_basis, n_dims = self.weights.shape
        zeros = np.zeros(n_dims)
        self.start = as_vector(start, zeros, "start")
        self.goal = as_vector(goal, zeros, "goal")
        self.start_velocity = as_vector(start_velocity, zeros, "start_velocity")
        self.duration = positive(duration, "duration")
        self.dt = positive(dt, "dt")
        self.alpha_z = positive(alpha_z, "alpha_z")
        self.beta_z = positive(self.alpha_z / 4.0 if beta_z is None else beta_z, "beta_z")
        self.alpha_x = positive(-math.log(DEFAULT_FINAL_PHASE) if alpha_x is None else alpha_x, "alpha_x")
        self.scale_forcing = bool(scale_forcing)
        self.amplitude = as_vector(amplitude, self.goal - self.start, "amplitude")
        self.amplitude_floor = as_vector(amplitude_floor, zeros, "amplitude_floor")
        self.width_scale = positive(width_scale, "width_scale")
        self.centres, self.widths = kernel_centres(n_basis, self.alpha_x, self.width_scale)
        self.reset()

    # ------------------------------------------------------------------ properties
    @property
    def n_basis(self) -> int:
        return self.weights.shape[0]

    @property
    def n_dims(self) -> int:
        return self.weights.shape[1]

    # ------------------------------------------------------------------ learning
    @classmethod
    def fit(
        cls,
        t: ArrayLike,
        Y: ArrayLike,
        n_basis: int = 50,
        *,
        method: str = "rollout",
        alpha_z: float = DEFAULT_ALPHA_Z,
        beta_z: float | None = None,
        alpha_x: float | None = None,
        scale_forcing: bool = False,
        regularization: float = 1e-9,
        smoothing_window: float | None = None,
        allow_jumps: bool = False,
        max_jump_speed: float = DEFAULT_MAX_JUMP_SPEED,
        goal: ArrayLike | None = None,
        hold: bool | None = None,
        width_scale: float = 1.0,
    ) -> DMP:
        """Learn a DMP from one demonstration: times ``t`` (n,), positions ``Y`` (n, D).

        ``method="rollout"`` (default) chooses the weights so the DMP's own rollout matches
        the demonstrated positions in the least-squares sense (the rollout is linear in the
        weights; no derivative of the data is taken). With ``hold`` (default: when the
        demonstration ends at rest) it also asks the DMP to rest at the goal for 20 % of the
        duration after the end, which pins the last kernels (they barely move the positions). ``method="lwr"`` is the paper's eq. 5-6:
        forces from Savitzky-Golay derivatives (window ``smoothing_window`` seconds, default
        2 % of the duration) regressed per kernel. Time stamps may be non-uniform.
        ``regularization`` is a ridge term relative to the mean diagonal of the normal matrix.
        ``goal`` fixes the goal instead of estimating it from the end of the demonstration.
        A sample step that no arm can make (see ``max_jump_speed``, in units/s) raises a
        ``ValueError`` naming its samples unless ``allow_jumps=True`` (then it warns).
        """
        return cls.fit_many(
            [(t, Y)],
            n_basis,
            method=method,
            alpha_z=alpha_z,
            beta_z=beta_z,
            alpha_x=alpha_x,
            scale_forcing=scale_forcing,
            regularization=regularization,
            smoothing_window=smoothing_window,
            allow_jumps=allow_jumps,
            max_jump_speed=max_jump_speed,
            goal=goal,
            hold=hold,
            width_scale=width_scale,
        )

    @classmethod
    def fit_many(
        cls,
        demos: Sequence[tuple[ArrayLike, ArrayLike]],
        n_basis: int = 50,
        *,
        method: str = "rollout",
        alpha_z: float = DEFAULT_ALPHA_Z,
        beta_z: float | None = None,
        alpha_x: float | None = None,
        scale_forcing: bool = False,
        regularization: float = 1e-9,
        smoothing_window: float | None = None,
        allow_jumps: bool = False,
        max_jump_speed: float = DEFAULT_MAX_JUMP_SPEED,
        goal: ArrayLike | None = None,
        hold: bool | None = None,
        width_scale: float = 1.0,
    ) -> DMP:
        """Learn one DMP from several demonstrations ``[(t, Y), ...]`` of the same step.

        Each demonstration is normalized to its own duration; the weights minimize the summed
        error of all of them. The primitive's default start, goal and duration are the means.
        The goal of every demonstration is estimated from its end (a local cubic fit, so
        noise on the last sample does not become the goal) unless ``goal`` fixes it.
        """
        if not isinstance(n_basis, (int, np.integer)) or n_basis < 1:
            raise ValueError(f"n_basis must be a positive integer, got {n_basis!r}")
        if method not in ("rollout", "lwr"):
            raise ValueError(f"method must be 'rollout' or 'lwr', got {method!r}")
        if len(demos) == 0:
            raise ValueError("need at least one demonstration")
        if not np.isfinite(regularization) or regularization < 0:
            raise ValueError(f"regularization must be >= 0, got {regularization}")
        min_samples = max(2 * int(n_basis), 10)
        checked = []
        for j, (t, Y) in enumerate(demos):
            what = "Y" if len(demos) == 1 else f"demonstration {j}"
            t, Y = as_demo(t, Y, min_samples, what)
            check_jumps(t, Y, max_jump_speed, allow_jumps, what)
            checked.append((t, Y))
        n_dims = checked[0][1].shape[1]
        for j, (_, Y) in enumerate(checked):
            if Y.shape[1] != n_dims:
                raise ValueError(f"demonstration {j} has {Y.shape[1]} dimensions, demonstration 0 has {n_dims}")
        ends = [end_estimates(t, Y) for t, Y in checked]
        durations = np.array([t[-1] - t[0] for t, _ in checked])
        starts = np.array([e[0] for e in ends])
        start_vels = np.array([e[1] for e in ends])
        goals = np.array([e[2] for e in ends])
        if goal is not None:
            goals[:] = as_vector(goal, goals[0], "goal")
        dmp = cls(
            np.zeros((int(n_basis), n_dims)),
            starts.mean(axis=0),
            goals.mean(axis=0),
            float(durations.mean()),
            start_velocity=start_vels.mean(axis=0),
            dt=float(np.mean([np.mean(np.diff(t)) for t, _ in checked])),
            alpha_z=alpha_z,
            beta_z=beta_z,
            alpha_x=alpha_x,
            scale_forcing=scale_forcing,
            width_scale=width_scale,
        )
        # The floor needs only an approximate range: a subsample of at most ~2000 rows is enough.
        ranges = np.max([np.ptp(Y[:: max(1, len(Y) // 2000)], axis=0) for _, Y in checked], axis=0)
        dmp.amplitude_floor = DEFAULT_AMPLITUDE_FLOOR * ranges
        # Per demonstration and dimension: how much the forcing is scaled in that demonstration.
        scales = np.array([dmp.forcing_scale(s, g) for s, g in zip(starts, goals)])
        if method == "rollout":
            if hold is None:
                holds = [_ends_at_rest(t, Y, g) for (t, Y), g in zip(checked, goals)]
            else:
                holds = [bool(hold)] * len(checked)
            dmp.weights = dmp._fit_rollout(checked, starts, start_vels, goals, durations, scales, holds, regularization)
        else:
            dmp.weights = dmp._fit_lwr(checked, goals, durations, scales, smoothing_window)
        dmp.reset()
        return dmp

    def _fit_rollout(self, demos, starts, start_vels, goals, durations, scales, holds, regularization) -> NDArray:
        """Least squares on positions: the rollout is ``free(e0, z0) + response @ weights``."""
        n_grid_max = max(1000, 20 * self.n_basis)
        scaled = not np.all(scales == 1.0)
        normal = np.zeros((self.n_dims, self.n_basis, self.n_basis) if scaled else (self.n_basis, self.n_basis))
        rhs = np.zeros((self.n_basis, self.n_dims))
        for (t, Y), y0, v0, g, tau, scale, hold in zip(demos, starts, start_vels, goals, durations, scales, holds):
            u = (t - t[0]) / tau
            steps = np.diff(u)
            uniform = np.ptp(steps) <= 1e-9 * steps.mean()
            n_grid = len(t) if (uniform and len(t) <= n_grid_max) else n_grid_max
            full_response, full_free = _grid_response(self.alpha_z, self.beta_z, self.alpha_x, self.n_basis, n_grid, self.width_scale)
            response, free = full_response[:n_grid], full_free[:n_grid]
            initial = np.stack((y0 - g, tau * v0))  # (2, D): the free motion is free @ initial
            # target = R^T S^T (Y - g - S free initial); Y - g is never formed (large temporaries are slow)
            if n_grid == len(t):
                gram = np.dot(response.T, response)
                target = np.dot(response.T, Y) - np.outer(response.sum(axis=0), g) - np.dot(np.dot(response.T, free), initial)
            else:
                index, weight = _interpolation_weights(u, n_grid)
                # S^T S of the linear interpolation S is tridiagonal: build it with bincount.
                diag = np.bincount(index, (1 - weight) ** 2, n_grid) + np.bincount(index + 1, weight**2, n_grid)
                off = np.bincount(index, (1 - weight) * weight, n_grid - 1)
                mixed = diag[:, None] * response
                mixed[:-1] += off[:, None] * response[1:]
                mixed[1:] += off[:, None] * response[:-1]
                gram = np.dot(response.T, mixed)
                import scipy.sparse  # here: learning only, not at a run's start-up

                interp = scipy.sparse.csr_matrix(
                    (np.stack((1 - weight, weight), 1).ravel(), np.stack((index, index + 1), 1).ravel(), np.arange(0, 2 * len(u) + 1, 2)),
                    shape=(len(u), n_grid),
                )
                projected = interp.T @ Y
                target = np.dot(response.T, projected) - np.outer(np.dot(response.T, interp.T @ np.ones(len(u))), g)
                target -= np.dot(np.dot(mixed.T, free), initial)
            if hold:
                # Rest at the goal after the end (e = 0 over the hold), as densely weighted as
                # the demo: pins the last kernels, which barely move the positions before the end.
                hold_response, hold_free = full_response[n_grid:], full_free[n_grid:]
                density = len(t) / n_grid
                gram = gram + density * np.dot(hold_response.T, hold_response)
                target -= density * np.dot(np.dot(hold_response.T, hold_free), initial)
            if scaled:
                normal += (scale**2)[:, None, None] * gram[None]
            else:
                normal += gram
            rhs += scale * target
        eye = np.eye(self.n_basis)
        if not scaled:
            normal += regularization * np.trace(normal) / self.n_basis * eye
            return np.linalg.solve(normal, rhs)
        normal += (regularization * np.trace(normal, axis1=1, axis2=2) / self.n_basis)[:, None, None] * eye
        return np.linalg.solve(normal, rhs.T[:, :, None])[:, :, 0].T

    def _fit_lwr(self, demos, goals, durations, scales, smoothing_window) -> NDArray:
        """The paper's eqs. 5-6: forces from smoothed derivatives, one weighted regression per kernel."""
        numerator = np.zeros((self.n_basis, self.n_dims))
        denominator = np.zeros((self.n_basis, self.n_dims))
        for (t, Y), g, tau, scale in zip(demos, goals, durations, scales):
            y, yd, ydd = smooth_derivatives(t, Y, smoothing_window)
            u = (t - t[0]) / tau
            steps = np.diff(u)
            if np.ptp(steps) > 1e-9 * steps.mean():
                u = np.linspace(0.0, 1.0, len(t))  # smooth_derivatives resampled uniformly
            x = np.exp(-self.alpha_x * u)
            force = tau**2 * ydd - self.alpha_z * (self.beta_z * (g - y) - tau * yd)
            psi = _kernels(x, self.centres, self.widths)
            sx = x[:, None] * scale[None, :]  # (n, D): regressor of w in f = w * x * scale
            numerator += np.dot(psi.T, sx * force)
            denominator += np.dot(psi.T, sx * sx)
        return numerator / np.maximum(denominator, 1e-300)

    # ------------------------------------------------------------------ execution
    def forcing_scale(self, start: NDArray, goal: NDArray) -> NDArray:
        """Per-dimension factor on the forcing term: 1, or ``(g - y0) / amplitude`` when scaled
        (what :meth:`rollout` applies for ``start`` and ``goal``; pass it to :meth:`forcing`)."""
        if not self.scale_forcing:
            return np.ones(self.n_dims)
        ok = np.abs(self.amplitude) >= np.maximum(self.amplitude_floor, 1e-12)
        safe = np.where(ok, self.amplitude, 1.0)
        return np.where(ok, (goal - start) / safe, 1.0)

    def forcing(self, x: ArrayLike, scale: NDArray | None = None) -> NDArray:
        """Forcing term f(x) (n, D) at phases ``x`` (n,) (with the demo's own scale by default)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        psi = _kernels(x, self.centres, self.widths)
        factor = x / psi.sum(axis=1)
        f = np.dot(psi, self.weights)
        f *= factor[:, None]
        return f if scale is None else f * scale

    def rollout(
        self,
        dt: float | None = None,
        duration: float | None = None,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        start_velocity: ArrayLike | None = None,
        tail: float = 0.0,
        start_time: float = 0.0,
        scale_start: ArrayLike | None = None,
    ) -> Trajectory:
        """The whole motion, sampled every ``dt`` from 0 to ``duration`` (+ ``tail`` seconds).

        Defaults are the demonstration's own values (dt: its mean sample period; the start
        velocity scaled by the change of speed). A new
        ``duration`` is pure temporal scaling (same path, other speed); ``start_velocity`` lets
        a step begin while the arm still moves. Exact up to the linear interpolation of the
        forcing term within one sample; no Python loop over samples.

        A motion continued from ``start_time`` s into it (its phase there, ``start`` and
        ``start_velocity`` its state then) runs to ``duration`` with sample times counted from
        ``start_time``; with a new ``goal`` it is the DMP's goal change while running, the
        forcing scaled from ``scale_start`` (the motion's own start) as it was from the start.
        """
        dt = positive(self.dt if dt is None else dt, "dt")
        tau = positive(self.duration if duration is None else duration, "duration")
        tail = float(tail)
        if not np.isfinite(tail) or tail < 0:
            raise ValueError(f"tail must be >= 0, got {tail}")
        t0 = float(start_time)
        if not (np.isfinite(t0) and 0.0 <= t0 <= tau):
            raise ValueError(f"start_time must be within [0, duration = {tau}], got {start_time}")
        y0 = as_vector(start, self.start, "start")
        g = as_vector(goal, self.goal, "goal")
        v0 = as_vector(start_velocity, self.start_velocity * (self.duration / tau), "start_velocity")
        end = tau + tail - t0
        n = int(math.floor(end / dt + 1e-9)) + 1
        if n > 50_000_000:
            raise ValueError(f"rollout of {n} samples refused: dt = {dt} is too small for {end} s")
        t = np.arange(n, dtype=np.float64) * dt
        scale = self.forcing_scale(as_vector(scale_start, y0, "scale_start"), g)
        x = np.exp(-self.alpha_x * (t0 + t) / tau)
        f = self.forcing(x, scale)
        e, z = _lti.simulate(self.alpha_z, self.beta_z, dt / tau, y0 - g, tau * v0, f)
        if end - t[-1] > 1e-9 * max(end, 1.0):  # a last, shorter sample ends exactly at ``end``
            x_end = math.exp(-self.alpha_x * (t0 + end) / tau)
            f_end = self.forcing([x_end], scale)[0]
            e_end, z_end = _lti.step_state(self.alpha_z, self.beta_z, (end - t[-1]) / tau, e[-1], z[-1], f[-1], f_end)
            t = np.append(t, end)
            e = np.vstack((e, e_end))
            z = np.vstack((z, z_end))
            f = np.vstack((f, f_end))
        y = e + g
        yd = z / tau
        ydd = (self.alpha_z * (-self.beta_z * e - z) + f) / tau**2
        return Trajectory(t, y, yd, ydd)

    def reset(
        self,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        start_velocity: ArrayLike | None = None,
        duration: float | None = None,
        phase_stop_gain: float = 0.0,
    ) -> None:
        """Prepare :meth:`step`: state at the start, phase 1, time 0.

        ``phase_stop_gain`` (``alpha_err``) slows the phase when the arm lags behind:
        ``tau dx/dt = -alpha_x x / (1 + alpha_err |y_actual - y|)`` (Ijspeert et al. 2013).
        """
        self.run_goal = as_vector(goal, self.goal, "goal")
        self.run_start = as_vector(start, self.start, "start")
        self.run_duration = positive(self.duration if duration is None else duration, "duration")
        self.phase_stop_gain = float(phase_stop_gain)
        if not np.isfinite(self.phase_stop_gain) or self.phase_stop_gain < 0:
            raise ValueError(f"phase_stop_gain must be >= 0, got {phase_stop_gain}")
        self._scale = self.forcing_scale(self.run_start, self.run_goal)
        self.y = self.run_start.copy()
        self.yd = as_vector(start_velocity, self.start_velocity * (self.duration / self.run_duration), "start_velocity")
        self.ydd = np.zeros(self.n_dims)
        self.phase = 1.0
        self.time = 0.0

    def set_goal(self, goal: ArrayLike) -> None:
        """Move the goal while running (the forcing scale stays that of :meth:`reset`)."""
        self.run_goal = as_vector(goal, self.run_goal, "goal")

    def step(self, dt: float, actual: ArrayLike | None = None) -> tuple[NDArray, NDArray, NDArray]:
        """Advance one tick of ``dt`` seconds; returns ``(y, yd, ydd)``.

        ``actual`` is the measured position, used for phase stopping when ``phase_stop_gain``
        was set in :meth:`reset`. Repeated steps equal :meth:`rollout` to rounding.
        """
        lag = 0.0
        if actual is not None and self.phase_stop_gain > 0.0:
            lag = float(np.linalg.norm(as_vector(actual, self.y, "actual") - self.y))
        return self.advance(dt, lag)

    def advance(self, dt: float, lag: float = 0.0) -> tuple[NDArray, NDArray, NDArray]:
        """:meth:`step` with the tracking error ``lag`` given (e.g. one lag for several DMPs)."""
        dt = positive(dt, "dt")
        tau = self.run_duration
        slow = 1.0 + self.phase_stop_gain * float(lag)
        x0 = self.phase
        x1 = x0 * math.exp(-self.alpha_x * dt / (tau * slow))
        f = self.forcing(np.array([x0, x1]), self._scale)
        g = self.run_goal
        e, z = _lti.step_state(self.alpha_z, self.beta_z, dt / tau, self.y - g, tau * self.yd, f[0], f[1])
        self.y = e + g
        self.yd = z / tau
        self.ydd = (self.alpha_z * (-self.beta_z * e - z) + f[1]) / tau**2
        self.phase = x1
        self.time += dt
        return self.y.copy(), self.yd.copy(), self.ydd.copy()

    # ------------------------------------------------------------------ saving
    def to_arrays(self) -> tuple[dict, dict[str, NDArray]]:
        """``(parameters, arrays)``: everything needed to rebuild this primitive exactly."""
        params = {
            "duration": self.duration,
            "dt": self.dt,
            "alpha_z": self.alpha_z,
            "beta_z": self.beta_z,
            "alpha_x": self.alpha_x,
            "scale_forcing": self.scale_forcing,
        }
        if self.width_scale != 1.0:  # written only when set: files of the default width stay as they were
            params["width_scale"] = self.width_scale
        arrays = {
            "weights": self.weights,
            "start": self.start,
            "goal": self.goal,
            "start_velocity": self.start_velocity,
            "amplitude": self.amplitude,
            "amplitude_floor": self.amplitude_floor,
        }
        return params, arrays

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict[str, NDArray]) -> DMP:
        return cls(
            arrays["weights"],
            arrays["start"],
            arrays["goal"],
            params["duration"],
            start_velocity=arrays["start_velocity"],
            dt=params["dt"],
            alpha_z=params["alpha_z"],
            beta_z=params["beta_z"],
            alpha_x=params["alpha_x"],
            scale_forcing=params["scale_forcing"],
            amplitude=arrays["amplitude"],
            amplitude_floor=arrays["amplitude_floor"],
            width_scale=params.get("width_scale", 1.0),
        )


    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_basis={self.n_basis}, n_dims={self.n_dims}, duration={self.duration:g})"


def _ends_at_rest(t: NDArray, Y: NDArray, goal: NDArray) -> bool:
    """Whether the demonstration has settled: over its last 5 % it moves less than 0.25 % of
    its range in every dimension (a minimum-jerk reach moves 0.1 %)."""
    k = int(np.searchsorted(t, t[-1] - 0.05 * (t[-1] - t[0])))
    before = Y[max(0, k - 2) : k + 3].mean(axis=0)
    size = np.ptp(Y[:: max(1, len(Y) // 2000)], axis=0)
    return bool(np.all(np.abs(goal - before) <= 0.0025 * size + 1e-12))


def _interpolation_weights(u: NDArray, n_grid: int) -> tuple[NDArray, NDArray]:
    """Linear interpolation from a uniform grid on [0, 1] to ``u``: left indices and weights."""
    pos = np.clip(u, 0.0, 1.0) * (n_grid - 1)
    index = np.minimum(pos.astype(np.int64), n_grid - 2)
    return index, pos - index


def smooth_derivatives(t: NDArray, Y: NDArray, window: float | None = None) -> tuple[NDArray, NDArray, NDArray]:
    """Positions, velocities and accelerations by Savitzky-Golay filtering (cubic, ``interp`` ends).

    The ends are fitted by the same local polynomial instead of one-sided raw differences,
    so noise there does not become huge accelerations. Non-uniform data are first resampled
    uniformly (cubic spline, same number of samples).
    """
    n = len(t)
    duration = t[-1] - t[0]
    steps = np.diff(t)
    if np.ptp(steps) > 1e-9 * steps.mean():
        from scipy.interpolate import CubicSpline

        uniform_t = np.linspace(t[0], t[-1], n)
        Y = CubicSpline(t, Y, axis=0)(uniform_t)
    h = duration / (n - 1)
    window = 0.02 * duration if window is None else positive(window, "smoothing_window")
    length = int(round(window / h)) | 1
    length = min(max(length, 5), n if n % 2 else n - 1)
    order = min(3, length - 1)
    import scipy.signal  # here: learning only (rollouts use the filter kernel of _lti)

    y = scipy.signal.savgol_filter(Y, length, order, deriv=0, axis=0, mode="interp")
    yd = scipy.signal.savgol_filter(Y, length, order, deriv=1, delta=h, axis=0, mode="interp")
    ydd = scipy.signal.savgol_filter(Y, length, order, deriv=2, delta=h, axis=0, mode="interp")
    return y, yd, ydd
