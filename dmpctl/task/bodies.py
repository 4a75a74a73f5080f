"""Which simulated bodies make up an object: its body and every body welded to it (the eggplant's
two halves), which move together and whose geoms together cover its footprint."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dmpctl.sim import Simulation


def object_bodies(sim: Simulation, body: str) -> list[int]:
    """The body and every body welded to it (an active weld equality): they move together."""
    import mujoco

    m, d = sim.model, sim.data
    group = {m.body(body).id}
    changed = True
    while changed:
        changed = False
        for e in range(m.neq):
            if m.eq_type[e] != mujoco.mjtEq.mjEQ_WELD or not d.eq_active[e] or m.eq_objtype[e] != mujoco.mjtObj.mjOBJ_BODY:
                continue
            a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
            if (a in group) != (b in group):
                group |= {a, b}
                changed = True
    return sorted(group)
