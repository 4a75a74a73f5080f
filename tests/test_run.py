"""dmpctl run: the whole task on the simulator, waits, executed recordings, determinism, Ctrl-C, CLI errors."""

from __future__ import annotations

import hashlib
import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dmpctl.cli import app
from dmpctl.task.loading import load_task
from dmpctl.task.recording import load

pytestmark = pytest.mark.slow  # whole task runs or a simulated teaching (deselect: -m 'not slow')

REPO = Path(__file__).resolve().parents[1]
TASK = REPO / "tasks" / "cut_eggplant.yaml"
#: A placement the IK accepts (eggplant turned -38°, board moved 15 cm), drawn by --randomize --seed 1.
SEED = 1



@pytest.fixture(scope="module")
def full_run(shipped_run):
    """The session's one run of the whole task at the task's speed (2x) through the CLI."""
    return shipped_run, shipped_run.directory


def test_full_run_prints_steps_and_outcome_and_exit_code_follows_it(full_run) -> None:
    run, directory = full_run
    assert "Traceback" not in run.output
    summary = json.loads((directory / "run.json").read_text())
    assert run.completed.returncode == (0 if summary["succeeded"] else 1), run.output
    cuts = [e for e in summary["executions"] if e["step"] == "cut"]
    assert 1 <= len(cuts) <= 8 and "right.cut [1, at most 8]" in run.output  # repeated until the cut is through
    assert f"right.cut: {len(cuts)} execution(s) until 'cut through' held" in run.output
    assert ("task succeeded" if summary["succeeded"] else "task FAILED") in run.output
    for name in ("grasped and lifted", "placed on the board", "held still during the cut", "cut through",
                 "knife still in hand", "eggplant left on the board", "arms at the final posture", "no safety stop"):
        assert name in run.output
    assert summary["speed"] is None and summary["stop"] is None


def test_the_task_succeeds_at_the_demonstrated_placement_at_2x(full_run) -> None:
    run, directory = full_run
    summary = json.loads((directory / "run.json").read_text())
    assert summary["succeeded"] and run.completed.returncode == 0, run.output


def test_the_task_succeeds_at_the_demonstrated_placement_at_1x(task_copy, tmp_path) -> None:
    from dmpctl.task.execution import run_task

    result = run_task(load_task(task_copy), speed=1.0, out=tmp_path / "run")
    assert result.succeeded, result.outcome.table()
    # as slow as taught: every execution lasts as long as its demonstration (about 61 s in all)
    for e in result.executions:
        demo = load(task_copy.parent.parent / "recordings" / "cut_eggplant" / f"{e.arm}-{e.step}.npz")
        assert e.end - e.start == pytest.approx(demo.duration, abs=2e-3), e.label


#: Eggplant and board moved by up to 10 cm, the eggplant turned by up to 45° (the issue's target:
#: at least eight such placements succeed at 2x); the same ones as bench/bench_task.py's first eight.
# the extremes of the eight placements the suite ran before (rotated both ways, the board alone,
# both moved); the bench (bench/bench_task.py --random 50) covers many more, docs/cut_eggplant.md
MOVED = [
    ("eggplant=0.45,0.25,-20deg",),
    ("eggplant=0.55,0.22,20deg",),
    ("board=0.55,-0.12,10deg",),
    ("eggplant=0.60,0.26,-45deg", "board=0.65,-0.05,0deg"),
]


def _run_placed(task_path: str, place: tuple[str, ...], out: str) -> tuple[bool, str]:
    from dmpctl.task.execution import run_task

    result = run_task(load_task(task_path), place=list(place), out=out)
    return result.succeeded, result.outcome.table()


def test_the_task_succeeds_at_four_moved_placements_at_2x(task_copy, tmp_path) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from dmpctl.task.staleness import load_learned

    load_learned(load_task(task_copy))  # learn once, before the workers read the primitives
    # two processes (CI has two cores); spawned, so no worker inherits a GL context of earlier tests
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        outcomes = list(pool.map(_run_placed, [str(task_copy)] * len(MOVED), MOVED,
                                 [str(tmp_path / f"run{k}") for k in range(len(MOVED))]))
    failed = [f"{' '.join(place)}:\n{table}" for place, (ok, table) in zip(MOVED, outcomes) if not ok]
    assert not failed, "\n".join(failed)


