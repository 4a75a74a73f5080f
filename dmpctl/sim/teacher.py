"""A virtual teacher: drags a gravity-compensated arm along waypoints through forces only.

Kinesthetic teaching (paper, section 5.3) means a person pulls the compliant arm by the hand. The
scripted stand-in does the same: a spring-damper between the hand's tool centre point (TCP) and
a *reference* that moves along the waypoints with minimum-jerk timing,

    F = K (p_ref − p) + D (v_ref − v),    τ = K_r e_rot(q_ref, q) + D_r (ω_ref − ω),

applied as a wrench on the hand body at the TCP through ``data.qfrc_applied`` (``mj_applyFT``),
recomputed every tick. It never writes joint positions or velocities, and not ``xfrc_applied``
(the interactive viewer overwrites that one at every sync). The hand is opened and closed by
finger commands (``SetFingers``), as a person at the viewer does with a key.

A person is not a trajectory generator, so the reference carries human variability from a
seeded RNG: every segment's duration and dwell changes by up to ``timing_jitter``, the hand
drifts slowly by a few millimetres and trembles at 8-10 Hz by about half a millimetre.

Knows MuJoCo and the simulation's public API, nothing of task files: waypoints are world poses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from dmpctl.maths.rotations import canonical, quat_conjugate, quat_log, quat_multiply, quat_slerp
from dmpctl.sim.commands import CONTROL_PERIOD, SetFingers
from dmpctl.sim.simulation import Simulation, minimum_jerk


@dataclass(frozen=True)
class TeachWaypoint:
    """A world pose the teacher drags the TCP to in ``duration`` s, then holds for ``dwell`` s.

    ``quaternion`` None keeps the previous orientation; ``fingers`` (15 joint targets) None keeps
    the hand as it is, otherwise the hand closes (or opens) to it during the move.
    """

    position: np.ndarray
    quaternion: np.ndarray | None = None
    fingers: np.ndarray | None = None
    duration: float = 1.0
    dwell: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.asarray(self.position, float).reshape(3))
        if self.quaternion is not None:
            q = np.asarray(self.quaternion, float).reshape(4)
            object.__setattr__(self, "quaternion", q / np.linalg.norm(q))
        if self.fingers is not None:
            object.__setattr__(self, "fingers", np.asarray(self.fingers, float).reshape(15))
        if not self.duration > 0 or self.dwell < 0:
            raise ValueError(f"a waypoint needs a positive duration and a non-negative dwell, got {self.duration}, {self.dwell}")


@dataclass(frozen=True)
class HumanVariability:
    """How human the teacher is: timing, drift and tremor, all from one seeded RNG."""

    seed: int = 0
    timing_jitter: float = 0.12  # relative, uniform in ±jitter for each duration and dwell
    drift: float = 0.003  # m, amplitude of the slow wander of the hand (0.05-0.3 Hz)
    tremor: float = 0.0005  # m, amplitude of the physiological tremor
    tremor_hz: tuple[float, float] = (8.0, 10.0)


@dataclass(frozen=True)
class DragGains:
    """The person's arm as a spring-damper on the robot's hand (translational and rotational)."""

    stiffness: float = 600.0  # N/m
    damping: float = 40.0  # N·s/m
    rotational_stiffness: float = 30.0  # N·m/rad
    rotational_damping: float = 1.5  # N·m·s/rad
    max_force: float = 60.0  # N: a person pulls no harder (also bounds a stuck arm's wind-up)
    max_torque: float = 6.0  # N·m


@dataclass(frozen=True)
class HandCommand:
    """At ``tick`` (from the start of the demonstration) move the fingers to ``fingers`` in ``duration`` s."""

    tick: int
    fingers: np.ndarray
    duration: float


@dataclass(frozen=True)
class TeacherPlan:
    """The reference the teacher's hand follows, sampled at 1 kHz, and its finger commands."""

    position: np.ndarray  # (n, 3) world, m
    quaternion: np.ndarray  # (n, 4) world, wxyz
    velocity: np.ndarray  # (n, 6) linear then angular, world-aligned
    hand_commands: tuple[HandCommand, ...] = ()
    durations: tuple[tuple[float, float], ...] = ()  # (duration, dwell) per waypoint after jitter

    def __len__(self) -> int:
        return len(self.position)

    @property
    def duration(self) -> float:
        return (len(self) - 1) * CONTROL_PERIOD


