"""dmpctl record: a taught step's recording, chaining across steps and arms, determinism, Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from conftest import REPO_ROOT

from dmpctl.errors import DmpctlError
from dmpctl.task.loading import load_task
from dmpctl.task.recording import load
from dmpctl.task.teaching import predecessor, record_steps, teaching_order

pytestmark = pytest.mark.slow  # whole task runs or a simulated teaching (deselect: -m 'not slow')

# Two short steps (10 s each, the shortest demonstration the schema allows) in free space: the
# left hand moves over the table, then the right one, which waits for it.
TASK = """\
version: 1
name: wave
scene:
  objects:
    eggplant: {body: eggplant}
    board: {body: cutting_board}
initial_posture:
  left: {hand: open}
  right: {hand: open}
hand_shapes:
  half: {thumb: [0.2, 0.5, 0.3], index: 0.4, middle: 0.4, ring: 0.4, little: 0.4}
teacher: {seed: 3}
arms:
  left:
    - name: up
      goal: {frame: world}
      teach:
        waypoints:
          - {position: [0.58, 0.22, 0.98], hand: half, duration: 5.0, dwell: 0.5}
          - {position: [0.62, 0.18, 1.00], duration: 4.0, dwell: 0.5}
  right:
    - name: over
      wait_for: [up]
      goal: {frame: board}
      teach:
        waypoints:
          - {position: [0.05, -0.12, 0.25], duration: 5.0, dwell: 0.5}
          - {position: [0.05, -0.10, 0.22], duration: 4.0, dwell: 0.5}
