"""Teaching through ``dmpctl serve`` (``record --all --server``): the scripted teacher stands at
the served robot, the client learns each step while the next one is taught.

The tutorial's task (three steps of the left arm, about 31 s of demonstrations on the wall clock)
is taught through a server running in a thread of this process; the recordings are compared
with the same steps taught in-process, and an in-process run of what was learned must pass the
task's checks."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from dmpctl.errors import DmpctlError
from dmpctl.remote.client import Client, CommandRefused

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_tutorial import tutorial_copy  # noqa: E402


class Serving:
    """``dmpctl serve TASK``'s server in a thread, on a free port."""

    def __init__(self, task_file) -> None:
        from dmpctl.remote.server import Server, ServerConfig
        from dmpctl.task.initial_state import initial_simulation

        self.sim, _ = initial_simulation(task_file)
        self.server = Server(self.sim, ServerConfig(port=0))
        self.url = f"udp://127.0.0.1:{self.server.address[1]}"
        self.thread = threading.Thread(target=self.server.serve, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.stop()
        self.thread.join(timeout=10)


@pytest.mark.slow
def test_a_task_taught_through_the_server_is_learned_while_taught_and_runs(tmp_path) -> None:
    from dmpctl.task.execution import run_task
    from dmpctl.task.loading import load_task
    from dmpctl.task.recording import load
    from dmpctl.task.remote_record import record_on_server
    from dmpctl.task.teaching import record_step, teaching_order

    root = tutorial_copy(tmp_path / "project")
    task_file = load_task(root / "docs" / "tutorial" / "lift_box.yaml")
    order = teaching_order(task_file.task)
    serving = Serving(task_file)
    learned_seen: list = []
    try:
        results, learned = record_on_server(task_file, serving.url, order, learned=learned_seen.append)
        status = Client(serving.url).status()
    finally:
        serving.close()
    assert [(r.recording.arm, r.recording.step) for r in results] == order
    assert sorted((x.learned.arm, x.learned.step) for x in learned) == sorted(order) and learned_seen == learned
    for result in results:
        recording = load(result.path)  # saved as a record of the simulator's is
        assert recording.created_by.endswith("record --server") and recording.state_end is not None
        assert recording.extra["teacher"]["where"] == "server" and recording.extra["teacher"]["lag"]["mean_mm"] < 30
        assert np.allclose(np.diff(recording.t), 1e-3) and recording.duration > 5
    # Learned while the next step was taught: each primitives file was written before the next
    # recording was saved (a learning done after the teaching fails this).
    taught = {(x.learned.arm, x.learned.step): x for x in learned}
    for before, after in itertools.pairwise(order):
        assert taught[before].learned_at < taught[after].taught_at, (taught[before], taught[after])
    assert status["last_error"] == ""
    # The first step starts where an in-process record starts: the same demonstration.
    served = load(results[0].path)
    local = record_step(task_file, *order[0], output=tmp_path / "local.npz").recording
    assert served.n_samples == local.n_samples
    assert np.abs(served.tcp_pos - local.tcp_pos).max() < 1e-5  # float32 storage: ~1e-7 m
    assert np.abs(served.hand_target - local.hand_target).max() < 1e-5
    # What was taught and learned through the server passes the task's own checks.
    run = run_task(task_file, out=tmp_path / "run")
    assert run.succeeded, [(c.name, c.passed, c.detail) for c in run.outcome.checks]


def test_only_a_sequence_from_the_first_step_is_taught_through_a_server(tmp_path) -> None:
    from dmpctl.task.loading import load_task
    from dmpctl.task.remote_record import check_sequence
    from dmpctl.task.teaching import teaching_order

    task_file = load_task(tutorial_copy(tmp_path) / "docs" / "tutorial" / "lift_box.yaml")
    order = teaching_order(task_file.task)
    assert check_sequence(task_file, [order[1], order[0]]) == order[:2]
    with pytest.raises(DmpctlError, match=r"left.place is taught from where left.grasp ended.*--all"):
        check_sequence(task_file, [order[1]])


def test_record_with_a_server_refuses_what_it_cannot_do_in_one_line(tmp_path) -> None:
    task = tutorial_copy(tmp_path) / "docs" / "tutorial" / "lift_box.yaml"
    cases = [(["--arm", "left", "--step", "place", "--server", "udp://127.0.0.1:9"], "cannot be put back"),
             (["--all", "--server", "http://x"], "udp://"),
             (["--all", "--secret-file", str(task)], "--secret-file goes with --server")]
    for args, message in cases:
        done = subprocess.run([sys.executable, "-m", "dmpctl.cli", "record", str(task), *args],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode != 0 and message in done.stderr and "Traceback" not in done.stderr, (args, done.stderr)
    assert not (task.parent / "lift_box" / "recordings").exists()  # nothing was written


def _waypoint(position, duration=0.4, **more) -> dict:
    return {"position": np.asarray(position, float), "duration": duration, **more}


def test_the_scripted_teacher_at_the_robot_drags_records_and_lets_go() -> None:
    from dmpctl.remote.server import Server, ServerConfig
    from dmpctl.sim import Simulation

    sim = Simulation.load()
    server = Server(sim, ServerConfig(port=0))
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        with Client(f"udp://127.0.0.1:{server.address[1]}", timeout=1.0) as robot:
            start = np.asarray(robot.status()["arms"]["left"]["tcp_position"])
            goal = start + [0.0, 0.05, 0.05]
            reply = robot.teach_start("left", {"waypoints": [_waypoint(goal, 0.6, dwell=0.3)], "seed": 3})
            assert robot.status()["arms"]["left"]["command"] == "teach"
            status = robot.wait("left", reply["command_id"], timeout=10)
            data = robot.recording(reply["recording"])
            assert len(data["time"]) == reply["samples"]  # the whole demonstration, nothing after it
            assert np.linalg.norm(data["tcp_position"][-1] - goal) < 0.01  # dragged there by force
            assert data["teacher"]["lag"]["mean_mm"] > 0 and len(data["teacher"]["segments"]) == 1
            assert status["arms"]["left"]["mode"] == "cartesian"  # holds when the teacher is done
            assert np.abs(sim.data.qfrc_applied).max() < 1e-9  # and has let go (to rounding)
            # A stop while the teacher drags: it lets go at once, the arm holds.
            reply = robot.teach_start("left", {"waypoints": [_waypoint(start, 3.0)]})
            time.sleep(0.3)
            stop = robot.stop("left")
            robot.wait("left", stop["command_id"], timeout=10)  # applied (on a loaded machine, not within a fixed 0.1 s)
            assert np.abs(sim.data.qfrc_applied).max() < 1e-9 and robot.status()["arms"]["left"]["command"] == "idle"
            held = np.asarray(robot.status()["arms"]["left"]["tcp_position"])
            time.sleep(0.3)
            assert np.linalg.norm(np.asarray(robot.status()["arms"]["left"]["tcp_position"]) - held) < 2e-3
            # A new demonstration while one runs replaces its teacher, whose force goes with it.
            robot.teach_start("left", {"waypoints": [_waypoint(start + [0.1, 0.0, 0.0], 3.0)]})
            time.sleep(0.5)
            reply = robot.teach_start("left", {"waypoints": [_waypoint(start, 0.5)]})
            robot.wait("left", reply["command_id"], timeout=10)
            assert np.abs(sim.data.qfrc_applied).max() < 1e-9
            refusals = [({"waypoints": []}, "1 to 64 waypoints"),
                        ({"waypoints": [_waypoint(goal)], "hand": 1}, "unknown teacher key 'hand'"),
                        ({"waypoints": [_waypoint(goal, 61.0)]}, "waypoints[0].duration must be a number from"),
                        ({"waypoints": [_waypoint(goal, quaternion=np.array([1.0, 1, 0, 0]))]}, "unit quaternion"),
                        ({"waypoints": [_waypoint(goal, 50.0, dwell=50.0), _waypoint(goal, 50.0)]}, "more than 120 s"),
                        ({"waypoints": [_waypoint(goal)], "seed": -1}, "teacher.seed"),
                        ({"waypoints": [_waypoint(goal[:2])]}, "teacher.waypoints[0].position must be 3 finite numbers"),
                        ({"waypoints": [_waypoint(goal)], "drift": 1.0}, "drift must be a number from 0 to 0.05")]
            for teacher, reason in refusals:
                with pytest.raises(CommandRefused, match=re.escape(reason)):
                    robot.teach_start("left", teacher)
    finally:
        server.stop()
        thread.join(timeout=10)


def test_a_server_of_another_scene_under_the_same_names_is_refused(tmp_path) -> None:
    """A box 2 cm larger under the same name: runs and demonstrations are judged in this process's
    copy of the scene, so the server's fingerprint must match it (names alone do not)."""
    from dmpctl.task.initial_state import load_simulation
    from dmpctl.task.loading import load_task
    from dmpctl.task.remote_record import record_on_server
    from dmpctl.task.remote_run import check_served_scene
    from dmpctl.task.teaching import teaching_order

    root = tutorial_copy(tmp_path / "project")
    task_path = root / "docs" / "tutorial" / "lift_box.yaml"
    task_file = load_task(task_path)
    other = tutorial_copy(tmp_path / "other")
    scene = other / "docs" / "tutorial" / "scene.xml"
    text = scene.read_text()
    assert text.count('size="0.025 0.025 0.025"') == 1
    scene.write_text(text.replace('size="0.025 0.025 0.025"', 'size="0.035 0.035 0.035"'))
    serving = Serving(load_task(other / "docs" / "tutorial" / "lift_box.yaml"))
    try:
        with pytest.raises(DmpctlError, match=r"the server's scene differs from .*scene\.xml"):
            record_on_server(task_file, serving.url, teaching_order(task_file.task))
        status = Client(serving.url).status()
        with pytest.raises(DmpctlError, match=r"the server's scene differs"):  # what run --server checks first
            check_served_scene(task_file, status, load_simulation(task_file))
        check_served_scene(load_task(other / "docs" / "tutorial" / "lift_box.yaml"), status,
                           load_simulation(load_task(other / "docs" / "tutorial" / "lift_box.yaml")))  # its own scene: fine
    finally:
        serving.close()
    assert not (task_path.parent / "lift_box" / "recordings").exists()


@pytest.mark.slow
def test_a_person_teaches_through_the_server_at_the_terminal(tmp_path) -> None:
    """``record --all --server --teacher viewer``: a person at the robot moves the arm (in the
    server's viewer) and answers at this terminal: Enter starts a step, a hand shape's name sets
    the hand, Enter ends it. Here the person only sets the hand (no drag), so each recording is
    the arm held in gravity compensation while the fingers close to the named shape."""
    from dmpctl.task.loading import load_task
    from dmpctl.task.recording import load

    task = tutorial_copy(tmp_path / "project") / "docs" / "tutorial" / "lift_box.yaml"
    task_file = load_task(task)
    serving = Serving(task_file)
    try:
        process = subprocess.Popen([sys.executable, "-m", "dmpctl.cli", "record", str(task), "--all", "--server", serving.url,
                                    "--teacher", "viewer"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
        assert process.stdin is not None and process.stdout is not None
        printed: list[str] = []
        reader = threading.Thread(target=lambda: printed.extend(iter(lambda: process.stdout.read(1), "")), daemon=True)
        reader.start()

        def answer(prompt: str, times: int, line: str) -> None:
            """Once the prompt is printed for the ``times``-th time, type ``line`` and Enter."""
            deadline = time.monotonic() + 60
            while "".join(printed).count(prompt) < times:
                assert time.monotonic() < deadline and process.poll() is None, "".join(printed)
                time.sleep(0.05)
            process.stdin.write(line + "\n")
            process.stdin.flush()

        for k in range(1, 4):  # start, close the hand to 'pinch', end: each step about 1.4 s long
            answer("press Enter to start", k, "")
            time.sleep(0.4)
            answer("Enter ends it", 2 * k - 1, "pinch")
            time.sleep(0.7)
            answer("Enter ends it", 2 * k, "")
            time.sleep(0.3)
        process.wait(timeout=60)
        reader.join(timeout=10)
        out, err = "".join(printed), process.stderr.read()
    finally:
        serving.close()
    assert process.returncode == 0 and "Traceback" not in err, out + err
    pinch = task_file.task.hand_shape("pinch")
    for step in ("grasp", "place", "release"):
        recording = load(task.parent / "lift_box" / "recordings" / f"left-{step}.npz")
        assert recording.extra["teacher"] == {"kind": "person", "where": "server", "server": serving.url}
        assert 0.9 < recording.duration < 4.0, (step, recording.duration, out)  # 1.1 s of answers, and the round trips
        assert np.abs(recording.hand_target[-1] - pinch).max() < 1e-6  # the hand closed as told
        assert np.abs(recording.tcp_pos - recording.tcp_pos[0]).max() < 0.01  # nobody dragged: it stayed
    assert out.count("move the left arm in the server's viewer") == 3