def plan_demonstration(
    start_position: np.ndarray,
    start_quaternion: np.ndarray,
    waypoints: list[TeachWaypoint],
    variability: HumanVariability = HumanVariability(),
    total_range: tuple[float, float] | None = None,
) -> TeacherPlan:
    """The teacher's reference from the TCP's start pose through the waypoints, with human jitter.

    Minimum-jerk segments (position and slerped orientation) with jittered durations and
    dwells, plus a slow drift and a tremor that both start at zero (the reference starts exactly
    at the TCP, so the first tick pulls with no force). ``total_range`` (s): if the jitter made
    the whole demonstration shorter or longer, all its times are scaled back into the range.
    Vectorized over samples.
    """
    if not waypoints:
        raise ValueError("a demonstration needs at least one waypoint")
    rng = np.random.default_rng(variability.seed)
    jitter = variability.timing_jitter
    scale = 1.0 + rng.uniform(-jitter, jitter, (len(waypoints), 2))
    timing = [(w.duration * s[0], w.dwell * s[1]) for w, s in zip(waypoints, scale)]
    if total_range is not None:
        total = sum(a + b for a, b in timing)
        factor = min(max(total, total_range[0]), total_range[1]) / total
        timing = [(a * factor, b * factor) for a, b in timing]
    positions, quaternions, hand_commands = [], [], []
    p0 = np.asarray(start_position, float)
    q0 = np.asarray(start_quaternion, float) / np.linalg.norm(start_quaternion)
    tick = 0
    for waypoint, (duration, dwell) in zip(waypoints, timing):
        n_move = max(int(round(duration / CONTROL_PERIOD)), 1)
        n_dwell = int(round(dwell / CONTROL_PERIOD))
        s, _ = minimum_jerk(np.arange(1, n_move + 1) / n_move)
        p1 = waypoint.position
        q1 = q0 if waypoint.quaternion is None else waypoint.quaternion
        if q1 @ q0 < 0:
            q1 = -q1  # the same orientation, on q0's hemisphere: no sign flip in the reference
        if waypoint.fingers is not None:
            hand_commands.append(HandCommand(tick, waypoint.fingers.copy(), n_move * CONTROL_PERIOD))
        positions += [p0 + s[:, None] * (p1 - p0), np.tile(p1, (n_dwell, 1))]
        quaternions += [quat_slerp(q0, q1, s), np.tile(q1, (n_dwell, 1))]
        tick += n_move + n_dwell
        p0, q0 = p1, q1
    position = np.concatenate([np.asarray(start_position, float)[None], *positions])
    quaternion = np.concatenate([np.asarray(start_quaternion, float)[None] / np.linalg.norm(start_quaternion), *quaternions])
    t = np.arange(len(position)) * CONTROL_PERIOD
    position = position + _wander(rng, t, variability)
    velocity = np.zeros((len(t), 6))
    velocity[:, :3] = np.gradient(position, CONTROL_PERIOD, axis=0)
    velocity[:, 3:] = _angular_velocity(quaternion)
    return TeacherPlan(position, quaternion, velocity, tuple(hand_commands), tuple(timing))


def _wander(rng: np.random.Generator, t: np.ndarray, v: HumanVariability) -> np.ndarray:
    """Drift (3 slow sinusoids per axis) plus tremor (one 8-10 Hz sinusoid per axis, slowly
    modulated), both zero at t = 0 and faded in over the first half second."""
    fade = minimum_jerk(np.minimum(t / 0.5, 1.0))[0][:, None]
    freqs = rng.uniform(0.05, 0.3, (3, 3))  # (component, axis)
    phases = rng.uniform(0, 2 * np.pi, (3, 3))
    weights = rng.uniform(0.5, 1.0, (3, 3))
    weights *= v.drift / weights.sum(axis=0)
    drift = np.einsum("ka,tka->ta", weights, np.sin(2 * np.pi * freqs * t[:, None, None] + phases))
    tremor_hz = rng.uniform(*v.tremor_hz, 3)
    tremor_phase = rng.uniform(0, 2 * np.pi, 3)
    modulation = 1.0 + 0.3 * np.sin(2 * np.pi * rng.uniform(0.2, 0.5, 3) * t[:, None] + rng.uniform(0, 2 * np.pi, 3))
    tremor = v.tremor * modulation * np.sin(2 * np.pi * tremor_hz * t[:, None] + tremor_phase)
    return fade * (drift + tremor)


