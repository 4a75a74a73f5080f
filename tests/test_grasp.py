"""Friction grasps on the simulated DLR-HIT hands: nothing is welded to a hand."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from shipped_scene import task_start  # noqa: E402

from dmpctl.sim import ExecuteReference, Reference, SetFingers, Simulation  # noqa: E402
from dmpctl.sim.scripted import WRAP_PRESHAPE, WRAP_SQUEEZE, move_tcp, top_grasp_pose  # noqa: E402


def _in_tcp_frame(sim: Simulation, side: str, body: str) -> np.ndarray:
    """Position of a body in the TCP frame (how far an object slipped in the hand)."""
    d = sim.data
    tcp = sim.index.tcp_site[sim.index.side_index(side)]
    return d.site_xmat[tcp].reshape(3, 3).T @ (d.body(body).xpos - d.site_xpos[tcp])


def _shake(sim: Simulation, side: str, amplitude: float = 0.04, frequency: float = 2.0, seconds: float = 2.0):
    """Shake the TCP (x and z, 2 Hz, ±40 mm): returns the largest slip of the object, m."""
    p, q = sim.tcp_pose(side)
    t = np.arange(0.0, seconds, 0.001)
    w = 2 * np.pi * frequency
    direction = np.array([1.0, 0.0, 0.5])
    position = p + amplitude * np.sin(w * t)[:, None] * direction
    velocity = np.zeros((len(t), 6))
    velocity[:, :3] = amplitude * w * np.cos(w * t)[:, None] * direction
    sim.submit(ExecuteReference(side, Reference(position, np.tile(q, (len(t), 1)), velocity)))
    return position


def test_left_hand_grasps_the_eggplant_from_the_table_lifts_and_shakes_it():
    sim = Simulation.load()
    d = sim.data
    eggplant = d.body("eggplant")
    start = eggplant.xpos.copy()
    grasp_p, grasp_q = top_grasp_pose(start, eggplant.xmat.reshape(3, 3).copy())
    sim.submit(SetFingers("left", WRAP_PRESHAPE, 0.5))
    sim.run(0.5)
    move_tcp(sim, "left", grasp_p + [0.0, 0.0, 0.10], grasp_q, 2.0)
    move_tcp(sim, "left", grasp_p, grasp_q, 1.5)  # the goal lies below the reachable: it presses
    sim.submit(SetFingers("left", WRAP_SQUEEZE, 1.0))
    sim.run(1.3)
    move_tcp(sim, "left", grasp_p + [0.0, 0.0, 0.15], grasp_q, 1.5)
    lifted = eggplant.xpos[2] - start[2]
    assert lifted > 0.05, f"eggplant lifted only {lifted * 1e3:.0f} mm"
    in_hand = _in_tcp_frame(sim, "left", "eggplant")
    _shake(sim, "left")
    slip = []
    for _ in range(2300):
        sim.step()
        slip.append(np.linalg.norm(_in_tcp_frame(sim, "left", "eggplant") - in_hand))
    # Measured: ~5 mm of slip during the shake (mostly the first swing), still held after it.
    assert max(slip) < 0.012, f"slip {max(slip) * 1e3:.1f} mm"
    assert eggplant.xpos[2] - start[2] > 0.04
    # Held by friction: no equality involves the hand, and the fingers are in contact with it.
    m = sim.model
    hand_bodies = {b for b in range(m.nbody) if m.body(b).name.startswith("left_")}
    eggplant_id = m.body("eggplant").id
    touching = {m.geom_bodyid[g] for c in d.contact[: d.ncon] for g in c.geom
                if eggplant_id in (m.geom_bodyid[c.geom[0]], m.geom_bodyid[c.geom[1]])}
    assert touching & hand_bodies
    welds = [e for e in range(m.neq) if d.eq_active[e] and m.eq_type[e] == mujoco.mjtEq.mjEQ_WELD]
    assert all({m.eq_obj1id[e], m.eq_obj2id[e]}.isdisjoint(hand_bodies) for e in welds)
    assert not sim.events


def test_right_hand_holds_the_knife_at_the_task_start_and_through_fast_moves():
    sim = task_start()
    m, d = sim.model, sim.data
    knife = m.body("knife").id
    assert d.xpos[knife][2] > 0.85  # in the air, in the hand
    # Held, not wedged: no flexion servo sits at its torque limit (saturated, a servo is a force
    # source without stiffness; the earlier grip had 8 of 10 there and cost MuJoCo's solver twice
    # the iterations), and the fingers do squeeze (the thumb's medial joint touches nothing).
    servos = sim.index.hand_actuator[sim.index.side_index("right")]
    flexion = np.arange(15) % 3 != 0
    share = d.actuator_force[servos][flexion] / m.actuator_forcerange[servos, 1][flexion]
    assert np.all(np.abs(share) < 0.999), np.round(share, 3)
    assert np.sum(share > 0.5) >= 8, np.round(share, 3)
    start = _in_tcp_frame(sim, "right", "knife")
    sim.run(1.0)
    assert np.linalg.norm(_in_tcp_frame(sim, "right", "knife") - start) < 0.002
    p, q = sim.tcp_pose("right")
    for offset in ([0.10, 0.0, -0.05], [-0.10, 0.0, 0.05], [0.10, 0.0, -0.05], [-0.10, 0.0, 0.05]):
        move_tcp(sim, "right", p + offset, q, 0.5, settle=0.05)
    moved = np.linalg.norm(_in_tcp_frame(sim, "right", "knife") - start)
    assert moved < 0.005, f"the knife moved {moved * 1e3:.1f} mm in the hand"
    assert not sim.events
