"""The shipped task's scene features for the simulator's tests: its cutting model's parts and its
knife grip come from ``tasks/cut_eggplant.yaml`` (the simulator knows no task), and scripted
strokes cut with the middle of the knife's blade."""

from __future__ import annotations

from functools import cache

import numpy as np
from conftest import REPO_ROOT

SHIPPED_TASK = REPO_ROOT / "tasks" / "cut_eggplant.yaml"
#: Where on the blade scripted strokes cut, knife frame (mid-blade: strokes slide ±0.09 m).
BLADE_POINT = np.array([0.15, 0.0, -0.05])


@cache
def shipped_task():
    from dmpctl.task.loading import load_task

    return load_task(SHIPPED_TASK)


def shipped_cutting():
    """The shipped task's ``scene.cutting`` as the simulator's spec."""
    from dmpctl.task.initial_state import cutting_spec

    return cutting_spec(shipped_task().task)


def shipped_grips():
    """The shipped task's grips of the objects held from the start (the knife, right hand)."""
    from dmpctl.task.initial_state import grips

    return grips(shipped_task().task)


def load_shipped(**kwargs):
    """The shipped scene from ``home`` with the shipped task's cutting model."""
    from dmpctl.sim import Simulation

    return Simulation.load(cutting=shipped_cutting(), **kwargs)


def task_start(**kwargs):
    """The shipped scene with the knife held by the right hand (the task's start, before the
    initial posture's hand shapes)."""
    from dmpctl.sim.held_start import start_holding

    sim = load_shipped(**kwargs)
    start_holding(sim, shipped_grips())
    return sim
