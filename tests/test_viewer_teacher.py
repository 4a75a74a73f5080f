"""dmpctl record --teacher viewer, for real: the MuJoCo viewer in a window on Xvfb, driven with the
mouse and keyboard the way a person teaches (xdotool: real X input events, nothing written into
the simulation by the test), then the recorded step is learned and run.

The viewer opens on the teaching view, the taught hand's palm at the centre of the window
(dmpctl.task.viewer_teacher). The test double-clicks there to select the hand, holds Ctrl and
right-drags up and to the left (the robot's centre: -y in the world) so MuJoCo's perturbation
pulls the hand, lets go, and presses Enter after a 7 s demonstration.

Skipped without Xvfb or xdotool (Debian: apt-get install xvfb xdotool; .ci/run installs them) or
when the X server cannot give an OpenGL window. About 15 s.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from conftest import REPO_ROOT

from dmpctl.task.recording import load

DMPCTL = [sys.executable, "-m", "dmpctl.cli"]  # the dmpctl command

# One step of the left arm in free space, taught in the viewer (no teach.waypoints).
TASK = """\
version: 1
name: reach
scene:
  objects:
    eggplant: {body: eggplant}
    board: {body: cutting_board}
initial_posture:
  left: {hand: open}
  right: {hand: open}
arms:
  left:
    - name: up
      goal: {frame: world}
