"""The paper's per-arm primitive: position, orientation and finger joints in one object.

Layout of a sample (7 + k values): ``x, y, z, qw, qx, qy, qz, joint_1 .. joint_k`` (the paper:
k = 15 finger joints, 22 values). Velocities have 6 + k values: linear velocity, world-frame
angular velocity, joint rates. Position and joints share one :class:`DMP`; the orientation is
a :class:`QuaternionDMP`; both share the duration and the phase.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmpctl.dmp._checks import as_demo
from dmpctl.dmp.discrete import DMP
from dmpctl.dmp.io import Storable
from dmpctl.dmp.quaternion import QuaternionDMP
from dmpctl.maths.rotations import quat_angle


class PoseTrajectory(NamedTuple):
    """Times (n,), samples (n, 7 + k), velocities (n, 6 + k), accelerations (n, 6 + k)."""

    t: NDArray[np.float64]
    y: NDArray[np.float64]
    yd: NDArray[np.float64]
    ydd: NDArray[np.float64]


def _split(value: ArrayLike | None, n_extra: int, name: str) -> tuple[NDArray | None, NDArray | None]:
    if value is None:
        return None, None
    v = np.asarray(value, dtype=float)
    if v.shape != (7 + n_extra,):
        raise ValueError(f"{name} must have shape ({7 + n_extra},) (x, y, z, qw, qx, qy, qz, joints), got {v.shape}")
    return np.concatenate((v[:3], v[7:])), v[3:7]


def _split_velocity(value: ArrayLike | None, n_extra: int) -> tuple[NDArray | None, NDArray | None]:
    if value is None:
        return None, None
    v = np.asarray(value, dtype=float)
    if v.shape != (6 + n_extra,):
        raise ValueError(f"start_velocity must have shape ({6 + n_extra},) (v, omega, joint rates), got {v.shape}")
    return np.concatenate((v[:3], v[6:])), v[3:6]


class PoseDMP(Storable):
    """Position (+ joints) DMP and orientation DMP learned and run together."""

    kind = "PoseDMP"

    def __init__(self, position: DMP, orientation: QuaternionDMP) -> None:
        if position.n_dims < 3:
            raise ValueError(f"the position DMP needs at least 3 dimensions, got {position.n_dims}")
        if abs(position.duration - orientation.duration) > 1e-12 * position.duration:
            raise ValueError("position and orientation primitives must have the same duration")
        self.position = position
        self.orientation = orientation

    @property
    def n_extra(self) -> int:
        """Number of joint values after the pose (15 for a DLR-HIT II hand)."""
        return self.position.n_dims - 3

    @property
    def duration(self) -> float:
        return self.position.duration

    @property
    def dt(self) -> float:
        return self.position.dt

    @property
    def start(self) -> NDArray:
        p = self.position.start
        return np.concatenate((p[:3], self.orientation.start, p[3:]))

    @property
    def goal(self) -> NDArray:
        p = self.position.goal
        return np.concatenate((p[:3], self.orientation.goal, p[3:]))

    @classmethod
    def fit(cls, t: ArrayLike, Y: ArrayLike, n_basis: int = 50, *, orientation_mode: str = "so3", **options) -> PoseDMP:
        """Learn from one demonstration ``Y`` (n, 7 + k); ``options`` go to both fits."""
        return cls.fit_many([(t, Y)], n_basis, orientation_mode=orientation_mode, **options)

    @classmethod
    def fit_many(cls, demos, n_basis: int = 50, *, orientation_mode: str = "so3", **options) -> PoseDMP:
        """Learn from several demonstrations ``[(t, Y), ...]`` of the same step."""
        checked = []
        for j, (t, Y) in enumerate(demos):
            t, Y = as_demo(t, Y, 1, "Y" if len(demos) == 1 else f"demonstration {j}")
            if Y.shape[1] < 7:
                raise ValueError(f"a pose sample needs at least 7 values (x, y, z, qw, qx, qy, qz), got shape {Y.shape}")
            checked.append((t, Y))
        position = DMP.fit_many([(t, np.concatenate((Y[:, :3], Y[:, 7:]), axis=1)) for t, Y in checked], n_basis, **options)
        quat_options = {k: v for k, v in options.items() if k not in ("scale_forcing", "goal")}
        orientation = QuaternionDMP.fit_many([(t, Y[:, 3:7]) for t, Y in checked], n_basis, mode=orientation_mode, **quat_options)
        return cls(position, orientation)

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
    ) -> PoseTrajectory:
        """The whole motion in the sample layout; defaults are the demonstration's. ``start_time``
        and ``scale_start`` (a sample): a motion continued from that time into it with, possibly,
        a new goal (:meth:`DMP.rollout <dmpctl.dmp.DMP.rollout>`)."""
        p0, q0 = _split(start, self.n_extra, "start")
        pg, qg = _split(goal, self.n_extra, "goal")
        pv, qv = _split_velocity(start_velocity, self.n_extra)
        ps, qs = _split(scale_start, self.n_extra, "scale_start")
        a = self.position.rollout(dt=dt, duration=duration, start=p0, goal=pg, start_velocity=pv, tail=tail,
                                  start_time=start_time, scale_start=ps)
        b = self.orientation.rollout(dt=dt, duration=duration, start=q0, goal=qg, start_velocity=qv, tail=tail,
                                     start_time=start_time, scale_start=qs)
        y = np.concatenate((a.y[:, :3], b.q, a.y[:, 3:]), axis=1)
        yd = np.concatenate((a.yd[:, :3], b.omega, a.yd[:, 3:]), axis=1)
        ydd = np.concatenate((a.ydd[:, :3], b.omega_dot, a.ydd[:, 3:]), axis=1)
        return PoseTrajectory(a.t, y, yd, ydd)

    def reset(
        self,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        start_velocity: ArrayLike | None = None,
        duration: float | None = None,
        phase_stop_gain: float = 0.0,
    ) -> None:
        """Prepare :meth:`step` for both parts (phase stopping: each part on its own lag)."""
        p0, q0 = _split(start, self.n_extra, "start")
        pg, qg = _split(goal, self.n_extra, "goal")
        pv, qv = _split_velocity(start_velocity, self.n_extra)
        self.position.reset(start=p0, goal=pg, start_velocity=pv, duration=duration, phase_stop_gain=phase_stop_gain)
        self.orientation.reset(start=q0, goal=qg, start_velocity=qv, duration=duration, phase_stop_gain=phase_stop_gain)

    def step(self, dt: float, actual: ArrayLike | None = None) -> tuple[NDArray, NDArray]:
        """Advance one tick; returns the sample (7 + k) and its velocity (6 + k).

        With phase stopping, one lag (the norm of the position and joint errors and the
        rotation angle) slows both parts alike, so they stay on one phase.
        """
        lag = 0.0
        if actual is not None and self.position.phase_stop_gain > 0.0:
            pa, qa = _split(actual, self.n_extra, "actual")
            assert pa is not None and qa is not None  # actual is not None
            angle = float(quat_angle(qa, self.orientation.q))
            lag = float(np.hypot(np.linalg.norm(pa - self.position.y), angle))
        p, pd, _ = self.position.advance(dt, lag)
        q, omega = self.orientation.advance(dt, lag)
        return np.concatenate((p[:3], q, p[3:])), np.concatenate((pd[:3], omega, pd[3:]))

    def to_arrays(self) -> tuple[dict, dict[str, NDArray]]:
        pp, pa = self.position.to_arrays()
        op, oa = self.orientation.to_arrays()
        arrays = {**{f"position.{k}": v for k, v in pa.items()}, **{f"orientation.{k}": v for k, v in oa.items()}}
        return {"position": pp, "orientation": op}, arrays

    @classmethod
    def from_arrays(cls, params: dict, arrays: dict[str, NDArray]) -> PoseDMP:
        def part(prefix):
            return {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}

        return cls(
            DMP.from_arrays(params["position"], part("position.")),
            QuaternionDMP.from_arrays(params["orientation"], part("orientation.")),
        )


    def __repr__(self) -> str:
        return f"PoseDMP(n_extra={self.n_extra}, n_basis={self.position.n_basis}, duration={self.duration:g})"
