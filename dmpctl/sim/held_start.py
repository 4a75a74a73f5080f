"""A start state with objects already held by the hands, through friction only (paper, 5.2).

Nothing is welded. For each :class:`Grip` in turn, built deterministically from a keyframe: the
arm moves to the grip's TCP pose with the hand open, the object (a body with a free joint) is
put around the open hand at its pose in the hand and floated (an upward force equal to its
weight, no other help) while the fingers close under the finger impedance controller toward the
grip's closing targets until the object stops them, then hold it with their targets a set
squeeze beyond where they stopped (below the servos' torque limits); the float is removed and
the grip settles under gravity. The settled state is what a task starts from
(``Simulation.get_state`` / ``set_state``). The shipped task's knife in the right hand is one
such grip (``tasks/cut_eggplant.yaml``, ``initial_posture.right``).

Building one grip simulates 4.0 s (about a second of CPU, a tenth of a whole ``dmpctl run``), so
the result is cached: per process, and on disk (``$DMPCTL_CACHE_DIR``, else
``$XDG_CACHE_HOME/dmpctl`` or ``~/.cache/dmpctl``), keyed by everything it depends on: the
compiled model (all of it), the keyframe, the grips, the controller's settings, the cutting
model's spec (it runs while the grips are built), the source of ``dmpctl/sim`` and the MuJoCo
version. Restoring the cached state is bit-identical to building it (a test checks); a cache
that cannot be read or written is ignored.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from dmpctl.robot.contract import HAND_JOINTS, SIDES
from dmpctl.sim.commands import ExecuteReference, SetFingers
from dmpctl.sim.scripted import minimum_jerk_reference

# The generic default grip, of the right hand (the left mirrors it in y: ``Grip.default``): the
# TCP over the table's right half, palm down, fingers pointing left (+y), thumb toward the robot;
# an object of about 30 mm (a handle) lies under the palm inside the closed fingers, its frame
# aligned with the world's. The shipped task's knife is held so (its handle centre is its frame).
DEFAULT_TCP_POSITION = (0.45, -0.22, 0.95)
DEFAULT_TCP_QUATERNION = (0.5, -0.5, 0.5, 0.5)  # TCP x (palm normal) = -z, y (thumb) = -x, z (fingers) = +y
DEFAULT_IN_HAND_POSITION = (-0.020, 0.0, -0.005)  # the object's frame in the TCP frame, m
DEFAULT_IN_HAND_QUATERNION = (0.5, 0.5, -0.5, -0.5)  # so that it is the world's orientation at the grip
#: Closing targets, contract order (thumb, index, middle, ring, little; j0, j1, j2 each): beyond
#: the range, so that every finger closes until the object (or a neighbour) stops it.
DEFAULT_CLOSING = (0.0, 1.5, 1.0) + (0.0, 1.8, 1.5) * 4
#: The hold, once closed: each flexion joint's target this far beyond where the object stopped it
#: (rad; proximal j1, medial j2; j0, the abduction, keeps its closing target). With the servos'
#: 3 N·m/rad: 1.05 N·m proximal and 0.57 N·m medial, just below the torque limits (1.15, 0.6), so
#: the servos keep their stiffness and damping. Left at the closing targets, every servo sat at
#: its limit (the knife's handle wedged with up to 94 N): a force source without stiffness, and
#: MuJoCo's Newton solver needed ~6 iterations a tick for the hand where this hold needs 2-3
#: (bench/profile_physics.py: 0.77-0.84 of the bare mj_step time; knife drift through the fast
#: moves 2.4 mm).
DEFAULT_SQUEEZE = (0.35, 0.19)

# The build's timing (s): the hand opens while the arm moves to the grip pose; the fingers close
# (with ``thumb_last``, the four fingers first, hooking around the object, then the thumb from
# the other side); the hold's targets are set; the float ends and the grip settles.
OPEN_DURATION, MOVE_DURATION, MOVE_WAIT = 0.3, 1.5, 2.0
FINGERS_CLOSE_DURATION = 0.5
THUMB_TICK, THUMB_CLOSE_DURATION = 600, 0.4
HOLD_TICK, HOLD_DURATION = 1200, 0.2
FLOAT_TICKS, SETTLE = 1500, 0.5


def _floats(values, size: int, name: str) -> tuple[float, ...]:
    array = np.asarray(values, dtype=float)
    if array.shape != (size,) or not np.all(np.isfinite(array)):
        raise ValueError(f"a grip's {name} must be {size} finite numbers, got {values!r}")
    return tuple(float(v) for v in array)


def _mirror_position(p: tuple[float, ...]) -> tuple[float, ...]:
    return (p[0], 0.0 - p[1], p[2])


def _mirror_quaternion(q: tuple[float, ...]) -> tuple[float, ...]:
    """The rotation mirrored in y (R -> M R M, M = diag(1, -1, 1)): (w, -x, y, -z)."""
    return (q[0], 0.0 - q[1], q[2], 0.0 - q[3])


@dataclass(frozen=True)
class Grip:
    """How one hand holds one object at the start.

    ``tcp_position``/``tcp_quaternion``: where the TCP goes with the hand open (world, wxyz).
    ``in_hand_position``: the object's frame in the TCP frame where the TCP came to rest (m);
    ``in_hand_quaternion``: its orientation relative to the grip's TCP orientation (the object
    starts at the grip's nominal orientation, however well the arm tracked it).
    ``closing``: 15 finger targets (contract order) the hand closes toward; ``squeeze``: how far
    beyond where the object stopped each finger its proximal and medial targets are set to hold
    it (rad, never beyond ``closing``); ``thumb_last``: the four fingers close first, the thumb
    after them. :meth:`default` is the generic default grip of either hand.
    """

    side: str
    body: str  # MJCF body with a free joint
    tcp_position: tuple[float, ...]
    tcp_quaternion: tuple[float, ...]
    in_hand_position: tuple[float, ...]
    in_hand_quaternion: tuple[float, ...]
    closing: tuple[float, ...]
    squeeze: tuple[float, ...]
    thumb_last: bool = True

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise ValueError(f"a grip's side is left or right, got {self.side!r}")
        for name, size in (("tcp_position", 3), ("tcp_quaternion", 4), ("in_hand_position", 3),
                           ("in_hand_quaternion", 4), ("closing", len(HAND_JOINTS)), ("squeeze", 2)):
            object.__setattr__(self, name, _floats(getattr(self, name), size, name))
        for name in ("tcp_quaternion", "in_hand_quaternion"):
            if abs(np.linalg.norm(getattr(self, name)) - 1.0) > 1e-6:
                raise ValueError(f"a grip's {name} must be a unit quaternion, got {getattr(self, name)}")

    @classmethod
    def default(cls, side: str, body: str) -> Grip:
        """The generic default grip of ``side`` (the left hand's mirrors the right's in y:
        equal finger angles mirror the hand)."""
        grip = cls("right", body, DEFAULT_TCP_POSITION, DEFAULT_TCP_QUATERNION, DEFAULT_IN_HAND_POSITION,
                   DEFAULT_IN_HAND_QUATERNION, DEFAULT_CLOSING, DEFAULT_SQUEEZE)
        return grip if side == "right" else grip.mirrored()

    def mirrored(self) -> Grip:
        """The same grip by the other hand, mirrored in y (world y -> -y)."""
        return replace(self, side=SIDES[1 - SIDES.index(self.side)],
                       tcp_position=_mirror_position(self.tcp_position),
                       tcp_quaternion=_mirror_quaternion(self.tcp_quaternion),
                       in_hand_position=_mirror_position(self.in_hand_position),
                       in_hand_quaternion=_mirror_quaternion(self.in_hand_quaternion))

    def holding_fingers(self, stopped: np.ndarray) -> np.ndarray:
        """Targets that hold what the fingers closed on: flexion ``squeeze`` beyond where each
        joint stopped (never beyond its closing target), abduction as it was commanded."""
        closing = np.array(self.closing)
        hold = np.minimum(np.asarray(stopped, float) + np.tile([0.0, *self.squeeze], 5), closing)
        hold[0::3] = closing[0::3]
        return hold


def free_joint(model: mujoco.MjModel, body: str) -> int:
    """The free joint of a body (its first joint), or a ValueError: a hand holds loose objects."""
    b = model.body(body).id
    joint = int(model.body_jntadr[b])
    if model.body_jntnum[b] < 1 or model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
        raise ValueError(f"body {body!r} has no free joint: a hand can hold only a loose object")
    return joint


def grip(sim, spec: Grip) -> None:
    """Bring ``sim`` to the state where ``spec.side``'s hand holds ``spec.body`` (see module doc)."""
    m, d = sim.model, sim.data
    side = spec.side
    arm = sim.index.side_index(side)
    joint = free_joint(m, spec.body)
    quat = np.array(spec.tcp_quaternion)
    sim.submit(SetFingers(side, np.zeros(15), OPEN_DURATION))
    p0, q0 = sim.tcp_pose(side)
    sim.submit(ExecuteReference(side, minimum_jerk_reference(p0, q0, np.array(spec.tcp_position), quat, MOVE_DURATION)))
    sim.run(MOVE_WAIT)
    # Put the object around the open hand, at rest.
    qadr, vadr = m.jnt_qposadr[joint], m.jnt_dofadr[joint]
    tcp = sim.index.tcp_site[arm]
    rotation = d.site_xmat[tcp].reshape(3, 3)
    d.qpos[qadr:qadr + 3] = d.site_xpos[tcp] + rotation @ np.array(spec.in_hand_position)
    orientation = np.zeros(4)
    mujoco.mju_mulQuat(orientation, quat, np.array(spec.in_hand_quaternion))
    d.qpos[qadr + 3:qadr + 7] = orientation
    d.qvel[vadr:vadr + 6] = 0.0
    mujoco.mj_forward(m, d)
    body = m.body(spec.body).id
    weight = m.body_subtreemass[body] * -m.opt.gravity[2]
    closing = np.array(spec.closing)
    first = closing.copy()
    if spec.thumb_last:
        first[0:3] = 0.0
    sim.submit(SetFingers(side, first, FINGERS_CLOSE_DURATION))
    for tick in range(FLOAT_TICKS):
        if tick == THUMB_TICK and spec.thumb_last:
            sim.submit(SetFingers(side, closing, THUMB_CLOSE_DURATION))
        if tick == HOLD_TICK:  # closed: from now on hold with a set squeeze
            sim.submit(SetFingers(side, spec.holding_fingers(sim.controller.fingers[arm]), HOLD_DURATION))
        d.xfrc_applied[body] = [0.0, 0.0, weight, 0.0, 0.0, 0.0]
        sim.step()
    d.xfrc_applied[body] = 0.0
    sim.run(SETTLE)


