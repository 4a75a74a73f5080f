"""Motion capture of the objects (the paper's OptiTrack) and the command queue from a thread."""

from __future__ import annotations

import threading
from concurrent.futures import Future

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from dmpctl.sim import GravityCompensation, MotionCaptureSettings, Simulation, Stop  # noqa: E402


def test_motion_capture_reports_the_board_and_eggplant_poses():
    sim = Simulation.load()
    sim.run(0.05)
    for body in ("cutting_board", "eggplant", "knife"):
        pose = sim.mocap.pose(body)
        assert np.allclose(pose.position, sim.data.body(body).xpos, atol=1e-3)
        assert abs(np.linalg.norm(pose.quaternion) - 1.0) < 1e-9
    with pytest.raises(ValueError, match="not tracked"):
        sim.mocap.pose("table")


def test_motion_capture_latency_and_seeded_noise():
    settings = MotionCaptureSettings(rate=100.0, latency=0.05, position_noise=0.002, orientation_noise=0.01, seed=7)
    runs = []
    for _ in range(2):
        sim = Simulation.load(mocap=settings)
        board = sim.model.body("cutting_board").id
        sim.run(0.2)
        # Push the board: the capture sees the move only after the latency.
        sim.data.xfrc_applied[board, 0] = 30.0
        sim.run(0.1)
        sim.data.xfrc_applied[board] = 0.0
        pose = sim.mocap.pose("cutting_board")
        assert sim.time - pose.time >= 0.05 - 1e-9 and sim.time - pose.time < 0.05 + 0.011
        runs.append(pose.position)
        noise = [np.linalg.norm(sim.mocap.pose("eggplant").position - sim.data.body("eggplant").xpos)]
    assert np.array_equal(runs[0], runs[1])  # same seed, same readings
    assert 0.0 < noise[0] < 0.02
    sim = Simulation.load(mocap=MotionCaptureSettings(position_noise=0.002, seed=8))
    sim.run(0.05)
    other = sim.mocap.pose("cutting_board").position
    assert not np.allclose(other, runs[0])


def test_commands_from_another_thread_take_effect_between_ticks():
    sim = Simulation.load()
    result = Future()

    def operator():  # e.g. a network server in front of the control loop
        sim.submit(GravityCompensation("right", record=True, result=result))

    thread = threading.Thread(target=operator)
    thread.start()
    thread.join()
    sim.run(0.2)
    sim.submit(Stop())
    sim.step()
    assert len(result.result(timeout=0)) == 200
