"""Forces taught (issue 14, item 1): what the hand pressed with is recorded, learned as the pose the
impedance controller aims at (x + F/K), and pressed again in the execution."""

from __future__ import annotations

import glob
import re
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from conftest import REPO_ROOT, SHIPPED_RECORDINGS, SHIPPED_TASK, copy_shipped_task

from dmpctl.maths import quat_angle, quat_exp, quat_multiply
from dmpctl.task.learning import demo_samples, dmp_settings, learn_step
from dmpctl.task.loading import load_task
from dmpctl.task.recording import load as load_recording
from dmpctl.task.recording import save as save_recording
from dmpctl.task.taught_forces import Compliance, equilibrium_path, held_wrench, smoothed_wrench

GRAVITY = 9.81


@pytest.fixture(scope="module")
def holding_knife():
    """The shipped task's initial state, settled: the right hand holds the knife by friction."""
    from dmpctl.task.initial_state import initial_simulation

    sim, _ = initial_simulation(load_task(SHIPPED_TASK))
    sim.run(0.3)
    return sim


# -- the sensor ---------------------------------------------------------------------------------


def test_a_held_knife_weighs_on_the_hand_with_its_lever(holding_knife):
    """At rest the hand carries the knife: it pushes up with the knife's weight, and its torque
    about the TCP is that weight's about the TCP, (com − tcp) × m g (the contacts' own levers
    balance about the knife's centre of mass)."""
    from dmpctl.sim.contact_wrench import HandContactSensor

    sim = holding_knife
    sensor = HandContactSensor(sim.model, sim.index)
    sensor.measure(sim.data)
    knife = sim.model.body("knife").id
    weight = np.array([0.0, 0.0, sim.model.body_subtreemass[knife] * GRAVITY])
    right, left = sim.index.side_index("right"), sim.index.side_index("left")
    force, torque = sensor.wrench[right, :3], sensor.wrench[right, 3:]
    assert np.linalg.norm(force - weight) < 0.02 * weight[2], (force, weight)
    lever = sim.data.xipos[knife] - sim.data.site_xpos[sim.index.tcp_site[right]]
    assert np.linalg.norm(torque - np.cross(lever, weight)) < 0.01, (torque, np.cross(lever, weight))
    assert np.all(sensor.wrench[left] == 0.0) and np.all(sensor.finger_force[left] == 0.0)  # the open left hand touches nothing
    assert (sensor.finger_force[right] > 0).sum() >= 3  # fingers hold the handle


def test_the_compiled_sums_are_the_numpy_ones(holding_knife):
    from dmpctl.sim.contact_wrench import HandContactSensor

    sim = holding_knife
    compiled = HandContactSensor(sim.model, sim.index, "compiled")
    plain = HandContactSensor(sim.model, sim.index, "numpy")
    assert compiled.kernel == "compiled" and sim.data.ncon > 5
    compiled.measure(sim.data)
    plain.measure(sim.data)
    np.testing.assert_allclose(compiled.wrench, plain.wrench, rtol=0, atol=1e-12)
    np.testing.assert_allclose(compiled.finger_force, plain.finger_force, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="unknown kernel"):
        HandContactSensor(sim.model, sim.index, "fast")


def test_pyramidal_cones_read_the_contact_forces_through_mujoco(holding_knife):
    """A user's scene with pyramidal friction cones: the forces come from ``mj_contactForce``
    (``efc_force`` then holds pyramid edges, not the contact frame's components)."""
    from dmpctl.sim.contact_wrench import HandContactSensor

    sim = holding_knife
    model, data = sim.model, mujoco.MjData(sim.model)
    mujoco.mj_setState(model, data, sim.get_state(), mujoco.mjtState.mjSTATE_INTEGRATION)
    model.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    try:
        mujoco.mj_forward(model, data)
        sensor = HandContactSensor(model, sim.index)
        assert sensor.kernel == "numpy"
        sensor.measure(data)
        elliptic = HandContactSensor(model, sim.index, "compiled")
        elliptic.kernel = "compiled"
        elliptic.measure(data)  # reading efc_force as if the cones were elliptic is wrong here
    finally:
        model.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    knife = model.body("knife").id
    right = sim.index.side_index("right")
    # one forward of a state settled with other cones is not at rest: the total still carries the knife
    assert sensor.wrench[right, 2] > 0.5 * model.body_subtreemass[knife] * GRAVITY
    assert not np.allclose(elliptic.wrench[right], sensor.wrench[right], atol=1e-3)


# -- learning -----------------------------------------------------------------------------------


