"""The task's start state: the knife held by the right hand through friction (paper, 5.2).

Nothing is welded. Built deterministically from the ``home`` keyframe: the right arm moves to a
grip pose with the hand open, the knife is put around the open hand and floated (an upward force
equal to its weight, no other help) while the fingers close under the finger impedance
controller until the handle stops them, then hold it with their targets a set squeeze beyond
where they stopped (below the servos' torque limits); the float is removed and the grip settles
under gravity. The settled state is what a task starts from (``Simulation.get_state`` /
``set_state``).

Building it simulates 4.0 s (about a second of CPU, a tenth of a whole ``dmpctl run``), so the
result is cached: per process, and on disk (``$DMPCTL_CACHE_DIR``, else ``$XDG_CACHE_HOME/dmpctl``
or ``~/.cache/dmpctl``), keyed by everything it depends on: the compiled model (all of it), the
controller's settings, the source of ``dmpctl/sim`` and the MuJoCo version. Restoring the cached
state is bit-identical to building it (a test checks); a cache that cannot be read or written is
ignored.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import mujoco

from dmpctl.sim.commands import ExecuteReference, SetFingers
from dmpctl.sim.scripted import minimum_jerk_reference

#: Right TCP at the grip: over the table's right half, palm down, fingers pointing left (+y),
#: so the knife (frame = identity in the world) points forward (+x) with its edge down.
GRIP_TCP_POSITION = np.array([0.45, -0.22, 0.95])
GRIP_TCP_ROTATION = np.column_stack([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: Handle centre in the TCP frame before closing: under the palm, inside the closed fingers.
HANDLE_IN_TCP = np.array([-0.020, 0.0, -0.005])
#: Closing targets: the four fingers first (hook around the handle), then the thumb from below;
#: beyond the range, so that every finger closes until the handle (or a neighbour) stops it.
FINGERS_CLOSED = np.tile([0.0, 1.8, 1.5], 5)
THUMB_CLOSED = np.array([0.0, 1.5, 1.0])
#: The hold, once closed: each flexion joint's target this far beyond where the handle stopped it
#: (rad; j0, the abduction, keeps its target). With the servos' 3 N·m/rad: 1.05 N·m proximal and
#: 0.57 N·m medial, just below the torque limits (1.15, 0.6), so the servos keep their stiffness
#: and damping. Left at the closing targets, every servo sat at its limit (the handle wedged with
#: up to 94 N): a force source without stiffness, and MuJoCo's Newton solver needed ~6 iterations
#: a tick for the hand where this hold needs 2-3 (bench/profile_physics.py: 0.77-0.84 of the
#: bare mj_step time; knife drift through the fast moves 2.4 mm).
GRIP_SQUEEZE = np.array([0.0, 0.35, 0.19])


def knife_grip_fingers() -> np.ndarray:
    """The 15 right finger targets that close the hand around the knife."""
    fingers = FINGERS_CLOSED.copy()
    fingers[0:3] = THUMB_CLOSED
    return fingers


def holding_fingers(closing: np.ndarray, stopped: np.ndarray) -> np.ndarray:
    """Targets that hold what the fingers closed on: flexion ``GRIP_SQUEEZE`` beyond where each
    joint stopped (never beyond its closing target), abduction as it was commanded."""
    hold = np.minimum(np.asarray(stopped, float) + np.tile(GRIP_SQUEEZE, 5), closing)
    hold[0::3] = closing[0::3]
    return hold


def grip_knife(sim) -> None:
    """Bring ``sim`` (fresh from the ``home`` keyframe) to the knife-in-right-hand state."""
    m, d = sim.model, sim.data
    side = "right"
    arm = sim.index.side_index(side)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, GRIP_TCP_ROTATION.ravel())
    sim.submit(SetFingers(side, np.zeros(15), 0.3))
    p0, q0 = sim.tcp_pose(side)
    sim.submit(ExecuteReference(side, minimum_jerk_reference(p0, q0, GRIP_TCP_POSITION, quat, 1.5)))
    sim.run(2.0)
    # Put the knife around the open hand, at rest.
    joint = m.joint("knife")
    qadr, vadr = joint.qposadr[0], joint.dofadr[0]
    tcp = sim.index.tcp_site[arm]
    rotation = d.site_xmat[tcp].reshape(3, 3)
    d.qpos[qadr:qadr + 3] = d.site_xpos[tcp] + rotation @ HANDLE_IN_TCP
    d.qpos[qadr + 3:qadr + 7] = [1.0, 0.0, 0.0, 0.0]
    d.qvel[vadr:vadr + 6] = 0.0
    mujoco.mj_forward(m, d)
    body = m.body("knife").id
    weight = m.body_subtreemass[body] * -m.opt.gravity[2]
    four_fingers = knife_grip_fingers()
    four_fingers[0:3] = 0.0
    sim.submit(SetFingers(side, four_fingers, 0.5))
    for tick in range(1500):
        if tick == 600:
            sim.submit(SetFingers(side, knife_grip_fingers(), 0.4))
        if tick == 1200:  # closed: from now on hold with a set squeeze
            hold = holding_fingers(knife_grip_fingers(), sim.controller.fingers[arm])
            sim.submit(SetFingers(side, hold, 0.2))
        d.xfrc_applied[body] = [0.0, 0.0, weight, 0.0, 0.0, 0.0]
        sim.step()
    d.xfrc_applied[body] = 0.0
    sim.run(0.5)


_CACHE: dict[str, tuple[np.ndarray, np.ndarray]] = {}


def cache_key(sim) -> str:
    """What the knife-in-hand state depends on, hashed: the compiled model, the controller's
    settings, the simulator's source files and MuJoCo's version."""
    m = sim.model
    digest = hashlib.sha256()
    model = np.empty(mujoco.mj_sizeModel(m), dtype=np.uint8)
    mujoco.mj_saveModel(m, None, model)
    digest.update(model.tobytes())
    digest.update(repr(sim.controller.config).encode())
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


def start_with_knife_in_hand(sim) -> None:
    """Put ``sim`` in the knife-in-hand state (built once, then cached: see the module docstring).

    The physics state and the finger targets are restored (the targets keep the squeeze); both
    arms hold their poses, time continues from the built state.
    """
    m = sim.model
    key = cache_key(sim)
    if key not in _CACHE:
        path = cache_directory() / f"knife-start-{key}.npz"
        cached = _load_cached(path, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION),
                              sim.controller.finger_target.shape)
        if cached is None:
            # built on a simulation of its own, so that ``sim`` goes on from the restored state
            # exactly as it does from a cached one (the controller counts its ticks)
            builder = type(sim)(m, mujoco.MjData(m), config=sim.controller.config)
            mujoco.mj_resetDataKeyframe(m, builder.data, m.key("home").id)
            builder.set_state(builder.get_state())
            grip_knife(builder)
            cached = (builder.get_state(), builder.controller.finger_target.copy())
            _save_cached(path, *cached)
        _CACHE[key] = cached
    state, fingers = _CACHE[key]
    sim.set_state(state, finger_targets=fingers)
