"""Which simulated bodies make up an object: its body and every body welded to it (the eggplant's
two halves), which move together and whose geoms together cover its footprint."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dmpctl.sim import Simulation


def object_bodies(sim: Simulation, body: str) -> list[int]:
    """The body and every body welded to it (an active weld equality): they move together."""
    return sim.welded_bodies(body)