def test_the_equilibrium_pose_is_the_pose_displaced_by_the_compliance():
    """x + F/K and exp(τ/K_r) q, to rounding: 8 N down on an 800 N/m spring is 1 cm."""
    compliance = Compliance(800.0, 50.0)
    n = 5
    position = np.tile([0.5, 0.2, 0.8], (n, 1))
    quaternion = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    wrench = np.tile([0.0, 4.0, -8.0, 0.0, 0.0, 0.5], (n, 1))
    x, q = equilibrium_path(position, quaternion, wrench, compliance)
    np.testing.assert_allclose(x - position, np.tile([0.0, 0.005, -0.01], (n, 1)), atol=1e-15)
    np.testing.assert_allclose(quat_angle(q, quaternion), 0.01, atol=1e-12)
    np.testing.assert_allclose(q, np.tile(quat_multiply(quat_exp(np.array([0.0, 0.0, 0.01])), quaternion[0]), (n, 1)), atol=1e-15)


def test_the_wrench_is_smoothed_without_delay():
    """A held press keeps its value and its timing; a one-sample contact spike all but vanishes;
    the teacher letting go at a step's end becomes a ramp of about half a second."""
    t = np.arange(4000) / 1000.0
    press = np.where((t > 1.0) & (t < 3.0), -10.0, 0.0)
    wrench = np.zeros((len(t), 6))
    wrench[:, 2] = press
    wrench[2500, 0] = 20.0  # one sample of chatter
    smooth = smoothed_wrench(wrench, 1000.0)
    assert abs(smooth[2000, 2] + 10.0) < 0.05
    assert abs(smooth[1000, 2] + 5.0) < 0.3 and abs(smooth[3000, 2] + 5.0) < 0.3  # zero phase: half-way at the step
    assert abs(smooth[2500, 0]) < 0.2
    assert abs(smooth[1500, 2] + 10.0) < 0.5 and abs(smooth[600, 2]) < 0.5  # settled within half a second
    # a ramp, not a step: 0.2 s before the press a tenth of it (1 Hz; at 2 Hz the filter keeps the step)
    assert -2.0 < smooth[800, 2] < -0.8 and -9.5 < smooth[1200, 2] < -8.0
    assert np.array_equal(smoothed_wrench(wrench[:5], 1000.0), wrench[:5])  # too short to filter: as it is


def test_a_recorded_press_becomes_the_path_the_controller_aims_at():
    """``forces: path``: the primitive learns x + F(t)/K; the recorded pose alone without a wrench."""
    recording = load_recording(SHIPPED_RECORDINGS / "left-grasp_eggplant.npz")
    assert recording.hand_wrench is not None and recording.finger_force is not None
    settings = {"forces": "path", "stiffness": [800.0, 50.0]}
    samples = demo_samples(recording, settings)
    wrench = smoothed_wrench(recording.hand_wrench, recording.rate_hz)
    np.testing.assert_allclose(samples[:, :3] - recording.tcp_pos, wrench[:, :3] / 800.0, atol=1e-12)
    # the grasp ends pressing down on the eggplant by about 17 N: aimed 2 cm into it
    assert -0.025 < samples[-1, 2] - recording.tcp_pos[-1, 2] < -0.015
    np.testing.assert_array_equal(demo_samples(recording, {"forces": "none"})[:, :3], recording.tcp_pos)
    recording.hand_wrench = None
    np.testing.assert_array_equal(demo_samples(recording, settings)[:, :3], recording.tcp_pos)


def _task_with(tmp_path, forces: str):
    task = copy_shipped_task(tmp_path, primitives=False)
    text, n = re.subn(r"(\n    forces: )path", rf"\g<1>{forces}", task.read_text())
    assert n == 1
    task.write_text(text)
    return load_task(task)


def test_goal_mode_moves_only_the_goal_by_the_held_force(tmp_path):
    path_task = _task_with(tmp_path / "path", "path")
    goal_task = _task_with(tmp_path / "goal", "goal")
    none_task = _task_with(tmp_path / "none", "none")
    learned = {name: learn_step(task, "left", "grasp_eggplant") for name, task in
               (("path", path_task), ("goal", goal_task), ("none", none_task))}
    recording = load_recording(SHIPPED_RECORDINGS / "left-grasp_eggplant.npz")
    held = held_wrench(smoothed_wrench(recording.hand_wrench, 1000.0), 1000.0)
    frame = learned["none"].frame_pose_at_demo
    from dmpctl.maths import matrix_from_quat

    shift_in_frame = matrix_from_quat(frame.quaternion).T @ (held[:3] / 800.0)
    np.testing.assert_allclose(learned["goal"].relative_goal.position - learned["none"].relative_goal.position, shift_in_frame, atol=1e-9)
    # the path's goal is its own last equilibrium pose: the same press, within the fit's millimetre
    assert np.linalg.norm(learned["path"].relative_goal.position - learned["goal"].relative_goal.position) < 0.002
    assert learned["goal"].settings == {**learned["none"].settings, "forces": "goal", "stiffness": [800.0, 50.0]}
    assert dmp_settings(none_task.task.step("left", "grasp_eggplant"))["forces"] == "none"
    # learn's table shows the press held at the end (19.8 N: 17.5 down, 9.3 along the eggplant)
    assert learned["path"].taught_press == pytest.approx(np.linalg.norm(held[:3]), abs=0.3) and 15.0 < learned["path"].taught_press < 25.0
    assert np.isnan(learned["none"].taught_press)


