"""The second shipped task, tasks/box_in_tray.yaml (docs/box_in_tray.md): the right hand picks a
cube off the table and puts it into an open tray, held by friction only. It validates against its
scene, and it succeeds at its demonstrated placement at 2x, judged by its own checks."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from conftest import REPO_ROOT

from dmpctl.task.loading import load_task

TASK = REPO_ROOT / "tasks" / "box_in_tray.yaml"


def test_the_box_in_tray_task_validates_against_its_scene() -> None:
    task_file = load_task(TASK, check_scene=True)
    task = task_file.task
    assert task.scene.model == "scenes/box_in_tray.xml"
    assert {name: obj.body for name, obj in task.scene.objects.items()} == {"box": "box", "tray": "tray"}
    assert all(obj.randomize is not None for obj in task.scene.objects.values())
    assert not task.steps("left") and [s.name for s in task.steps("right")] == ["grasp", "lift", "carry", "release", "final"]
    assert [entry.kind for entry in task.checks] == ["lifted", "placed", "inside", "resting_on", "contact", "at_goal"]
    model = task_file.scene_model
    assert model.body("box").jntnum[0] == 1 and model.body("tray").jntnum[0] == 1  # both free bodies
    import mujoco

    box, tray = model.body("box").id, model.body("tray").id
    for k in range(model.neq):  # the robot's own couplings (the fingers' j3 = j2) only: nothing welds the box
        assert not (model.eq_type[k] == mujoco.mjtEq.mjEQ_WELD and {int(model.eq_obj1id[k]), int(model.eq_obj2id[k])} & {box, tray})


@pytest.mark.slow
def test_the_box_in_tray_task_succeeds_at_its_demonstrated_placement_at_2x(tmp_path: Path) -> None:
    from dmpctl.task.execution import run_task
    from dmpctl.task.staleness import load_learned

    task_file = load_task(TASK)
    learned, reasons = load_learned(task_file, relearn=False)  # the shipped primitives, nothing written to the tree
    assert not reasons, reasons
    result = run_task(task_file, learned=learned, out=tmp_path / "run")
    assert result.succeeded, result.outcome.table()
    assert result.speed is None and 25.0 < result.simulated_seconds < 30.0  # the task's 2x: about 27.6 s
    figures = {c.name: c.figures for c in result.outcome.checks}
    assert figures["lifted off the table"]["rise"] > 0.09  # carried about 10 cm up, not dragged
    # at rest in the tray: its floor carries the box's weight (0.2 kg), the hand does not touch it
    assert figures["resting on the tray"]["force"] == pytest.approx(0.2 * 9.81, rel=0.1)
    assert figures["let go"]["force"] == 0.0
    assert (tmp_path / "run" / "run.json").is_file()
