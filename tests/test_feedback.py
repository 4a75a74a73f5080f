"""What record tells the teacher after a step: the objects' effects and the checks this one
demonstration can be judged by, with a warning when it fails one."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from dmpctl.task.feedback import object_effects, report
from dmpctl.task.loading import load_task
from dmpctl.task.recording import load

REPO = Path(__file__).resolve().parents[1]


def shipped():
    task_file = load_task(REPO / "tasks" / "cut_eggplant.yaml")
    return task_file, load(task_file.recording_path("left", "place_on_board"))


def test_a_good_place_demonstration_lifts_the_eggplant_and_says_so() -> None:
    task_file, place = shipped()
    effects = {e.name: e for e in object_effects(task_file.task, place)}
    assert effects["eggplant"].rose > 0.05 and effects["eggplant"].moved > 0.1
    assert str(effects["board"]) == "board: still"
    lines = report(task_file.task, place)
    assert any(line.startswith("  eggplant: moved") and "in the board frame" in line for line in lines)
    assert any(line.startswith("  check 'grasped and lifted': rose") for line in lines)
    assert not any("warning" in line for line in lines)


def test_a_demonstration_that_never_lifted_the_object_is_warned_about() -> None:
    task_file, place = shipped()
    objects = place.objects.copy()
    k = place.object_names.index("eggplant")
    objects[:, k, :] = objects[0, k, :]  # the hand went through the motions, the eggplant stayed on the table
    lines = report(task_file.task, dataclasses.replace(place, objects=objects))
    warning = [line for line in lines if "warning" in line]
    assert len(warning) == 1 and warning[0].startswith("  warning: the demonstration fails 'grasped and lifted': rose 0 mm (needs 30)")
    assert "  eggplant: still" in lines
    assert np.all(objects[:, k] == objects[0, k])