"""


def _task(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "wave.yaml"
    path.write_text(TASK)
    return path


@pytest.fixture(scope="module")
def taught(tmp_path_factory) -> Path:
    path = _task(tmp_path_factory.mktemp("taught"))
    record_steps(load_task(path), teaching_order(load_task(path).task))
    return path


def test_order_follows_the_waits() -> None:
    task = load_task(REPO_ROOT / "tasks" / "cut_eggplant.yaml").task
    order = teaching_order(task)
    assert order.index(("left", "place_on_board")) < order.index(("right", "cut"))
    assert order.index(("right", "cut")) < order.index(("left", "release"))
    assert order[0] == ("left", "grasp_eggplant") and len(order) == sum(len(task.steps(s)) for s in ("left", "right"))
    assert predecessor(task, "right", "position_knife") == ("left", "place_on_board")
    assert predecessor(task, "left", "grasp_eggplant") is None


def test_a_taught_step_records_what_the_format_promises(taught: Path) -> None:
    task_file = load_task(taught)
    rec = load(task_file.recording_path("left", "up"), expect_task="wave", expect_step="up", expect_arm="left")
    assert 10.0 * 0.98 <= rec.duration <= 18.0 and rec.rate_hz == 1000.0
    assert np.allclose(np.diff(rec.t), 1e-3)
    assert rec.object_names == ("eggplant", "board") and rec.source == "simulated"
    # the hand went where the teacher dragged it (within the drift and the lag) ...
    assert np.linalg.norm(rec.tcp_pos[-1] - [0.62, 0.18, 1.00]) < 0.01
    # ... and closed by its command
    assert np.abs(rec.hand_q[-1, 1::3] - [0.5, 0.4, 0.4, 0.4, 0.4]).max() < 0.05
    lag = rec.extra["teacher"]["lag"]
    assert lag["mean_mm"] < 5.0 and lag["max_mm"] < 15.0  # measured: see the report
    assert rec.extra["safety_events"] == [] and rec.state_spec == 32767
    from dmpctl.sim import Simulation
    from dmpctl.task.recorder import applied_force_slices

    for part in applied_force_slices(Simulation.load().model):
        assert not rec.state_end[part].any()  # the teacher let go at the last sample


def test_the_next_step_starts_exactly_where_the_previous_ended(taught: Path) -> None:
    task_file = load_task(taught)
    first = load(task_file.recording_path("left", "up"))
    second = load(task_file.recording_path("right", "over"))
    assert second.state_start.tobytes() == first.state_end.tobytes()
    # the left arm held still meanwhile: the right arm's step starts with the left where it ended
    from dmpctl.sim import Simulation

    sim = Simulation.load(keyframe=None)
    sim.set_state(second.state_start)
    left_tcp, _ = sim.tcp_pose("left")
    assert np.linalg.norm(left_tcp - first.tcp_pos[-1]) < 1e-4
    assert second.extra["started_from"] == "left.up"
    # the right arm's waypoints were placed relative to the board's tracked pose
    board = second.object_pose("board")[0]
    assert np.linalg.norm(second.tcp_pos[-1] - (board[:3] + [0.05, -0.10, 0.22])) < 0.01


def test_same_seed_same_recording_other_seed_another(taught: Path, tmp_path: Path) -> None:
    again = load_task(_task(tmp_path / "again"))
    record_steps(again, [("left", "up")])
    a = load(load_task(taught).recording_path("left", "up"))
    b = load(again.recording_path("left", "up"))
    for name in ("t", "arm_q", "hand_q", "tcp_pos", "tcp_quat", "objects", "state_end"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    other = load_task(_task(tmp_path / "other"))
    record_steps(other, [("left", "up")], seed=4)
    c = load(other.recording_path("left", "up"))
    assert c.n_samples != a.n_samples or not np.array_equal(c.tcp_pos, a.tcp_pos)


def test_a_step_needs_its_predecessor_and_existing_files_need_force(taught: Path, tmp_path: Path) -> None:
    fresh = load_task(_task(tmp_path / "fresh"))
    with pytest.raises(DmpctlError, match=r"right\.over is taught from where left\.up ended.*record left\.up first"):
        record_steps(fresh, [("right", "over")])
    with pytest.raises(DmpctlError, match="recordings exist already.*--force"):
        record_steps(load_task(taught), [("left", "up")])


def _cli(*args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    # SIGINT back to its default in the child: a test run started in the background (``cmd &``
    # in a script) ignores it, a child inherits that, and Python then installs no
    # KeyboardInterrupt handler (the signal would do nothing)
    kwargs.setdefault("preexec_fn", lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    return subprocess.Popen([sys.executable, "-m", "dmpctl.cli", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def test_ctrl_c_leaves_whole_files_only_and_the_next_command_works(tmp_path: Path) -> None:
    path = _task(tmp_path)
    task_file = load_task(path)
    first, second = task_file.recording_path("left", "up"), task_file.recording_path("right", "over")
    process = _cli("record", str(path), "--all")
    deadline = time.monotonic() + 120
    while not first.exists() and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.05)
    assert first.exists(), process.communicate()
    time.sleep(0.3)  # in the middle of the second step
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, (out, err)
    assert "interrupted" in err and "Traceback" not in err
    assert "left.up:" in out
    assert not second.exists()
    assert [p.name for p in first.parent.iterdir()] == [first.name]  # no temporary file left
    load(first, expect_step="up")  # whole
    resumed = _cli("record", str(path), "--arm", "right", "--step", "over")
    out, err = resumed.communicate(timeout=120)
    assert resumed.returncode == 0, err
    assert load(second).state_start.tobytes() == load(first).state_end.tobytes()


def test_viewer_without_a_display_is_one_clear_line(tmp_path: Path) -> None:
    process = _cli("record", str(_task(tmp_path)), "--all", "--teacher", "viewer")
    out, err = process.communicate(timeout=60)
    assert process.returncode == 2
    assert err.strip().count("\n") == 0 and "needs a display" in err and "--teacher scripted" in err


def test_command_line_mistakes(tmp_path: Path) -> None:
    path = str(_task(tmp_path))
    for args, message in ((("--arm", "left"), "either --arm ARM --step NAME, or --all"),
                          (("--arm", "left", "--step", "down"), "no such step of the left arm (known: up)"),
                          (("--arm", "middle", "--step", "up"), "--arm 'middle'")):
        process = _cli("record", path, *args)
        out, err = process.communicate(timeout=60)
        assert process.returncode == 2 and message in err, err
