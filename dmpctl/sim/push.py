"""A person bumping an object: a push through forces, as :mod:`dmpctl.sim.teacher` drags a hand.

``Push(body, shift, yaw, start)`` moves a free body by ``shift`` (m, world x and y) and turns it by
``yaw`` (rad, about world z) from simulated time ``start``: a spring-damper wrench on the body
(``qfrc_applied`` through ``mj_applyFT``, never its joint state) toward a target that moves from
the body's pose at ``start`` to the shifted pose on a minimum-jerk profile over ``duration``,
held for ``hold`` more seconds, then let go. Friction, contacts and whatever rests on the body
act as they would on a real bump, so the body ends near, not exactly at, the shifted pose
(:attr:`Push.moved` says where it went). Call :meth:`Push.apply` after every tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from dmpctl.maths.rotations import canonical, quat_conjugate, quat_log, quat_multiply
from dmpctl.sim.robot import minimum_jerk
from dmpctl.sim.simulation import Simulation


@dataclass
class Push:
    body: str
    shift: np.ndarray  # (2,) m, world x and y
    yaw: float  # rad, about world z
    start: float  # simulated s
    duration: float = 0.4
    hold: float = 0.3
    stiffness: float = 4000.0  # N/m of the person's hand on the body
    rotational_stiffness: float = 10.0  # N·m/rad
    max_force: float = 150.0  # N
    max_torque: float = 5.0  # N·m
    _from: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    began: float | None = None  # simulated s it began (``start``, or the first tick after it)
    _applied: np.ndarray | None = field(default=None, repr=False)
    done: bool = False
    moved: tuple[float, float, float] | None = None  # (dx, dy, yaw) the body went, once done

    def apply(self, sim: Simulation) -> None:
        """This tick's push (from ``start`` until it lets go)."""
        m, d = sim.model, sim.data
        if self.done or sim.time < self.start:
            return
        b = m.body(self.body).id
        if self._applied is None:
            self._applied = np.zeros(m.nv)
            self._from = (d.xpos[b].copy(), d.xquat[b].copy())
            self.began = sim.time
        assert self._from is not None and self.began is not None  # set at the first tick above
        p0, q0 = self._from
        elapsed = sim.time - self.began
        d.qfrc_applied -= self._applied  # this push's share of last tick
        self._applied[:] = 0.0
        if elapsed > self.duration + self.hold:
            self.done = True
            yaw = 2.0 * math.atan2(*_turn_about_z(quat_multiply(d.xquat[b], quat_conjugate(q0)))[::-1])
            self.moved = (float(d.xpos[b, 0] - p0[0]), float(d.xpos[b, 1] - p0[1]), float(yaw))
            return
        s, ds = minimum_jerk(min(elapsed / self.duration, 1.0))
        target = p0 + s * np.array([self.shift[0], self.shift[1], 0.0])
        target_velocity = ds / self.duration * np.array([self.shift[0], self.shift[1], 0.0]) * (elapsed < self.duration)
        half = 0.5 * s * self.yaw
        q_target = quat_multiply(np.array([math.cos(half), 0.0, 0.0, math.sin(half)]), q0)
        velocity = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, b, velocity, 0)  # [angular, linear], world
        mass = float(m.body_subtreemass[b])
        force = self.stiffness * (target - d.xpos[b]) + 2.0 * math.sqrt(self.stiffness * mass) * (target_velocity - velocity[3:])
        force[2] = 0.0  # a push along the table: its weight and the table do the rest
        force *= min(1.0, self.max_force / max(float(np.linalg.norm(force)), 1e-12))
        error = quat_log(canonical(quat_multiply(q_target, quat_conjugate(d.xquat[b]))))
        inertia_z = float(m.body_inertia[b].max()) + mass * float(np.sum((d.xipos[b, :2] - d.xpos[b, :2]) ** 2))
        torque_z = self.rotational_stiffness * error[2] - 2.0 * math.sqrt(self.rotational_stiffness * inertia_z) * velocity[2]
        torque = np.array([0.0, 0.0, float(np.clip(torque_z, -self.max_torque, self.max_torque))])
        mujoco.mj_applyFT(m, d, force, torque, d.xipos[b].copy(), b, self._applied)
        d.qfrc_applied += self._applied


def _turn_about_z(q: np.ndarray) -> np.ndarray:
    """(w, z) of a rotation's part about world z (its twist), for its yaw."""
    return np.array([q[0], q[3]])
