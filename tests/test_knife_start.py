"""The task's start state (knife in the right hand) is built once and cached on disk; restoring
it is bit-identical to building it, and a changed controller builds it again."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from dmpctl.sim import Simulation  # noqa: E402
from dmpctl.sim import knife  # noqa: E402


def _start(monkeypatch, cache, config=None) -> Simulation:
    monkeypatch.setenv("DMPCTL_CACHE_DIR", str(cache))
    knife._CACHE.clear()  # a new process
    sim = Simulation.load(config=config) if config is not None else Simulation.load()
    knife.start_with_knife_in_hand(sim)
    return sim


def test_the_start_state_is_cached_on_disk_and_restores_bit_identically(monkeypatch, tmp_path) -> None:
    built = _start(monkeypatch, tmp_path)
    files = list(tmp_path.glob("knife-start-*.npz"))
    assert len(files) == 1
    restored = _start(monkeypatch, tmp_path)
    assert list(tmp_path.glob("knife-start-*.npz")) == files  # read, not built again
    assert built.get_state().tobytes() == restored.get_state().tobytes()
    np.testing.assert_array_equal(built.controller.finger_target, restored.controller.finger_target)
    for sim in (built, restored):  # and both go on the same way
        sim.run(0.2)
    assert built.get_state().tobytes() == restored.get_state().tobytes()
    assert built.data.body("knife").xpos[2] > 0.85  # held in the air


def test_another_controller_builds_its_own_start(monkeypatch, tmp_path) -> None:
    default = Simulation.load()
    stiffer = dataclasses.replace(default.controller.config, dynamics_period=default.controller.config.dynamics_period + 1)
    assert knife.cache_key(default) != knife.cache_key(Simulation.load(config=stiffer))
    _start(monkeypatch, tmp_path)
    _start(monkeypatch, tmp_path, config=stiffer)
    assert len(list(tmp_path.glob("knife-start-*.npz"))) == 2