def test_recordings_keep_the_wrench_and_refuse_a_wrong_one(tmp_path):
    from dmpctl.errors import DmpctlError

    recording = load_recording(SHIPPED_RECORDINGS / "right-cut.npz")
    path = save_recording(recording, tmp_path / "right-cut.npz")
    again = load_recording(path)
    np.testing.assert_array_equal(again.hand_wrench, recording.hand_wrench)
    np.testing.assert_array_equal(again.finger_force, recording.finger_force)
    assert again.header()["arrays"]["hand_wrench"]["columns"] == ["fx", "fy", "fz", "tx", "ty", "tz"]
    recording.hand_wrench = recording.hand_wrench[:, :3]
    with pytest.raises(DmpctlError, match=r"hand_wrench has shape \(13209, 3\), expected \(13209, 6\)"):
        recording.validate("right-cut.npz")


# -- executing ----------------------------------------------------------------------------------


def test_a_step_starts_where_the_controller_aims(holding_knife):
    """Under Cartesian impedance a step starts at the controller's target (the press carried
    over); in gravity compensation at the measured pose."""
    from dmpctl.sim import GravityCompensation
    from dmpctl.task.execution import arm_state

    sim = holding_knife
    right = sim.index.side_index("right")
    ctrl = sim.controller
    assert sim.mode("right").value == "cartesian"
    ctrl.position_target[right] = ctrl.tcp_position[right] + [0.0, 0.0, -0.01]
    state = arm_state(sim, "right")
    np.testing.assert_array_equal(state.position, ctrl.position_target[right])
    sim.submit(GravityCompensation("right", record=False))
    sim.step()
    state = arm_state(sim, "right")
    np.testing.assert_array_equal(state.position, ctrl.tcp_position[right])


def test_the_shipped_task_presses_as_taught_without_offsets(shipped_run):
    """No goal offset in the shipped task; the run presses with the taught force at the end of
    the grasp, the place and the cut: within 3 N of the demonstration (measured: 1.4, 2.4, 0.7)."""
    text = SHIPPED_TASK.read_text()
    assert "offset" not in text.split("\narms:")[1].split("\nchecks:")[0]
    assert shipped_run.completed.returncode == 0, shipped_run.output
    for step in ("left-grasp_eggplant", "left-place_on_board", "right-cut"):
        taught = load_recording(SHIPPED_RECORDINGS / f"{step}.npz")
        executed = load_recording(sorted(glob.glob(str(shipped_run.directory / f"{step}*.npz")))[-1])
        held_taught = held_wrench(smoothed_wrench(taught.hand_wrench, 1000.0), 1000.0)[:3]
        held_executed = held_wrench(smoothed_wrench(executed.hand_wrench, 1000.0), 1000.0)[:3]
        assert np.linalg.norm(held_taught) > 10.0, step  # a press, not a touch
        assert np.linalg.norm(held_executed - held_taught) < 3.0, (step, held_taught, held_executed)


def test_without_the_taught_forces_the_grasp_does_not_hold(tmp_path):
    """The same demonstrations learned with ``forces: none`` (and no offset): the hand closes on
    the eggplant without pressing, and lifts without it."""
    task = _task_with(tmp_path, "none")
    completed = subprocess.run([sys.executable, "-m", "dmpctl.cli", "run", str(task.path)], capture_output=True, text=True,
                               cwd=REPO_ROOT, timeout=600)
    assert completed.returncode == 1, completed.stdout + completed.stderr
    assert re.search(r"grasped and lifted\s+FAILED\s+rose 0 mm", completed.stdout), completed.stdout


def test_forces_at_the_wrong_level_says_where_it_goes(tmp_path):
    """A step's ``forces:`` belongs under its ``dmp:``: the error names the file, line and key, and where it goes."""
    from dmpctl.errors import TaskFileError

    text = SHIPPED_TASK.read_text()
    anchor = "      tool: knife "
    line = text[:text.index(anchor)].count("\n") + 1
    path = tmp_path / "task.yaml"
    path.write_text(text.replace(anchor, "      forces: path\n" + anchor, 1))
    with pytest.raises(TaskFileError, match=rf"{re.escape(str(path))}:{line}: arms\.right\[1\]\.forces: unknown key 'forces' "
                                           r"\(expected: .*\); it goes under 'dmp' \(dmp\.forces\)"):
        load_task(path)
