"""Goals that follow a moved object while a step runs (``goal.follow``), and ``run --nudge``: a
person bumping an object at a simulated time, through forces (``dmpctl.sim.push.Push``).

The shipped place step follows the board: bumped by 3 cm while the eggplant is carried over it,
the eggplant still ends where it was demonstrated on the board, where the same run without
following ends 28 mm off. The shipped grasp follows the eggplant until the hand touches it (after
that the hand's own push moves it): bumped by 3 cm while the hand approaches, it is still grasped;
without following, the hand closes beside it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import SHIPPED_RECORDINGS, copy_shipped_task

from dmpctl.task.recording import load

DMPCTL = [sys.executable, "-m", "dmpctl.cli"]


def _run(task: Path, *args: str) -> tuple[subprocess.CompletedProcess, dict]:
    done = subprocess.run([*DMPCTL, "run", str(task), *args], capture_output=True, text=True, timeout=600)
    directory = task.parent / "cut_eggplant" / "runs" / "latest"
    return done, json.loads((directory / "run.json").read_text()) if (directory / "run.json").exists() else {}


@pytest.mark.parametrize(("nudge", "message"), [
    ("bowl=0.03,0@13", "no object 'bowl'"),
    ("board=0.03@13", "expected --nudge OBJ=DX,DY[,YAWdeg]@T"),
    ("board=0.03,0", "expected --nudge OBJ=DX,DY[,YAWdeg]@T"),
    ("board=0.5,0@13", "at most 20 cm and 90 degrees"),
    ("board=0.03,0,x@13", "expected --nudge"),
    ("board0.03,0@13", "expected --nudge OBJ=DX,DY[,YAWdeg]@T"),
])
def test_a_wrong_nudge_is_one_line(tmp_path, nudge, message) -> None:
    task = copy_shipped_task(tmp_path, recordings=False, primitives=False)
    done = subprocess.run([*DMPCTL, "run", str(task), "--nudge", nudge], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr, done.stderr


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED_RECORDINGS.is_dir(), reason="no shipped recordings")
def test_the_place_follows_a_bumped_board(tmp_path) -> None:
    task = copy_shipped_task(tmp_path / "follow")
    assert "follow: true" in task.read_text()  # the shipped place step follows the board
    done, summary = _run(task, "--nudge", "board=0.03,0@13")
    assert done.returncode == 0 and summary["succeeded"], done.stdout + done.stderr
    (bump,) = summary["nudges"]
    assert bump["body"] == "cutting_board" and bump["began"] == pytest.approx(13.0, abs=2e-3)
    assert 0.02 < bump["moved"]["x"] < 0.035 and abs(bump["moved"]["y"]) < 0.005  # a bump, not a teleport
    place = load(task.parent / "cut_eggplant" / "runs" / "latest" / "left-place_on_board.npz")
    followed = place.extra["followed"]
    assert followed and all(13.0 <= f["time"] <= 13.8 for f in followed)  # replanned while the board moved
    placed = next(c for c in summary["outcome"]["checks"] if c["name"] == "placed on the board")
    assert placed["figures"]["position"] < 0.015, placed
    # the same bump without following: the eggplant lands where the board was
    still = copy_shipped_task(tmp_path / "still")
    still.write_text(still.read_text().replace("        follow: true", "        follow: false"))
    done, summary = _run(still, "--nudge", "board=0.03,0@13")
    placed = next(c for c in summary["outcome"]["checks"] if c["name"] == "placed on the board")
    # 28 mm off: inside the check's 30 mm now the press is taught (an offset's press dragged it further)
    assert placed["figures"]["position"] > 0.025, placed
    assert "followed" not in load(still.parent / "cut_eggplant" / "runs" / "latest" / "left-place_on_board.npz").extra


@pytest.mark.slow
@pytest.mark.skipif(not SHIPPED_RECORDINGS.is_dir(), reason="no shipped recordings")
def test_a_grasp_that_follows_gets_a_bumped_eggplant(tmp_path) -> None:
    task = copy_shipped_task(tmp_path / "follow")
    done, summary = _run(task, "--nudge", "eggplant=0.03,0@6")
    assert done.returncode == 0 and summary["succeeded"], done.stdout + done.stderr
    assert summary["nudges"][0]["moved"]["x"] == pytest.approx(0.03, abs=0.005)
    grasp = load(task.parent / "cut_eggplant" / "runs" / "latest" / "left-grasp_eggplant.npz")
    times = [f["time"] for f in grasp.extra["followed"]]
    assert times and all(6.0 <= t <= 7.0 for t in times), times  # while the eggplant moved, not after
    ended = grasp.extra["follow_ended"]["time"]
    assert max(times) < ended < 11.0  # the hand touched it: no following of its own push
    # the run says so, in its progress line and in run.json
    log = next(e for e in summary["executions"] if e["step"] == "grasp_eggplant")
    assert log["replans"] == len(times) and log["follow_ended"] == {"time": pytest.approx(ended), "object": "eggplant"}
    assert log["largest_moves"] == {"object_mm": pytest.approx(1e3 * max(f["moved"] for f in grasp.extra["followed"])),
                                    "object_deg": pytest.approx(max(f["turned_deg"] for f in grasp.extra["followed"]))}
    line = next(line for line in done.stdout.splitlines() if line.startswith("  left.grasp_eggplant:"))
    assert log["press_n"] > 10.0 and f"from its goal, press {log['press_n']:.1f} N; replanned" in line, line  # the grasp presses (about 20 N)
    assert f"replanned {len(times)}x, each time its goal's object had moved by up to" in line, line
    assert f"its goal follows the eggplant no more from {ended:.3f} s (the hand touches it)" in line, line
    # the same bump with the grasp planned once: the hand closes where the eggplant was
    still = copy_shipped_task(tmp_path / "still")
    text = still.read_text()
    anchor = "        follow: true          # an eggplant bumped on the way"
    assert text.count(anchor) == 1
    still.write_text(text.replace(anchor, "        follow: false         # an eggplant bumped on the way"))
    done, summary = _run(still, "--nudge", "eggplant=0.03,0@6")
    lifted = next(c for c in summary["outcome"]["checks"] if c["name"] == "grasped and lifted")
    assert done.returncode == 1 and not lifted["passed"], lifted


def test_a_nudge_before_the_run_starts_is_refused(tmp_path) -> None:
    """The run starts at 5 s of simulated time (the right hand takes hold of the knife first);
    a bump at 4.99 s is refused, one at 5 s (the start, to rounding) is not."""
    task = copy_shipped_task(tmp_path)
    done = subprocess.run([*DMPCTL, "run", str(task), "--nudge", "eggplant=0.03,0@4.99"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert "--nudge 'eggplant=0.03,0@4.99': the run starts at 5.0 s of simulated time" in done.stderr and "--place" in done.stderr
    from dmpctl.task.execution import run_task
    from dmpctl.task.loading import load_task

    result = run_task(load_task(task), nudge=["board=0.01,0@5"], out=tmp_path / "out")
    assert result.nudges[0]["began"] is not None and result.nudges[0]["began"] == pytest.approx(5.0, abs=2e-3)