"""

DEMONSTRATION_S = 7.0  # wall time from the first drag to Enter (the paper's demonstrations take 10-18 s; 7 s keeps CI short)
DRAG_PX = (-60, -40)  # the pointer's way while Ctrl + right button are held: left and up
HOME_LEFT_TCP = np.array([0.600, 0.200, 0.900])  # the left TCP in the 'home' keyframe (m)

# Opens a hidden GLFW window, as the viewer will (glfw comes with mujoco's viewer).
GL_PROBE = """\
import glfw
glfw.ERROR_REPORTING = "raise"
glfw.init()
glfw.window_hint(glfw.VISIBLE, glfw.FALSE)
glfw.create_window(32, 32, "probe", None, None)
glfw.terminate()
"""


def _start_xvfb() -> tuple[subprocess.Popen, str]:
    """Xvfb on a free display it picks itself (-displayfd)."""
    read, write = os.pipe()
    server = subprocess.Popen(["Xvfb", "-displayfd", str(write), "-screen", "0", "800x600x24", "-nolisten", "tcp"],
                              pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    os.close(write)
    number, deadline = b"", time.monotonic() + 10.0
    with os.fdopen(read, "rb", buffering=0) as pipe:
        while not number.endswith(b"\n") and time.monotonic() < deadline:
            ready, _, _ = select.select([pipe], [], [], 0.2)
            if ready:
                chunk = pipe.read(16)
                if not chunk:
                    break
                number += chunk
    if not number.strip().isdigit():
        server.kill()
        _, err = server.communicate()
        pytest.skip(f"Xvfb did not start: {err.decode(errors='replace').strip()[-300:]}")
    return server, f":{number.decode().strip()}"


@pytest.fixture
def display():
    if shutil.which("Xvfb") is None or shutil.which("xdotool") is None:
        pytest.skip("needs Xvfb and xdotool (Debian: apt-get install xvfb xdotool)")
    server, name = _start_xvfb()
    try:
        env = {**os.environ, "DISPLAY": name, "MUJOCO_GL": "glfw", "PYTHONPATH": str(REPO_ROOT)}
        env.pop("WAYLAND_DISPLAY", None)
        probe = subprocess.run([sys.executable, "-c", GL_PROBE], env=env, capture_output=True, text=True, timeout=30)
        if probe.returncode != 0:
            pytest.skip(f"no OpenGL window on Xvfb: {(probe.stderr.strip().splitlines() or ['?'])[-1]}")
        yield env
    finally:
        server.terminate()
        try:
            server.wait(timeout=5)
        except subprocess.TimeoutExpired:
            server.kill()


class _Output:
    """A child's stdout, read line by line on a thread; ``wait_for`` a line containing a text."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._read, args=(process,), daemon=True)
        self._thread.start()

    def _read(self, process: subprocess.Popen) -> None:
        for line in process.stdout:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._changed.notify_all()

    def wait_for(self, text: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                found = [line for line in self.lines if text in line]
                if found:
                    return found[0]
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no line with {text!r} within {timeout} s; output:\n{self.text}")
                self._changed.wait(left)

    @property
    def text(self) -> str:
        return "\n".join(self.lines)


def test_a_person_teaches_a_step_in_the_viewer_with_the_mouse(display: dict[str, str], tmp_path: Path) -> None:
    env = display
    task = tmp_path / "reach.yaml"
    task.write_text(TASK)

    def xdo(*args: object, timeout: float = 10.0) -> str:
        return subprocess.run(["xdotool", *map(str, args)], env=env, capture_output=True, text=True,
                              timeout=timeout, check=True).stdout

    record = subprocess.Popen([*DMPCTL, "record", str(task), "--arm", "left", "--step", "up", "--teacher", "viewer"],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
    output = _Output(record)
    try:
        window = xdo("search", "--sync", "--name", "^MuJoCo", timeout=30).split()[0]
        output.wait_for("teaching left.up in the viewer", timeout=30)  # printed once the teaching view is set
        time.sleep(0.5)  # a frame drawn from the teaching view
        geometry = dict(line.split("=") for line in xdo("getwindowgeometry", "--shell", window).split())
        cx, cy = int(geometry["WIDTH"]) // 2, int(geometry["HEIGHT"]) // 2

        # select the hand: double-click where the palm is drawn, the centre of the view (again if
        # a slow software-rendered frame split the two clicks, as a person would)
        xdo("mousemove", "--window", window, cx, cy)
        for _ in range(5):
            xdo("click", "--repeat", 2, "--delay", 80, 1)
            try:
                selected = output.wait_for("selected ", timeout=2.0)
                break
            except AssertionError:
                continue
        else:
            raise AssertionError(f"five double-clicks selected nothing; output:\n{output.text}")
        assert selected.startswith("selected left_hand"), output.text

        # pull it: Ctrl + right-drag over 1.5 s, hold 1.5 s, let go
        xdo("keydown", "Control_L")
        xdo("mousedown", 3)
        began = time.monotonic()
        steps = 30
        for k in range(1, steps + 1):
            xdo("mousemove", "--window", window, cx + DRAG_PX[0] * k // steps, cy + DRAG_PX[1] * k // steps)
            time.sleep(1.5 / steps)
        assert "dragging left_hand" in output.wait_for("recording left.up", timeout=5)  # the drag started it
        time.sleep(1.5)
        xdo("mouseup", 3)
        xdo("keyup", "Control_L")

        # let the demonstration run its 7 s, then finish it with Enter
        time.sleep(max(0.0, DEMONSTRATION_S - (time.monotonic() - began)))
        xdo("key", "Return")
        record.wait(timeout=30)
    finally:
        if record.poll() is None:
            record.kill()
            record.wait()
        output._thread.join(timeout=5)
    assert record.returncode == 0, output.text
    assert "finished left.up" in output.text and "left.up: " in output.text, output.text

    rec = load(tmp_path / "reach" / "recordings" / "left-up.npz", expect_task="reach", expect_step="up", expect_arm="left")
    assert rec.created_by.endswith("record --teacher viewer")
    assert rec.extra["teacher"]["kind"] == "viewer" and rec.extra["teacher"]["person"] is True
    assert rec.extra["teacher"]["dragged"] == ["left_hand"]
    assert 2.5 <= rec.duration <= 12.0, output.text  # 7 s at real time; less when the machine lags
    # the scene waited for the person: the demonstration starts where the step starts
    assert np.linalg.norm(rec.tcp_pos[0] - HOME_LEFT_TCP) < 0.002
    # the drag moved the hand, the way the pointer went: towards the robot's centre (-y) and up
    moved = rec.tcp_pos[-1] - rec.tcp_pos[0]
    assert np.linalg.norm(moved) > 0.04, moved
    assert moved[1] < -0.03 and moved[2] > 0.02, moved
    assert rec.extra["safety_events"] == []
    assert "undone while teaching" not in output.text  # the viewer changed nothing but the forces
    print(output.text, f"\nTCP moved {np.round(moved * 100, 1)} cm in {rec.duration:.1f} s", sep="\n")

    learned = subprocess.run([*DMPCTL, "learn", str(task)], env=env, capture_output=True, text=True, timeout=60)
    assert learned.returncode == 0, learned.stdout + learned.stderr
    ran = subprocess.run([*DMPCTL, "run", str(task)], env=env, capture_output=True, text=True, timeout=60)
    run_dir = tmp_path / "reach" / "runs" / "latest"
    assert (run_dir / "run.json").exists(), ran.stdout + ran.stderr
    log = json.loads((run_dir / "run.json").read_text())
    assert [(e["arm"], e["step"]) for e in log["executions"]] == [("left", "up")], ran.stdout
    assert log["stop"] is None, ran.stdout + ran.stderr
    executed = load(run_dir / log["executions"][0]["path"])
    assert np.linalg.norm(executed.tcp_pos[-1] - rec.tcp_pos[-1]) < 0.03, (executed.tcp_pos[-1], rec.tcp_pos[-1])

def test_dmpctl_serve_shows_the_served_robot_in_the_viewer(display: dict[str, str]) -> None:
    """``serve --viewer``: a MuJoCo window on the display while the server runs at 1 kHz; a command
    over UDP moves the arm there; the server stops on time and closes the window."""
    import socket

    from dmpctl.remote.client import Client

    env = display
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    served = subprocess.Popen([*DMPCTL, "serve", "--viewer", "--port", str(port), "--seconds", "12"], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        window = subprocess.run(["xdotool", "search", "--sync", "--name", "^MuJoCo"], env=env, capture_output=True,
                                text=True, timeout=30, check=True).stdout.split()[0]
        assert window
        with Client(f"udp://127.0.0.1:{port}", timeout=0.5, retries=40) as robot:
            start = robot.status()["arms"]["right"]
            goal = np.asarray(start["tcp_position"]) + [0.0, 0.0, 0.05]
            robot.wait("right", robot.cartesian_posture("right", goal, start["tcp_quaternion"], duration=0.5)["command_id"], timeout=10)
            time.sleep(0.3)
            assert np.linalg.norm(np.asarray(robot.status()["arms"]["right"]["tcp_position"]) - goal) < 0.01
        out, err = served.communicate(timeout=60)
    finally:
        if served.poll() is None:
            served.kill()
            served.wait()
    assert served.returncode == 0 and "Traceback" not in err, err
    assert "serving the simulated Darias" in out and "stopped after 12.0 s" in err, (out, err)


pytestmark = pytest.mark.slow  # whole task runs or a simulated teaching (deselect: -m 'not slow')