_CACHE: dict[str, tuple[np.ndarray, np.ndarray]] = {}


def cache_key(sim, grips: Sequence[Grip], keyframe: str = "home") -> str:
    """What the held start depends on, hashed: the compiled model, the keyframe, the grips, the
    controller's settings, the cutting model's spec, the simulator's source files and MuJoCo's
    version."""
    m = sim.model
    digest = hashlib.sha256()
    model = np.empty(mujoco.mj_sizeModel(m), dtype=np.uint8)
    mujoco.mj_saveModel(m, None, model)
    digest.update(model.tobytes())
    digest.update(repr((keyframe, tuple(grips))).encode())
    digest.update(repr(sim.controller.config).encode())
    digest.update(repr(None if sim.cutting is None else sim.cutting.spec).encode())
    digest.update(mujoco.__version__.encode())
    for source in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(source.name.encode() + source.read_bytes())
    return digest.hexdigest()[:32]


def cache_directory() -> Path:
    """Where the built start states are kept between processes."""
    if os.environ.get("DMPCTL_CACHE_DIR"):
        return Path(os.environ["DMPCTL_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "dmpctl"


def _load_cached(path: Path, state_size: int, n_fingers: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        with np.load(path) as stored:
            state, fingers = stored["state"], stored["finger_targets"]
    except (OSError, KeyError, ValueError):
        return None
    return (state, fingers) if state.shape == (state_size,) and fingers.shape == n_fingers else None


def _save_cached(path: Path, state: np.ndarray, fingers: np.ndarray) -> None:
    from dmpctl.fileio import atomic_open

    try:
        with atomic_open(path, "wb") as handle:
            np.savez(handle, state=state, finger_targets=fingers)
    except OSError:
        pass  # a read-only or full disk: the state is simply built again next time


def start_holding(sim, grips: Sequence[Grip], keyframe: str = "home") -> None:
    """Put ``sim`` in the state where the hands hold the grips' objects, built from ``keyframe``
    once, then cached (see the module docstring); the grips are built in the order given.

    The physics state and the finger targets are restored (the targets keep the squeeze); both
    arms hold their poses, time continues from the built state.
    """
    grips = tuple(grips)
    sides = [g.side for g in grips]
    if len(set(sides)) != len(sides):
        raise ValueError(f"one grip a hand: got {sides}")
    m = sim.model
    key = cache_key(sim, grips, keyframe)
    if key not in _CACHE:
        path = cache_directory() / f"held-start-{key}.npz"
        cached = _load_cached(path, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION),
                              sim.controller.finger_target.shape)
        if cached is None:
            # built on a simulation of its own, so that ``sim`` goes on from the restored state
            # exactly as it does from a cached one (the controller counts its ticks)
            builder = type(sim)(m, mujoco.MjData(m), config=sim.controller.config,
                                cutting=None if sim.cutting is None else sim.cutting.spec, tracked=sim.mocap.bodies)
            mujoco.mj_resetDataKeyframe(m, builder.data, m.key(keyframe).id)
            builder.set_state(builder.get_state())
            for spec in grips:
                grip(builder, spec)
            cached = (builder.get_state(), builder.controller.finger_target.copy())
            _save_cached(path, *cached)
        _CACHE[key] = cached
    state, fingers = _CACHE[key]
    sim.set_state(state, finger_targets=fingers)