def _angular_velocity(quaternion: np.ndarray) -> np.ndarray:
    """World angular velocity of a 1 kHz orientation path (forward differences of the log map)."""
    omega = np.zeros((len(quaternion), 3))
    if len(quaternion) > 1:
        relative = canonical(quat_multiply(quaternion[1:], quat_conjugate(quaternion[:-1])))
        omega[:-1] = quat_log(relative) / CONTROL_PERIOD
        omega[-1] = omega[-2]
    return omega


@dataclass
class LagStatistics:
    """How far the TCP was behind the teacher's reference, m (translation) and rad (rotation)."""

    position_error: list[float] = field(default_factory=list)
    orientation_error: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, float]:
        e = np.asarray(self.position_error)
        r = np.asarray(self.orientation_error)
        if e.size == 0:
            return {}
        return {
            "mean_mm": float(e.mean() * 1e3),
            "p95_mm": float(np.percentile(e, 95) * 1e3),
            "max_mm": float(e.max() * 1e3),
            "mean_orientation_deg": float(np.degrees(r.mean())),
            "max_orientation_deg": float(np.degrees(r.max())),
        }


class VirtualTeacher:
    """Pulls one arm's hand along a :class:`TeacherPlan`; call :meth:`apply` before every tick.

    The sensed TCP pose and velocity are those the last tick computed (a 1 ms sensing delay: a
    person reacts far slower). The wrench is added to ``data.qfrc_applied`` and the previous
    tick's contribution removed, so that other users of ``qfrc_applied`` are left alone.
    """

    def __init__(self, sim: Simulation, side: str, plan: TeacherPlan, gains: DragGains = DragGains()) -> None:
        self.sim, self.side, self.plan, self.gains = sim, side, plan, gains
        m = sim.model
        self._body = m.body(f"{side}_hand").id
        self._site = m.site(f"{side}_tcp").id
        self._applied = np.zeros(m.nv)  # this teacher's share of qfrc_applied
        self._new = np.zeros(m.nv)
        self._velocity = np.zeros(6)
        self.wrench = np.zeros(6)  # the last applied force (3) and torque (3), world frame
        self.tick = 0
        self.lag = LagStatistics()
        self._pending = list(plan.hand_commands)

    @property
    def done(self) -> bool:
        return self.tick >= len(self.plan)

    def apply(self) -> None:
        """Set this tick's drag wrench (and issue due finger commands); then step the simulation."""
        m, d, plan, g = self.sim.model, self.sim.data, self.plan, self.gains
        k = min(self.tick, len(plan) - 1)
        while self._pending and self._pending[0].tick <= self.tick:
            command = self._pending.pop(0)
            self.sim.submit(SetFingers(self.side, command.fingers, command.duration))
        position = d.site_xpos[self._site]
        quaternion = np.empty(4)
        mujoco.mju_mat2Quat(quaternion, d.site_xmat[self._site])
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._site, self._velocity, 0)
        omega, linear = self._velocity[:3], self._velocity[3:]
        error = plan.position[k] - position
        rotation_error = quat_log(canonical(quat_multiply(plan.quaternion[k], quat_conjugate(quaternion))))
        force = g.stiffness * error + g.damping * (plan.velocity[k, :3] - linear)
        torque = g.rotational_stiffness * rotation_error + g.rotational_damping * (plan.velocity[k, 3:] - omega)
        force *= min(1.0, g.max_force / max(float(np.linalg.norm(force)), 1e-12))
        torque *= min(1.0, g.max_torque / max(float(np.linalg.norm(torque)), 1e-12))
        self._new[:] = 0.0
        mujoco.mj_applyFT(m, d, force, torque, position.copy(), self._body, self._new)
        d.qfrc_applied += self._new - self._applied
        self._applied, self._new = self._new, self._applied
        self.wrench[:3], self.wrench[3:] = force, torque
        if self.tick > 0 and self.tick < len(plan):
            # Lag against the reference of the tick whose pose was just sensed.
            self.lag.position_error.append(float(np.linalg.norm(plan.position[k - 1] - position)))
            self.lag.orientation_error.append(float(np.linalg.norm(
                quat_log(canonical(quat_multiply(plan.quaternion[k - 1], quat_conjugate(quaternion)))))))
        self.tick += 1

    def release(self) -> None:
        """Let go: take this teacher's force off the arm."""
        self.sim.data.qfrc_applied -= self._applied
        self._applied[:] = 0.0
        self.wrench[:] = 0.0
