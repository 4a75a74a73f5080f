"""Orientation DMPs on unit quaternions (w, x, y, z), two modes.

``so3`` (default): the DMP runs on the goal-relative rotation vector ``e = 2 log(q * g^-1)``,
the error term of Ude et al. (2014). Written in ``e`` the transformation system is the same
linear system as for positions (the formulation of Koutras & Doulgeri 2020), so it is
integrated exactly and loop-free, converges to ``e = 0`` (that is, ``q = g``), stays on the
unit sphere by construction (``q = exp(e / 2) * g``) and is blind to the sign of the demo's
quaternions. Angular velocity: ``omega = J_l(e) de/dt`` (left Jacobian of SO(3)).

``components``: the paper's scheme, four independent DMPs on the quaternion's components of a
sign-continuous demonstration, renormalized after integration.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmpctl.dmp._checks import as_demo, positive
from dmpctl.dmp.discrete import DEFAULT_MAX_JUMP_SPEED, DMP
from dmpctl.dmp.io import Storable
from dmpctl.maths.rotations import (
    canonical,
    left_jacobian,
    left_jacobian_inverse,
    make_sign_continuous,
    quat_angle,
    quat_conjugate,
    quat_exp,
    quat_log,
    quat_multiply,
    quat_normalize,
)

MODES = ("so3", "components")


class QuaternionTrajectory(NamedTuple):
    """Times (n,), unit quaternions (n, 4) (w, x, y, z), world-frame angular velocity and acceleration (n, 3)."""

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    omega: NDArray[np.float64]
    omega_dot: NDArray[np.float64]


def _unit_quaternion(value: ArrayLike | None, default: NDArray, name: str) -> NDArray:
    if value is None:
        return default.copy()
    q = np.array(value, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be a finite quaternion (w, x, y, z), got {value!r}")
    norm = np.linalg.norm(q)
    if abs(norm - 1.0) > 1e-3:
        raise ValueError(f"{name} must be a unit quaternion (w, x, y, z), its norm is {norm:.6g}")
    return q if abs(norm - 1.0) < 1e-15 else q / norm  # (kept as is when already unit: bit-exact reloads)


def _as_quaternions(Q: NDArray, what: str) -> NDArray:
    norms = np.linalg.norm(Q, axis=1)
    bad = np.abs(norms - 1.0) > 0.1
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"{what} sample {k} is not a unit quaternion (norm {norms[k]:.4g}); expected (w, x, y, z)")
    return Q / norms[:, None]


class QuaternionDMP(Storable):
    """An orientation primitive; see the module docstring for the two modes."""

    kind = "QuaternionDMP"

    def __init__(self, inner: DMP, mode: str, start: ArrayLike, goal: ArrayLike) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        expected = 3 if mode == "so3" else 4
        if inner.n_dims != expected:
            raise ValueError(f"a {mode} QuaternionDMP needs a {expected}-dimensional inner DMP, got {inner.n_dims}")
        self.inner = inner
        self.mode = mode
        self.start = _unit_quaternion(start, np.array([1.0, 0, 0, 0]), "start")
        self.goal = _unit_quaternion(goal, np.array([1.0, 0, 0, 0]), "goal")
        self.reset()

    @property
    def duration(self) -> float:
        return self.inner.duration

    @property
    def dt(self) -> float:
        return self.inner.dt

    @property
    def n_basis(self) -> int:
        return self.inner.n_basis

    # ------------------------------------------------------------------ learning
    @classmethod
    def fit(cls, t: ArrayLike, Q: ArrayLike, n_basis: int = 50, *, mode: str = "so3", **options) -> QuaternionDMP:
        """Learn from one demonstration: times ``t`` (n,), quaternions ``Q`` (n, 4) as (w, x, y, z).

        The signs of the samples do not matter (q and -q are one rotation). ``options`` go to
        :meth:`DMP.fit` (``method``, ``alpha_z``, ``regularization``, ``allow_jumps``,
        ``max_jump_speed`` in rad/s for ``so3``, ...).
        """
        return cls.fit_many([(t, Q)], n_basis, mode=mode, **options)

    @classmethod
    def fit_many(cls, demos, n_basis: int = 50, *, mode: str = "so3", **options) -> QuaternionDMP:
        """Learn one orientation primitive from several demonstrations ``[(t, Q), ...]``."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        for name in ("goal", "scale_forcing"):
            if name in options:
                raise ValueError(f"QuaternionDMP.fit takes no {name!r} option (pass the goal to rollout)")
        options.setdefault("max_jump_speed", DEFAULT_MAX_JUMP_SPEED)
        checked = []
        for j, (t, Q) in enumerate(demos):
            what = "Q" if len(demos) == 1 else f"demonstration {j}"
            t, Q = as_demo(t, Q, 1, what)
            if Q.shape[1] != 4:
                raise ValueError(f"{what} must have shape (n, 4) (w, x, y, z), got {Q.shape}")
            checked.append((t, _as_quaternions(Q, what)))
        if mode == "components":
            # One common hemisphere: every demo continuous from its start, starts aligned to demo 0.
            reference = canonical(checked[0][1][0])
            series = []
            for t, Q in checked:
                Qc = make_sign_continuous(Q, "start")
                if np.dot(Qc[0], reference) < 0:
                    Qc = -Qc
                series.append((t, Qc))
            inner = DMP.fit_many(series, n_basis, **options)
            return cls(inner, mode, quat_normalize(inner.start), quat_normalize(inner.goal))
        goals = [_goal_estimate(t, Q) for t, Q in checked]
        # Each demonstration relative to its own goal (all inner goals are 0); the default goal
        # is the mean: the average rotation vector of the goals about the first one.
        series = [(t, _relative_rotvecs(Q, g)) for (t, Q), g in zip(checked, goals)]
        inner = DMP.fit_many(series, n_basis, goal=np.zeros(3), **options)
        offsets = np.array([quat_log(canonical(quat_multiply(g, quat_conjugate(goals[0])))) for g in goals])
        goal = quat_normalize(quat_multiply(quat_exp(offsets.mean(axis=0)), goals[0]))
        start = quat_multiply(quat_exp(inner.start), goal)
        return cls(inner, mode, start, goal)

    # ------------------------------------------------------------------ execution
    def _initial(self, start, goal, start_velocity, duration):
        """Inner-DMP start, goal and start velocity for a run, plus the goal quaternion."""
        tau = positive(self.duration if duration is None else duration, "duration")
        q0 = _unit_quaternion(start, self.start, "start")
        g = _unit_quaternion(goal, self.goal, "goal")
        if start_velocity is None:
            omega0 = self._demo_start_omega() * (self.duration / tau)
        else:
            omega0 = np.array(start_velocity, dtype=float)
            if omega0.shape != (3,) or not np.all(np.isfinite(omega0)):
                raise ValueError(f"start_velocity must be a finite angular velocity (3,), got {start_velocity!r}")
        if self.mode == "so3":
            if start is None and goal is None:
                e0 = self.inner.start.copy()  # the demo's own, possibly beyond pi
            else:
                e0 = quat_log(canonical(quat_multiply(q0, quat_conjugate(g))))
            ed0 = left_jacobian_inverse(e0) @ omega0
            return e0, np.zeros(3), ed0, g
        # components: pick the signs the demonstration used
        if np.dot(q0, self.inner.start) < 0:
            q0 = -q0
        if np.dot(g, self.inner.goal) < 0:
            g = -g
        qd0 = 0.5 * quat_multiply(np.concatenate(([0.0], omega0)), q0)
        return q0, g, qd0, g

    def _demo_start_omega(self) -> NDArray:
        if self.mode == "so3":
            return left_jacobian(self.inner.start) @ self.inner.start_velocity
        q = quat_normalize(self.inner.start)
        return 2.0 * quat_multiply(self.inner.start_velocity, quat_conjugate(q))[1:]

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
    ) -> QuaternionTrajectory:
        """The whole orientation path; ``start``/``goal`` are unit quaternions, ``start_velocity``
        a world-frame angular velocity (rad/s). Defaults are the demonstration's. ``start_time``
        and ``scale_start`` (a quaternion): a motion continued from that time into it, as
        :meth:`DMP.rollout <dmpctl.dmp.DMP.rollout>` explains."""
        y0, g_inner, yd0, g = self._initial(start, goal, start_velocity, duration)
        inner_scale = None if scale_start is None else self._initial(scale_start, g, None, duration)[0]
        traj = self.inner.rollout(dt=dt, duration=duration, start=y0, goal=g_inner, start_velocity=yd0, tail=tail,
                                  start_time=start_time, scale_start=inner_scale)
        if self.mode == "so3":
            q = quat_multiply(quat_exp(traj.y), g)
            omega = np.einsum("nij,nj->ni", left_jacobian(traj.y), traj.yd)
        else:
            q, omega = _normalized_components(traj.y, traj.yd)
        omega_dot = np.gradient(omega, traj.t, axis=0) if len(traj.t) > 1 else np.zeros_like(omega)
        return QuaternionTrajectory(traj.t, q, omega, omega_dot)

    def reset(
        self,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        start_velocity: ArrayLike | None = None,
        duration: float | None = None,
        phase_stop_gain: float = 0.0,
    ) -> None:
        """Prepare :meth:`step` (phase stopping uses the rotation angle of the lag, rad)."""
        y0, g_inner, yd0, g = self._initial(start, goal, start_velocity, duration)
        self.run_goal = g
        self.inner.reset(start=y0, goal=g_inner, start_velocity=yd0, duration=duration, phase_stop_gain=phase_stop_gain)
        self.q, self.omega = self._current()

    def _current(self) -> tuple[NDArray, NDArray]:
        if self.mode == "so3":
            return quat_multiply(quat_exp(self.inner.y), self.run_goal), left_jacobian(self.inner.y) @ self.inner.yd
        q, omega = _normalized_components(self.inner.y[None], self.inner.yd[None])
        return q[0], omega[0]

    def _to_inner(self, q: NDArray) -> NDArray:
        if self.mode == "so3":
            return quat_log(canonical(quat_multiply(q, quat_conjugate(self.run_goal))))
        return q if np.dot(q, self.inner.y) >= 0 else -q

    def set_goal(self, goal: ArrayLike) -> None:
        """Move the goal while running; the current orientation and angular velocity are kept."""
        g = _unit_quaternion(goal, self.run_goal, "goal")
        if self.mode == "so3":
            self.run_goal = g
            e = self._to_inner(self.q)
            self.inner.y = e
            self.inner.yd = left_jacobian_inverse(e) @ self.omega
            return
        if np.dot(g, self.inner.run_goal) < 0:
            g = -g
        self.run_goal = g
        self.inner.set_goal(g)

    def step(self, dt: float, actual: ArrayLike | None = None) -> tuple[NDArray, NDArray]:
        """Advance one tick; returns ``(q, omega)``. ``actual`` (a quaternion) drives phase
        stopping, its lag being the rotation angle to the commanded orientation (rad)."""
        lag = 0.0
        if actual is not None and self.inner.phase_stop_gain > 0.0:
            lag = float(quat_angle(_unit_quaternion(actual, self.q, "actual"), self.q))
        return self.advance(dt, lag)

    def advance(self, dt: float, lag: float = 0.0) -> tuple[NDArray, NDArray]:
        """:meth:`step` with the tracking error ``lag`` given."""
        self.inner.advance(dt, lag)
        self.q, self.omega = self._current()
        return self.q.copy(), self.omega.copy()

    # ------------------------------------------------------------------ saving
    def to_arrays(self) -> tuple[dict, dict[str, NDArray]]:
        params, arrays = self.inner.to_arrays()
        params = {"mode": self.mode, "inner": params}
        arrays = {**{f"inner.{k}": v for k, v in arrays.items()}, "q_start": self.start, "q_goal": self.goal}
        return params, arrays

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict[str, NDArray]) -> QuaternionDMP:
        inner = DMP.from_arrays(params["inner"], {k[6:]: v for k, v in arrays.items() if k.startswith("inner.")})
        return cls(inner, params["mode"], arrays["q_start"], arrays["q_goal"])


    def __repr__(self) -> str:
        return f"QuaternionDMP(mode={self.mode!r}, n_basis={self.n_basis}, duration={self.duration:g})"


