"""``repeat: {until: CHECK, max: N}``: a step repeated until one of the task's checks holds.

The scheduler drops a step's remaining repeats once its check holds (and the other arm's waits
for it are released); the task file names the check (a wrong name is refused at its line); the
shipped cut with the blade aiming only 1 cm low (instead of the shipped 3 cm) needs 7 strokes to
cut through, which ``max: 8`` allows and ``max: 3`` does not (the run then fails by its check)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import SHIPPED_RECORDINGS, SHIPPED_TASK, copy_shipped_task

from dmpctl.errors import TaskFileError
from dmpctl.task.loading import load_task
from dmpctl.task.scheduler import StepOrder, StepScheduler


def test_a_satisfied_check_ends_the_repeats_and_releases_the_waits() -> None:
    scheduler = StepScheduler({"left": [StepOrder("hold"), StepOrder("release", wait_for=("cut",))],
                               "right": [StepOrder("cut", 8, until="cut through"), StepOrder("final")]})
    assert scheduler.start("left", 0.0).step == "hold"
    scheduler.finish("left", True)
    for k in (1, 2):
        planned = scheduler.start("right", float(k))
        assert (planned.step, planned.repeat, planned.repeats) == ("cut", k, 8)
        assert scheduler.start("left", float(k)) is None  # release waits for the cut
        scheduler.finish("right", True, satisfied=k == 2)
    assert scheduler.start("right", 3.0).step == "final"  # repeats 3..8 were dropped
    assert scheduler.start("left", 3.0).step == "release"
    # an interrupted execution satisfies nothing
    other = StepScheduler({"left": [StepOrder("a", 3, until="x")], "right": []})
    other.start("left", 0.0)
    other.finish("left", False, satisfied=True)
    assert other.start("left", 1.0).repeat == 2 and "a" not in other.finished["left"]


def test_until_names_one_of_the_tasks_checks(tmp_path) -> None:
    text = SHIPPED_TASK.read_text()
    assert "repeat: {until: cut through, max: 8}" in text  # the shipped cut uses it
    line = text[:text.index("repeat: {until")].count("\n") + 1
    cases = {"{until: cut thru}": r"arms\.right\[1\]\.repeat\.until: no check named 'cut thru' \(the task's checks: .*cut through",
             "{untill: cut through}": r"arms\.right\[1\]\.repeat\.untill: unknown key",
             "{until: cut through, max: 21}": r"arms\.right\[1\]\.repeat\.max: must be <= 20, got 21",
             "0": r"arms\.right\[1\]\.repeat: must be >= 1, got 0"}
    for value, message in cases.items():
        path = tmp_path / "task.yaml"
        path.write_text(text.replace("repeat: {until: cut through, max: 8}", f"repeat: {value}"))
        with pytest.raises(TaskFileError, match=rf"{re.escape(str(path))}:{line}: {message}"):
            load_task(path)


def _run_with(root: Path, offset: float, repeat: str) -> tuple[subprocess.CompletedProcess, dict]:
    task = copy_shipped_task(root)
    text = task.read_text()
    text = text.replace("offset: {position: [0.0, 0.0, -0.03]}", f"offset: {{position: [0.0, 0.0, {offset}]}}")
    task.write_text(text.replace("repeat: {until: cut through, max: 8}", f"repeat: {repeat}"))
    done = subprocess.run([sys.executable, "-m", "dmpctl.cli", "run", str(task), "--speed", "2"],
                          capture_output=True, text=True, timeout=600)
    summary = json.loads((root / "tasks" / "cut_eggplant" / "runs" / "latest" / "run.json").read_text())
    return done, summary


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED_RECORDINGS.is_dir(), reason="no shipped recordings")
def test_the_cut_is_repeated_until_it_is_through(tmp_path) -> None:
    done, summary = _run_with(tmp_path / "until", -0.01, "{until: cut through, max: 8}")
    assert done.returncode == 0, done.stdout + done.stderr
    cuts = [e for e in summary["executions"] if e["step"] == "cut"]
    assert 2 <= len(cuts) <= 8 and [e["repeat"] for e in cuts] == list(range(1, len(cuts) + 1))
    assert [e["until"]["held"] for e in cuts] == [False] * (len(cuts) - 1) + [True]
    depths = [e["until"]["figures"]["depth"] for e in cuts]
    assert depths == sorted(depths) and depths[-1] == pytest.approx(0.04, abs=1e-3)  # each stroke cuts deeper
    assert summary["repeated_until"] == {"right.cut": f"{len(cuts)} execution(s) until 'cut through' held"}
    assert f"right.cut: {len(cuts)} execution(s) until 'cut through' held" in done.stdout
    assert summary["succeeded"]
    # the same cut with at most 3 strokes does not get through: the run fails by its check
    few, few_summary = _run_with(tmp_path / "three", -0.01, "{until: cut through, max: 3}")
    assert few.returncode != 0 and not few_summary["succeeded"]
    assert len([e for e in few_summary["executions"] if e["step"] == "cut"]) == 3
    assert few_summary["repeated_until"] == {"right.cut": "'cut through' did not hold after 3 execution(s) (at most 3)"}
    assert "Traceback" not in few.stderr