def test_every_execution_is_recorded_like_a_demonstration(full_run) -> None:
    run, directory = full_run
    task_copy = run.task
    from dmpctl.viz.figures import execution_path, load_execution

    task_file = load_task(task_copy)
    names = sorted(p.name for p in directory.glob("*.npz"))
    summary = json.loads((directory / "run.json").read_text())
    strokes = sum(e["step"] == "cut" for e in summary["executions"])
    cut_files = ["right-cut.npz"] + [f"right-cut-{k}.npz" for k in range(2, strokes + 1)]
    assert names == sorted(["left-grasp_eggplant.npz", "left-place_on_board.npz", "left-release.npz", "left-final.npz",
                            "right-position_knife.npz", *cut_files, "right-final.npz"])
    assert sorted(e["path"] for e in summary["executions"]) == names
    assert execution_path(task_file, "right", "cut", 2) == directory / "right-cut-2.npz"
    cuts = load_execution(task_file, "right", "cut")
    assert len(cuts) == strokes
    demo = load(task_file.recording_path("right", "cut"))
    for cut in cuts:
        assert cut.source == "executed" and cut.object_names == demo.object_names
        assert cut.state_start.shape == demo.state_start.shape
        # 2x: an execution lasts half the demonstration (rounded to whole ms)
        assert cut.duration == pytest.approx(demo.duration / 2.0, abs=1e-3)
    assert not list(directory.parent.glob(".*staging*"))


def test_waits_are_honoured(full_run) -> None:
    _, directory = full_run

    def span(name: str) -> tuple[float, float]:
        rec = load(directory / name)
        start = rec.extra["sim_time_start"]
        return start, start + rec.duration

    summary = json.loads((directory / "run.json").read_text())
    place = span("left-place_on_board.npz")
    cuts = [span(e["path"]) for e in summary["executions"] if e["step"] == "cut"]
    release = span("left-release.npz")
    knife = span("right-position_knife.npz")
    assert cuts[0][0] > place[1]  # the cut starts only after the eggplant is placed
    assert cuts[0][0] > knife[1]  # ... and after the arm's previous step
    assert all(later[0] > earlier[1] for earlier, later in itertools.pairwise(cuts))  # repeats in a row
    assert release[0] > cuts[-1][1]  # the left hand lets go after the last stroke
    waits = {e["step"]: e for e in summary["executions"] if e["waited_from"] is not None}
    assert set(waits) == {"cut", "release"}
    # meanwhile the left hand held the eggplant: from the end of the place step to the start of
    # the release (the three strokes in between) the eggplant stayed where the hand held it
    placed, released = load(directory / "left-place_on_board.npz"), load(directory / "left-release.npz")

    def in_hand(rec, k: int) -> np.ndarray:
        from dmpctl.maths import matrix_from_quat

        return matrix_from_quat(rec.tcp_quat[k]).T @ (rec.object_pose("eggplant")[k, :3] - rec.tcp_pos[k])

    assert released.extra["sim_time_start"] > placed.extra["sim_time_start"] + placed.duration + 3.0  # a real wait
    assert np.linalg.norm(in_hand(released, 0) - in_hand(placed, -1)) < 0.005


def _digest(directory: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(directory.glob("*.npz"))}


def _arrays(directory: Path) -> dict[str, np.ndarray]:
    out = {}
    for path in sorted(directory.glob("*.npz")):
        rec = load(path)
        for field in ("t", "arm_q", "hand_q", "tcp_pos", "tcp_quat", "objects", "state_start", "state_end"):
            out[f"{path.name}:{field}"] = getattr(rec, field)
    return out


