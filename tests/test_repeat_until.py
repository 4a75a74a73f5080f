"""``repeat: {until: CHECK, max: N}``: a step repeated until one of the task's checks holds.

The scheduler drops a step's remaining repeats once its check holds (and the other arm's waits
for it are released); the task file names the check (a wrong name is refused at its line); the
shipped cut without its taught press (the blade aiming where it went) needs 4 strokes to cut
through, which ``max: 8`` allows and ``max: 2`` does not (the run then fails by its check)."""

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
    cases = {"{until: cut thru}": r"arms\.right\[1\]\.repeat\.until: no check named 'cut thru' \(the task's checks: .*cut through.*\); "
                                   r"did you mean 'cut through'\?",
             "{untill: cut through}": r"arms\.right\[1\]\.repeat\.untill: unknown key 'untill' \(expected: until, max\); did you mean 'until'\?",
             "{until: cut through, max: 21}": r"arms\.right\[1\]\.repeat\.max: must be <= 20, got 21",
             "0": r"arms\.right\[1\]\.repeat: must be >= 1, got 0"}
    for value, message in cases.items():
        path = tmp_path / "task.yaml"
        path.write_text(text.replace("repeat: {until: cut through, max: 8}", f"repeat: {value}"))
        with pytest.raises(TaskFileError, match=rf"{re.escape(str(path))}:{line}: {message}") as raised:
            load_task(path)
        assert "missing required key" not in str(raised.value)  # a misspelt until is said once, by its suggestion


def _run_with(root: Path, offset: float, repeat: str) -> tuple[subprocess.CompletedProcess, dict]:
    """The shipped task without its taught forces (``forces: none``: the blade aims where it went)
    but with the hand-tuned presses of before (grasp and place 1 cm down, a user's correction),
    the blade aiming ``offset`` lower, the cut repeated as ``repeat`` says."""
    task = copy_shipped_task(root)
    text = task.read_text()
    assert "\n    forces: path" in text and text.count("      goal:\n") >= 3
    text = text.replace("\n    forces: path", "\n    forces: none")
    for step, z in (("grasp_eggplant", -0.01), ("place_on_board", -0.01), ("cut", offset)):
        head = f"    - name: {step}\n"
        start = text.index(head)
        goal = text.index("      goal:\n", start) + len("      goal:\n")
        text = text[:goal] + f"        offset: {{position: [0.0, 0.0, {z}]}}\n" + text[goal:]
    task.write_text(text.replace("repeat: {until: cut through, max: 8}", f"repeat: {repeat}"))
    done = subprocess.run([sys.executable, "-m", "dmpctl.cli", "run", str(task), "--speed", "2"],
                          capture_output=True, text=True, timeout=600)
    summary = json.loads((root / "tasks" / "cut_eggplant" / "runs" / "latest" / "run.json").read_text())
    return done, summary


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED_RECORDINGS.is_dir(), reason="no shipped recordings")
def test_the_cut_is_repeated_until_it_is_through(tmp_path) -> None:
    done, summary = _run_with(tmp_path / "until", 0.0, "{until: cut through, max: 8}")
    assert done.returncode == 0, done.stdout + done.stderr
    cuts = [e for e in summary["executions"] if e["step"] == "cut"]
    assert 2 <= len(cuts) <= 8 and [e["repeat"] for e in cuts] == list(range(1, len(cuts) + 1))
    assert [e["until"]["held"] for e in cuts] == [False] * (len(cuts) - 1) + [True]
    depths = [e["until"]["figures"]["depth"] for e in cuts]
    assert depths == sorted(depths) and depths[-1] == pytest.approx(0.04, abs=1e-3)  # each stroke cuts deeper
    assert summary["repeated_until"] == {"right.cut": f"{len(cuts)} execution(s) until 'cut through' held"}
    assert f"right.cut: {len(cuts)} execution(s) until 'cut through' held" in done.stdout
    assert summary["succeeded"]
    # the same cut with at most 2 strokes does not get through (measured: it takes 4): the run fails by its check
    few, few_summary = _run_with(tmp_path / "two", 0.0, "{until: cut through, max: 2}")
    assert few.returncode != 0 and not few_summary["succeeded"]
    assert len([e for e in few_summary["executions"] if e["step"] == "cut"]) == 2
    assert few_summary["repeated_until"] == {"right.cut": "'cut through' did not hold after 2 execution(s) (at most 2)"}
    assert "Traceback" not in few.stderr


def test_an_interrupted_stroke_is_labelled_as_a_repeat_until() -> None:
    """A stroke stopped before its check is judged (a safety stop, the deadline) keeps the label
    of a step repeated until a check holds: '[5, at most 8]', not a fixed count's '[5/8]'."""
    from dmpctl.task.runlog import ExecutionLog

    def log(**given) -> ExecutionLog:
        return ExecutionLog(arm="right", step="cut", repeat=5, repeats=8, start=0.0, end=1.0, waited_from=None,
                            goal_position=[0.0] * 3, goal_quaternion=[1.0, 0.0, 0.0, 0.0], **given)

    assert log(repeats_until=True).label == "right.cut [5, at most 8]"
    assert log().label == "right.cut [5/8]"
