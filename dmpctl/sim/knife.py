"""The task's start state: the knife held by the right hand through friction (paper, 5.2).

Nothing is welded. Built deterministically from the ``home`` keyframe: the right arm moves to a
grip pose with the hand open, the knife is put around the open hand and floated (an upward force
equal to its weight, no other help) while the fingers close under the finger impedance
controller, the float is removed and the grip settles under gravity. The settled state is what a
task starts from (``Simulation.get_state`` / ``set_state``); it is cached per process.
"""

from __future__ import annotations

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
#: Finger targets: the four fingers first (hook around the handle), then the thumb from below.
#: Targets beyond the range keep squeezing (the paper's goal offsets on non-deformable objects).
FINGERS_CLOSED = np.tile([0.0, 1.8, 1.5], 5)
THUMB_CLOSED = np.array([0.0, 1.5, 1.0])


def knife_grip_fingers() -> np.ndarray:
    """The 15 right finger targets that hold the knife."""
    fingers = FINGERS_CLOSED.copy()
    fingers[0:3] = THUMB_CLOSED
    return fingers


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
    for tick in range(1200):
        if tick == 600:
            sim.submit(SetFingers(side, knife_grip_fingers(), 0.4))
        d.xfrc_applied[body] = [0.0, 0.0, weight, 0.0, 0.0, 0.0]
        sim.step()
    d.xfrc_applied[body] = 0.0
    sim.run(0.5)


_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def start_with_knife_in_hand(sim) -> None:
    """Put ``sim`` in the knife-in-hand state (computed once per process and scene).

    The physics state and the finger targets are restored (the targets keep the squeeze); both
    arms hold their poses, time continues from the built state.
    """
    m = sim.model
    key = (m.nq, m.nbody, m.ngeom, float(np.sum(m.body_mass)), float(np.sum(m.geom_size)))
    if key not in _CACHE:
        mujoco.mj_resetDataKeyframe(m, sim.data, m.key("home").id)
        sim.set_state(sim.get_state())
        grip_knife(sim)
        _CACHE[key] = (sim.get_state(), sim.controller.finger_target.copy())
    state, fingers = _CACHE[key]
    sim.set_state(state, finger_targets=fingers)