def test_ctrl_c_leaves_no_partial_file_and_same_seed_gives_same_run(task_copy, tmp_path) -> None:
    from dmpctl.task.execution import run_task

    task_file = load_task(task_copy)
    first = tmp_path / "first"
    seen = {"start": 0, "ticks": 0}
    result = run_task(task_file, speed=4.0, randomize_seed=SEED, out=first,
                      on_start=lambda sim: seen.update(start=seen["start"] + 1),
                      on_tick=lambda sim: seen.update(ticks=seen["ticks"] + 1))
    assert seen["start"] == 1 and seen["ticks"] == round(result.simulated_seconds * 1000)
    before = _digest(first)
    assert result.stop is None and len(before) == len(result.executions) >= 7  # at 4x with this seed the task runs to its end

    def interrupt(log) -> None:
        if len(list(first.parent.glob(".first.*.staging/*.npz"))) >= 2:
            raise KeyboardInterrupt  # two recordings are staged already

    with pytest.raises(KeyboardInterrupt):
        run_task(task_file, speed=4.0, randomize_seed=SEED, out=first, progress=interrupt)
    assert _digest(first) == before  # the previous run is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["first"]  # no staging folder, no temp file
    assert not [p for p in first.iterdir() if p.name.startswith(".")]

    second = tmp_path / "second"
    again = run_task(task_file, speed=4.0, randomize_seed=SEED, out=second)  # the next command works
    a, b = _arrays(first), _arrays(second)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert [(e.arm, e.step, e.start, e.end) for e in again.executions] == [(e.arm, e.step, e.start, e.end) for e in result.executions]
    assert result.placements == again.placements and set(result.placements) == {"eggplant", "board"}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--place", "eggplant=0.55,-0.05,0deg"], "eggplant and board would overlap on the table"),
        (["--place", "board=0.80,-0.35,0deg"], "the goal of left.place_on_board"),
        (["--place", "eggplant=0.95,0.2"], "outside the task's workspace"),
        (["--place", "egg=0.5,0.2"], "unknown object 'egg'"),
        (["--speed", "0"], "--speed 0"),
        (["--seed", "3"], "--seed goes with --randomize"),
    ],
)
def test_cli_refusals_are_one_line(task_copy, args, message) -> None:
    result = CliRunner().invoke(app, ["run", str(task_copy), *args])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and message in lines[0], result.output
    assert "Traceback" not in result.output


def test_each_execution_records_the_cut_depth_after_it(full_run) -> None:
    """What a study of strokes reads (dmpctl eval's cut_depth columns): the depth of the cut
    after each execution, 0 before the first stroke, the full 40 mm once it is through."""
    _, directory = full_run
    depth = {p.stem: load(p).extra["cut_depth"] for p in directory.glob("*.npz")}
    assert depth["right-position_knife"] == 0.0 and depth["left-grasp_eggplant"] == 0.0
    strokes = [depth[stem] for stem in sorted(depth) if stem.startswith("right-cut")]
    assert strokes == sorted(strokes) and strokes[-1] == pytest.approx(0.04, abs=1e-9)
    assert depth["left-final"] == strokes[-1]


def test_a_release_that_only_opens_the_hand_carries_the_eggplant_away(tmp_path) -> None:
    """The eggplant ends wedged between the middle and ring fingers of the left hand; opening the
    hand (all joints 0) leaves it squeezed there by the fingers' abduction, and the hand lifts it off
    the board (measured: 19 cm, the arm at its final posture carrying it). The shipped release
    spreads the fingers (``let_go``) and the eggplant stays on the board, which its check says."""
    from conftest import copy_shipped_task

    from dmpctl.task.execution import run_task

    task = copy_shipped_task(tmp_path)
    text = task.read_text()
    assert text.count("hand: let_go,") == 1
    task.write_text(text.replace("hand: let_go,", "hand: open,"))
    for step in ("release", "final"):  # taught again with the hand only opening
        done = CliRunner().invoke(app, ["record", str(task), "--arm", "left", "--step", step, "--force"])
        assert done.exit_code == 0, done.output
    result = run_task(load_task(task), out=tmp_path / "out")
    assert result.outcome is not None and not result.succeeded
    failed = [c.name for c in result.outcome.checks if not c.passed]
    assert failed == ["eggplant left on the board"], result.outcome.table()
    final = load(tmp_path / "out" / "left-final.npz")
    board_top = final.object_pose("board")[-1, 2] + 0.01
    assert final.object_pose("eggplant")[-1, 2] - board_top > 0.1  # carried away in the open hand
