"""The task's start state (knife in the right hand, built from the task file's grip) is built
once and cached on disk; restoring it is bit-identical to building it, and a changed controller
builds it again. A version-1 ``holding: knife`` without a grip gets the same grip."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from shipped_scene import SHIPPED_TASK, load_shipped, shipped_grips  # noqa: E402

from dmpctl.sim import Simulation, held_start  # noqa: E402


def _start(monkeypatch, cache, config=None) -> Simulation:
    monkeypatch.setenv("DMPCTL_CACHE_DIR", str(cache))
    held_start._CACHE.clear()  # a new process
    sim = load_shipped(config=config) if config is not None else load_shipped()
    held_start.start_holding(sim, shipped_grips())
    return sim


def test_the_start_state_is_cached_on_disk_and_restores_bit_identically(monkeypatch, tmp_path) -> None:
    built = _start(monkeypatch, tmp_path)
    files = list(tmp_path.glob("held-start-*.npz"))
    assert len(files) == 1
    restored = _start(monkeypatch, tmp_path)
    assert list(tmp_path.glob("held-start-*.npz")) == files  # read, not built again
    assert built.get_state().tobytes() == restored.get_state().tobytes()
    np.testing.assert_array_equal(built.controller.finger_target, restored.controller.finger_target)
    for sim in (built, restored):  # and both go on the same way
        sim.run(0.2)
    assert built.get_state().tobytes() == restored.get_state().tobytes()
    assert built.data.body("knife").xpos[2] > 0.85  # held in the air


def test_another_controller_builds_its_own_start(monkeypatch, tmp_path) -> None:
    default = load_shipped()
    stiffer = dataclasses.replace(default.controller.config, dynamics_period=default.controller.config.dynamics_period + 1)
    grips = shipped_grips()
    assert held_start.cache_key(default, grips) != held_start.cache_key(load_shipped(config=stiffer), grips)
    _start(monkeypatch, tmp_path)
    _start(monkeypatch, tmp_path, config=stiffer)
    assert len(list(tmp_path.glob("held-start-*.npz"))) == 2


def test_another_grip_or_keyframe_builds_its_own_start() -> None:
    sim = load_shipped()
    grip = shipped_grips()[0]
    key = held_start.cache_key(sim, [grip])
    assert held_start.cache_key(sim, [dataclasses.replace(grip, squeeze=(0.30, 0.19))]) != key
    assert held_start.cache_key(sim, [grip], keyframe="other") != key
    assert held_start.cache_key(Simulation.load(), [grip]) != key  # no cutting model while it is built


def test_a_version_1_holding_without_a_grip_gets_the_shipped_grip(tmp_path) -> None:
    """The shipped task's grip is the generic default grip: ``holding: knife`` alone, as version-1
    files wrote it, builds the same start."""
    from dmpctl.task.initial_state import grips
    from dmpctl.task.loading import load_task

    text = SHIPPED_TASK.read_text()
    start, end = text.index("    grip:\n"), text.index("      squeeze:")
    end = text.index("\n", end) + 1
    path = tmp_path / SHIPPED_TASK.name
    path.write_text(text[:start] + text[end:])
    old = load_task(path).task
    assert old.initial_posture.right.grip is None and old.initial_posture.right.holding == "knife"
    assert grips(old) == shipped_grips()
