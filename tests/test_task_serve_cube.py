"""The shipped bimanual task (tasks/serve_cube.yaml, docs/serve_cube.md): the left hand presents
a tray it holds from the start, the right hand serves a cube onto it, the left hand sets the tray
down. It validates, the arms synchronise through ``wait_for``, and it succeeds from the shipped
demonstrations and primitives at the demonstrated placement at 2x."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from conftest import REPO_ROOT

from dmpctl.task.loading import load_task

TASK = REPO_ROOT / "tasks" / "serve_cube.yaml"
RECORDINGS = REPO_ROOT / "recordings" / "serve_cube"
PRIMITIVES = REPO_ROOT / "tasks" / "serve_cube" / "primitives"


def copy_task(root: Path) -> Path:
    """The task laid out as in the project (task file, its scene, the Darias it includes, its
    demonstrations and primitives) under ``root``, so that a run writes nothing into the tree."""
    tasks = root / "tasks"
    (tasks / "scenes").mkdir(parents=True)
    shutil.copy(TASK, tasks / TASK.name)
    shutil.copy(REPO_ROOT / "tasks" / "scenes" / "serve_cube.xml", tasks / "scenes" / "serve_cube.xml")
    (root / "robots" / "darias").mkdir(parents=True)
    shutil.copy(REPO_ROOT / "robots" / "darias" / "darias.xml", root / "robots" / "darias" / "darias.xml")
    shutil.copytree(RECORDINGS, root / "recordings" / "serve_cube")
    shutil.copytree(PRIMITIVES, tasks / "serve_cube" / "primitives")
    return tasks / TASK.name


def test_the_task_validates_and_the_right_arm_waits_for_the_left() -> None:
    from dmpctl.task.scheduler import StepScheduler, step_orders

    task_file = load_task(TASK, check_scene=True)  # the scene compiles and has every name the task uses
    task = task_file.task
    assert task.initial_posture.left.holding == "tray" and task.held_at_start() == {"tray": "left"}
    assert task.step("right", "place_cube").wait_for == ["present_tray"]  # the tray is presented first
    assert task.step("left", "set_down").wait_for == ["release_cube"]  # the cube is let go first
    # The scheduler holds the right arm before place_cube until the left arm's present_tray is done.
    scheduler = StepScheduler(step_orders(task))

    def starts(arm: str, now: float) -> str | None:
        execution = scheduler.start(arm, now)
        return None if execution is None else execution.step

    assert starts("left", 0.0) == "present_tray" and starts("right", 0.0) == "grasp_cube"
    scheduler.finish("right", complete=True)
    assert starts("right", 1.0) is None  # waits: present_tray is still running
    scheduler.finish("left", complete=True)
    assert starts("right", 2.0) == "place_cube"


@pytest.mark.slow
def test_the_task_succeeds_at_the_demonstrated_placement_at_2x(tmp_path: Path) -> None:
    from dmpctl.task.execution import run_task

    if not RECORDINGS.is_dir() or not PRIMITIVES.is_dir():
        pytest.skip("no shipped demonstrations or primitives")
    result = run_task(load_task(copy_task(tmp_path)), out=tmp_path / "run")
    assert result.outcome is not None and result.stop is None
    assert result.succeeded, result.outcome.table()
    span = {(e.arm, e.step): (e.start, e.end) for e in result.executions}
    assert span[("right", "place_cube")][0] >= span[("left", "present_tray")][1]
    assert span[("left", "set_down")][0] >= span[("right", "release_cube")][1]
    assert 30.0 < result.simulated_seconds < 45.0  # about 35 s at 2x
    assert (tmp_path / "run" / "right-place_cube.npz").is_file()