def _goal_estimate(t: NDArray, Q: NDArray) -> NDArray:
    """Goal orientation from a local fit over the end (noise on the last sample is averaged)."""
    from dmpctl.dmp._checks import end_estimates

    last = Q[-1]
    window = slice(max(0, len(Q) - max(5, len(Q) // 50)), len(Q))
    rel = quat_log(canonical(quat_multiply(Q[window], quat_conjugate(last))))
    _, _, end, _ = end_estimates(t[window], rel)
    return quat_normalize(quat_multiply(quat_exp(end), last))


def _relative_rotvecs(Q: NDArray, goal: NDArray) -> NDArray:
    """``2 log(q_k * g^-1)``, continuous along the demo and zero-based at the goal end.

    The relative quaternions are made sign-continuous from the end (``w >= 0`` there), so a
    path that turns more than pi away from the goal keeps continuous rotation vectors.
    """
    rel = make_sign_continuous(quat_multiply(Q, quat_conjugate(goal)), anchor="end")
    return quat_log(rel)


def _normalized_components(y: NDArray, yd: NDArray) -> tuple[NDArray, NDArray]:
    """Unit quaternions and angular velocity from integrated (unnormalized) components."""
    norm = np.linalg.norm(y, axis=1, keepdims=True)
    if np.any(norm < 1e-9):
        raise ValueError("the component DMP passed through the zero quaternion; use mode='so3'")
    q = y / norm
    qd = (yd - q * np.sum(q * yd, axis=1, keepdims=True)) / norm
    omega = 2.0 * quat_multiply(qd, quat_conjugate(q))[:, 1:]
    return q, omega
