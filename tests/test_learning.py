"""dmpctl.task.learning and its neighbours (learned, primitives_file, staleness, fit_table):
synthetic demonstrations are learned back, goals land in their frames, bad recordings are refused
by name, primitives files are atomic, versioned and know when they are stale."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import REPO_ROOT, SHIPPED_RECORDINGS, copy_shipped_task, shipped_task_here

from dmpctl.errors import DmpctlError
from dmpctl.maths import quat_angle, quat_conjugate, quat_exp, quat_log, quat_multiply
from dmpctl.task import learning, primitives_file
from dmpctl.task.fit_table import fit_table, format_fit_table
from dmpctl.task.frames import Pose, as_pose, from_frame, to_frame
from dmpctl.task.learned import LearnedStep, file_sha256
from dmpctl.task.learning import learn
from dmpctl.task.loading import TaskFile, load_task
from dmpctl.task.primitives_file import file_header, load, primitives_path
from dmpctl.task.recording import Recording, save, stored
from dmpctl.task.schema import rpy_to_quat
from dmpctl.task.staleness import load_learned, staleness

EXAMPLE = REPO_ROOT / "tasks" / "cut_eggplant.yaml"
RATE = 1000.0

#: Where the objects were during the synthetic demonstrations (x, y, z, qw, qx, qy, qz).
DEMO_OBJECTS = {
    "eggplant": np.array([0.50, 0.25, 0.78, *rpy_to_quat((0.0, 0.0, 20.0))]),
    "board": np.array([0.55, -0.05, 0.76, *rpy_to_quat((0.0, 0.0, 5.0))]),
    "knife": np.array([0.45, -0.30, 0.97, *rpy_to_quat((0.0, 180.0, 0.0))]),
}
#: Demonstrated goals in the step's goal frame: position, rpy (deg), hand (15 rad).
GOALS = {
    "world": ((0.45, 0.28, 1.00), (0.0, 90.0, 0.0)),
    "eggplant": ((-0.04, 0.0, 0.005), (0.0, 90.0, -90.0)),
    "board": ((-0.06, 0.0, 0.042), (0.0, 90.0, -90.0)),
}


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def synthetic_recording(
    task_file: TaskFile,
    arm: str,
    step: str,
    *,
    duration: float = 10.0,
    objects: dict[str, np.ndarray] = DEMO_OBJECTS,
    noise: float = 0.0,
    seed: int = 0,
) -> Recording:
    """A smooth, human-like demonstration of a step: from a start pose to the goal in GOALS
    (relative to the step's goal frame at the demo's objects), with a lateral bump, a turn of
    the hand and the fingers closing; at rest at both ends."""
    spec = task_file.task.step(arm, step)
    frame = spec.goal.frame
    position, rpy = GOALS[frame]
    relative = Pose(np.array(position), rpy_to_quat(rpy))
    goal = relative if frame == "world" else from_frame(relative, as_pose(objects[frame]))
    sign = 1.0 if arm == "left" else -1.0
    start = Pose(np.array([0.40, 0.30 * sign, 1.02]), rpy_to_quat((0.0, 90.0, 0.0)))
    n = int(round(duration * RATE)) + 1
    t = np.arange(n) / RATE
    s = minimum_jerk(t / duration)[:, None]
    bump = np.sin(np.pi * t / duration)[:, None] ** 2
    tcp_pos = start.position + s * (goal.position - start.position) + bump * np.array([0.0, 0.04 * sign, 0.06])
    turn = quat_log(quat_multiply(goal.quaternion, quat_conjugate(start.quaternion)))
    tcp_quat = quat_multiply(quat_exp(s * turn + bump * np.array([0.0, 0.0, 0.15])), start.quaternion)
    hand = task_file.task.hand_shape("wrap")
    hand_q = s * hand + 0.1 * bump
    if noise:
        rng = np.random.default_rng(seed)
        tcp_pos = tcp_pos + rng.normal(0.0, noise, tcp_pos.shape)
    names = tuple(task_file.task.scene.objects)
    poses = np.broadcast_to(np.stack([objects[name] for name in names]), (n, len(names), 7)).copy()
    return Recording(
        task=task_file.task.name,
        step=step,
        arm=arm,
        t=t,
        arm_q=np.zeros((n, 7)),
        hand_q=hand_q,
        tcp_pos=tcp_pos,
        tcp_quat=tcp_quat,
        objects=poses,
        object_names=names,
        rate_hz=RATE,
        created_by="tests/test_learning.py",
    )


def copy_task(directory: Path, edit: Callable[[dict], None] | None = None) -> TaskFile:
    """The example task in ``directory`` (so its recordings and primitives go there), optionally
    changed by ``edit`` on its parsed YAML (structurally: the tests follow the shipped file).
    Its cut does not follow the knife (``tool``): the synthetic demonstrations here move the TCP,
    not the objects (tests/test_tool_frame.py tests the tool with the shipped recordings)."""
    path = shipped_task_here(directory)
    path.write_text("".join(line for line in path.read_text().splitlines(keepends=True) if not line.startswith("      tool: ")))
    if edit is not None:
        data = yaml.safe_load(path.read_text())
        edit(data)
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_task(path)


def step_entry(data: dict, arm: str, name: str) -> dict:
    """The YAML mapping of a step, for ``copy_task`` edits."""
    return next(step for step in data["arms"][arm] if step["name"] == name)


def set_default_dmp(**settings) -> Callable[[dict], None]:
    return lambda data: data.setdefault("defaults", {}).setdefault("dmp", {}).update(settings)


def record_all(task_file: TaskFile, **options) -> None:
    for arm in ("left", "right"):
        for spec in task_file.task.steps(arm):
            save(synthetic_recording(task_file, arm, spec.name, **options), task_file.recording_path(arm, spec.name), compress=False)


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> TaskFile:
    """The example task with a synthetic recording of every step (learned once per module);
    its default forcing scaling set to goal_distance (the shipped task uses none everywhere), so
    that both forcing modes are exercised (the cut keeps its own 'none')."""
    task_file = copy_task(tmp_path_factory.mktemp("taught"), set_default_dmp(forcing_scaling="goal_distance"))
    record_all(task_file)
    return task_file


@pytest.fixture(scope="module")
def learned(taught: TaskFile) -> list[LearnedStep]:
    return learn(taught)


# -- learning reproduces the demonstrations ---------------------------------------------------


def test_every_step_of_every_arm_is_learned_and_written(taught: TaskFile, learned) -> None:
    expected = [(arm, s.name) for arm in ("left", "right") for s in taught.task.steps(arm)]
    assert [(item.arm, item.step) for item in learned] == expected
    for item in learned:
        path = primitives_path(taught, item.arm, item.step)
        assert path == taught.directory / "primitives" / f"{item.arm}-{item.step}.npz"
        assert path.is_file()
        assert item.primitive.n_extra == 15 and item.primitive.position.n_dims == 18


def test_learned_primitives_reproduce_the_demonstrations(learned) -> None:
    # Tolerances: smooth 10 s demos with 30 kernels (cut: forcing not scaled) reproduce to
    # well under a millimetre and a tenth of a degree; goals within a tenth of a millimetre.
    for item in learned:
        e = item.errors
        assert e.position_rmse_mm < 0.5, item.name
        assert e.orientation_rmse_deg < 0.1, item.name
        assert e.finger_rmse_deg < 0.1, item.name
        assert e.goal_position_mm < 0.1, item.name
        assert e.goal_orientation_deg < 0.01, item.name
        assert e.goal_fingers_deg < 0.01, item.name


def test_reproduction_is_checked_against_the_recording_itself(taught: TaskFile, learned) -> None:
    # Independently of FitErrors: roll out and compare with the saved demonstration.
    item = next(i for i in learned if i.name == "left.grasp_eggplant")
    demo = stored(synthetic_recording(taught, "left", "grasp_eggplant"))  # as saved: float32 samples
    rollout = item.primitive.rollout(dt=0.001, duration=demo.duration)
    assert len(rollout.t) == demo.n_samples
    error = np.linalg.norm(rollout.y[:, :3] - demo.tcp_pos, axis=1)
    assert np.sqrt(np.mean(error**2)) * 1e3 == pytest.approx(item.errors.position_rmse_mm, rel=1e-6)
    assert error.max() < 2e-3


def test_goal_is_stored_in_the_goal_frame_at_the_demos_start(learned) -> None:
    for item in learned:
        position, rpy = GOALS[item.goal_frame]
        np.testing.assert_allclose(item.relative_goal.position, position, atol=1e-4, err_msg=item.name)
        assert quat_angle(item.relative_goal.quaternion, rpy_to_quat(rpy)) < np.radians(0.01), item.name
        if item.goal_frame == "world":
            np.testing.assert_allclose(item.frame_pose_at_demo.position, 0.0)
        else:
            np.testing.assert_allclose(item.frame_pose_at_demo.position, DEMO_OBJECTS[item.goal_frame][:3])
        assert item.demo_duration == pytest.approx(10.0)


def test_settings_used_are_the_steps(taught: TaskFile, learned) -> None:
    for item in learned:
        dmp = taught.task.step(item.arm, item.step).dmp
        assert item.settings == {"n_basis": dmp.n_basis, "orientation": dmp.orientation, "forcing_scaling": dmp.forcing_scaling,
                                 "forces": dmp.forces, "stiffness": [800.0, 50.0]}  # the stiffness the forces were turned into poses with
        assert item.primitive.position.n_basis == dmp.n_basis and item.primitive.orientation.n_basis == dmp.n_basis
        assert item.primitive.position.scale_forcing is (dmp.forcing_scaling == "goal_distance")
        assert item.primitive.orientation.mode == dmp.orientation
    # the example exercises both forcing modes (the repeated cut keeps its stroke unscaled)
    assert {item.settings["forcing_scaling"] for item in learned} == {"goal_distance", "none"}


def test_fingers_are_learned_from_the_commands_when_recorded(tmp_path: Path) -> None:
    """A finger blocked by the object stays short of its command: with hand_target recorded, the
    primitive's fingers follow the commands (and the header says so), else the measured joints."""
    task_file = copy_task(tmp_path)
    recording = synthetic_recording(task_file, "left", "grasp_eggplant")
    path = task_file.recording_path("left", "grasp_eggplant")
    save(recording, path, compress=False)
    by_measure = learning.learn_step(task_file, "left", "grasp_eggplant")
    assert by_measure.demo_fingers == "hand_q"
    np.testing.assert_allclose(by_measure.goal_fingers, recording.hand_q[-1], atol=1e-3)
    commanded = recording.hand_q.copy()
    commanded[:, 7] = np.linspace(0.0, 1.0, recording.n_samples) ** 2  # middle_j1: commanded to 1.0 ...
    recording.hand_q[:, 7] = np.minimum(commanded[:, 7], 0.11)  # ... measured blocked at 0.11
    recording.hand_target = commanded
    save(recording, path, compress=False)
    by_command = learning.learn_step(task_file, "left", "grasp_eggplant")
    assert by_command.demo_fingers == "hand_target" and file_header(by_command)["demo"]["fingers"] == "hand_target"
    assert by_command.goal_fingers[7] == pytest.approx(1.0, abs=1e-3)
    primitives_file.save(by_command, tmp_path / "p.npz")
    assert load(tmp_path / "p.npz").demo_fingers == "hand_target"


def test_component_orientation_mode_is_used_when_asked(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path, set_default_dmp(orientation="components"))
    save(synthetic_recording(task_file, "left", "final"), task_file.recording_path("left", "final"), compress=False)
    (item,) = learn(task_file, arm="left", step="final")
    assert item.primitive.orientation.mode == "components"
    assert item.errors.orientation_rmse_deg < 0.1


def test_noisy_demonstration_is_smoothed_not_refused(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    save(synthetic_recording(task_file, "left", "final", noise=0.2e-3, seed=4), task_file.recording_path("left", "final"), compress=False)
    (item,) = learn(task_file, arm="left", step="final")
    # 0.2 mm of white noise per axis is 0.35 mm in 3-D; the fit follows the clean curve
    assert 0.25 < item.errors.position_rmse_mm < 0.5
    clean = synthetic_recording(task_file, "left", "final")
    rollout = item.primitive.rollout(dt=0.001, duration=clean.duration)
    assert np.sqrt(np.mean(np.sum((rollout.y[:, :3] - clean.tcp_pos) ** 2, axis=1))) < 0.1e-3


# -- files ------------------------------------------------------------------------------------


def test_primitives_file_round_trip_is_exact(taught: TaskFile, learned) -> None:
    for item in learned:
        again = load(primitives_path(taught, item.arm, item.step), expect_task="cut_eggplant", expect_arm=item.arm, expect_step=item.step)
        a, b = item.primitive.rollout(), again.primitive.rollout()
        np.testing.assert_array_equal(a.y, b.y)
        np.testing.assert_array_equal(again.relative_goal.position, item.relative_goal.position)
        np.testing.assert_array_equal(again.goal_fingers, item.goal_fingers)
        assert again.errors == item.errors and again.settings == item.settings and again.recording == item.recording
        assert again.goal_frame == item.goal_frame and again.demo_duration == item.demo_duration


def test_primitives_file_records_its_recording(taught: TaskFile, learned) -> None:
    item = learned[0]
    recording = taught.recording_path(item.arm, item.step)
    assert item.recording.path == f"../recordings/{item.arm}-{item.step}.npz"
    assert item.recording.sha256 == file_sha256(recording)
    assert item.recording.size == recording.stat().st_size


def test_load_refuses_wrong_or_damaged_primitives(taught: TaskFile, learned, tmp_path: Path) -> None:
    path = primitives_path(taught, "left", "final")
    with pytest.raises(DmpctlError, match="expected step 'release'"):
        load(path, expect_step="release")
    damaged = tmp_path / "damaged.npz"
    damaged.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(DmpctlError, match="damaged.npz.*(truncated|corrupt)"):
        load(damaged)
    with pytest.raises(DmpctlError, match="no such primitives file"):
        load(tmp_path / "absent.npz")
    with pytest.raises(DmpctlError, match="not a dmpctl primitives file"):
        load(taught.recording_path("left", "final"))


def test_learning_is_deterministic(taught: TaskFile, learned) -> None:
    again = learn(taught, arm="right", step="cut", write=False)[0]
    first = next(item for item in learned if item.name == "right.cut")
    assert file_header(again) == file_header(first)
    for name, value in first.primitive.to_arrays()[1].items():
        np.testing.assert_array_equal(again.primitive.to_arrays()[1][name], value)


# -- stale primitives -------------------------------------------------------------------------


def test_staleness(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    recording_path = task_file.recording_path("left", "final")
    assert "no primitives yet" in staleness(task_file, "left", "final")
    save(synthetic_recording(task_file, "left", "final"), recording_path, compress=False)
    learn(task_file, arm="left", step="final")
    assert staleness(task_file, "left", "final") is None
    # a new modification time alone (a git checkout) does not make it stale: the content decides
    os.utime(recording_path, ns=(1, 1))
    assert staleness(task_file, "left", "final") is None
    # a new demonstration does
    save(synthetic_recording(task_file, "left", "final", duration=11.0), recording_path, compress=False)
    assert "changed since it was learned" in staleness(task_file, "left", "final")
    learn(task_file, arm="left", step="final")
    assert staleness(task_file, "left", "final") is None
    # other DMP settings in the task file do; offsets and speed do not
    fewer = copy_task(tmp_path, set_default_dmp(n_basis=task_file.task.defaults.dmp.n_basis + 5))
    assert "DMP settings" in staleness(fewer, "left", "final")
    faster = copy_task(tmp_path, lambda data: data["defaults"].update(speed=data["defaults"].get("speed", 2.0) + 1.0))
    assert staleness(faster, "left", "final") is None
    # a damaged primitives file is stale (and says why)
    path = primitives_path(task_file, "left", "final")
    path.write_bytes(path.read_bytes()[:100])
    assert "truncated or corrupt" in staleness(task_file, "left", "final")


def test_a_new_goal_frame_or_rotate_with_frame_makes_primitives_stale(tmp_path: Path) -> None:
    """The goal is stored relative to the goal frame it was learned for: primitives of another
    frame, or of another ``rotate_with_frame``, would put the goal elsewhere; so they are stale
    (and ``run`` learns them again), though the recording and the DMP settings are the same."""
    task_file = copy_task(tmp_path)
    record_all(task_file)
    learn(task_file)
    assert staleness(task_file, "left", "final") is None
    path = primitives_path(task_file, "left", "final")
    on_board = copy_task(tmp_path, lambda data: step_entry(data, "left", "final")["goal"].update(frame="board"))
    assert staleness(on_board, "left", "final") == (
        f"{path}: learned with goal frame 'world' (rotate_with_frame True), the task now says 'board' (True)"
    )
    steps, reasons = load_learned(on_board)  # what run does: only that step is learned again
    assert reasons == [f"{path}: learned with goal frame 'world' (rotate_with_frame True), the task now says 'board' (True)"]
    assert steps[("left", "final")].goal_frame == "board" and staleness(on_board, "left", "final") is None
    not_turning = copy_task(tmp_path, lambda data: step_entry(data, "left", "final")["goal"].update(frame="board", rotate_with_frame=False))
    assert staleness(not_turning, "left", "final") == (
        f"{path}: learned with goal frame 'board' (rotate_with_frame True), the task now says 'board' (False)"
    )


def test_load_learned_relearns_only_what_is_stale(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    record_all(task_file)
    learn(task_file)
    save(synthetic_recording(task_file, "right", "cut", duration=12.0), task_file.recording_path("right", "cut"), compress=False)
    steps, reasons = load_learned(task_file)
    assert list(steps) == learning.select_steps(task_file)  # in task order
    assert len(reasons) == 1 and "right-cut" in reasons[0]
    assert steps[("right", "cut")].demo_duration == pytest.approx(12.0)
    assert staleness(task_file, "right", "cut") is None
    with pytest.raises(DmpctlError, match="no primitives yet.*dmpctl learn"):
        primitives_path(task_file, "left", "final").unlink()
        load_learned(task_file, relearn=False)


# -- refusals, by name ------------------------------------------------------------------------


def test_missing_recording_is_refused_with_its_path(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    with pytest.raises(DmpctlError) as error:
        learn(task_file, arm="left", step="final")
    assert str(task_file.recording_path("left", "final")) in str(error.value)
    assert "no recording of step left.final" in str(error.value)


def test_truncated_recording_is_refused_by_name(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    path = task_file.recording_path("left", "final")
    save(synthetic_recording(task_file, "left", "final"), path)
    path.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    with pytest.raises(DmpctlError, match=f"{path}.*(truncated|corrupt)"):
        learn(task_file, arm="left", step="final")
    assert not primitives_path(task_file, "left", "final").exists()


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [("step", "release", "expected step 'final'"), ("arm", "right", "expected arm 'left'"), ("task", "other_task", "expected task 'cut_eggplant'")],
)
def test_recording_of_another_step_arm_or_task_is_refused(tmp_path: Path, field: str, value: str, expected: str) -> None:
    task_file = copy_task(tmp_path)
    recording = synthetic_recording(task_file, "left", "final")
    setattr(recording, field, value)
    path = task_file.recording_path("left", "final")
    save(recording, path, compress=False)
    with pytest.raises(DmpctlError, match=f"{path}.*{expected}"):
        learn(task_file, arm="left", step="final")


def test_discontinuous_recording_is_refused_by_name(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    recording = synthetic_recording(task_file, "left", "final")
    recording.tcp_pos[5000:] += np.array([0.0, 0.0, 0.03])  # 3 cm in one millisecond: lost samples
    path = task_file.recording_path("left", "final")
    save(recording, path, compress=False)
    with pytest.raises(DmpctlError, match=f"{path}: discontinuous: the TCP jumps 30.0 mm between samples 4999 and 5000"):
        learn(task_file, arm="left", step="final")


def test_finger_and_orientation_glitches_are_refused_by_name(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    path = task_file.recording_path("left", "final")
    recording = synthetic_recording(task_file, "left", "final")
    recording.hand_q[6000:, 4] += 0.3  # a finger joint leaps 0.3 rad in 1 ms
    save(recording, path, compress=False)
    with pytest.raises(DmpctlError, match=rf"{path}: discontinuous fingers: left_index_j1 steps 30\d\.\d\d mrad between samples 5999 and 6000"):
        learn(task_file, arm="left", step="final")
    recording = synthetic_recording(task_file, "left", "final")
    recording.tcp_quat[7000:] = quat_multiply(quat_exp(np.array([0.0, 0.0, 0.05])), recording.tcp_quat[7000:])  # 3 deg in 1 ms
    save(recording, path, compress=False)
    with pytest.raises(DmpctlError, match=rf"{path}: discontinuous orientation: rotation z steps (49\.9\d|50\.0\d) mrad between samples 6999 and 7000"):
        learn(task_file, arm="left", step="final")


def test_finger_contact_chatter_is_learned(tmp_path: Path) -> None:
    # A simulated finger that meets an object chatters by about a milliradian from one sample to
    # the next (seen in the scripted teacher's recordings): harmless, so not refused.
    task_file = copy_task(tmp_path)
    recording = synthetic_recording(task_file, "left", "final")
    chatter = 1.3e-3 * (np.arange(2000) % 2)
    recording.hand_q[7000:9000, [4, 13]] += chatter[:, None]
    save(recording, task_file.recording_path("left", "final"), compress=False)
    (item,) = learn(task_file, arm="left", step="final")
    assert item.errors.finger_rmse_deg < 0.05


def test_unknown_fingers_and_untracked_goal_frames_are_refused(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    recording = synthetic_recording(task_file, "left", "final")
    recording.hand_q[:] = np.nan
    recording.unknown = ("hand_q",)
    path = task_file.recording_path("left", "final")
    save(recording, path, compress=False)
    with pytest.raises(DmpctlError, match=f"{path}: the finger joints are unknown"):
        learn(task_file, arm="left", step="final")
    recording = synthetic_recording(task_file, "left", "grasp_eggplant")
    recording.objects = recording.objects[:, 1:]
    recording.object_names = recording.object_names[1:]
    path = task_file.recording_path("left", "grasp_eggplant")
    save(recording, path, compress=False)
    with pytest.raises(DmpctlError, match=f"{path}: the step's goal frame 'eggplant' was not tracked"):
        learn(task_file, arm="left", step="grasp_eggplant")


def test_every_refusal_is_reported_and_nothing_is_written(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    save(synthetic_recording(task_file, "left", "final"), task_file.recording_path("left", "final"), compress=False)
    with pytest.raises(DmpctlError) as error:
        learn(task_file, arm="left")
    lines = str(error.value).splitlines()
    assert len(lines) == 3  # grasp_eggplant, place_on_board, release have no recording
    assert all("no recording of step left." in line for line in lines)
    assert not (task_file.directory / "primitives").exists()


def test_unknown_step_or_arm_is_refused(taught: TaskFile) -> None:
    with pytest.raises(DmpctlError, match="--step 'cutt': no such step .*right: position_knife, cut, final"):
        learn(taught, step="cutt", write=False)
    with pytest.raises(DmpctlError, match="--arm 'middle'"):
        learn(taught, arm="middle", write=False)


def test_interrupted_write_leaves_the_old_file_and_no_temporary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    task_file = copy_task(tmp_path)
    save(synthetic_recording(task_file, "left", "final"), task_file.recording_path("left", "final"), compress=False)
    learn(task_file, arm="left", step="final")
    path = primitives_path(task_file, "left", "final")
    before = path.read_bytes()

    def interrupted(handle, **arrays):
        handle.write(b"PK\x03\x04 half of a file")
        raise KeyboardInterrupt

    monkeypatch.setattr(primitives_file.np, "savez", interrupted)
    with pytest.raises(KeyboardInterrupt):
        learn(task_file, arm="left", step="final")
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]
    load(path)  # still a complete primitives file


# -- a real demonstration ---------------------------------------------------------------------


def test_learning_an_imported_real_demonstration(shared: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from dmpctl.cli import app

    task_file = copy_task(tmp_path)
    csv = shared / "datasets" / "kinesthetic-3d" / "pick-box" / "demo_01.csv"
    imported = CliRunner().invoke(
        app,
        ["import", str(csv), "--task", str(task_file.path), "--arm", "left", "--step", "grasp_eggplant",
         "--object", "eggplant=0.5,0.25,0.78,30deg", "--origin", "0.9,0.3,0.6", "--gaps", "trim"],
    )
    assert imported.exit_code == 0, imported.output
    (item,) = learn(task_file, arm="left", step="grasp_eggplant")
    assert item.demo_source == "imported" and "tcp_quat" in item.filled
    # ~100 Hz real data with its jitter; 30 kernels follow it to a few millimetres
    assert item.errors.position_rmse_mm < 5.0
    assert item.errors.goal_position_mm < 2.0
    assert item.errors.orientation_rmse_deg < 1e-6 and item.errors.finger_rmse_deg < 1e-6  # constants, filled
    relative = to_frame(Pose(item.primitive.goal[:3], item.primitive.goal[3:7]), as_pose(DEMO_EGGPLANT_30))
    np.testing.assert_allclose(item.relative_goal.position, relative.position, atol=1e-12)
    assert "*" in format_fit_table(fit_table([item], task_file.task.name))


DEMO_EGGPLANT_30 = np.array([0.5, 0.25, 0.78, *rpy_to_quat((0.0, 0.0, 30.0))])



def test_shipped_recordings_are_learned(tmp_path: Path) -> None:
    # The scripted teacher's recordings shipped with the task (when present): learned on a copy.
    if not SHIPPED_RECORDINGS.is_dir():
        pytest.skip("recordings/cut_eggplant is not there (yet)")
    task_file = load_task(copy_shipped_task(tmp_path, primitives=False))
    learned = learn(task_file)
    assert len(learned) == 7
    for item in learned:  # a teacher's 0.5 mm tremor is smoothed away: RMSE below 2 mm
        assert item.demo_source == "simulated"
        assert item.errors.position_rmse_mm < 2.0 and item.errors.goal_position_mm < 1.0, item.name
        assert item.errors.orientation_rmse_deg < 1.0 and item.errors.finger_rmse_deg < 1.0, item.name


def test_run_says_whether_a_step_is_learned_first_or_again(tmp_path: Path) -> None:
    from dmpctl.task.staleness import learning_note

    task_file = load_task(copy_shipped_task(tmp_path, primitives=False))
    _, reasons = load_learned(task_file)
    assert reasons and all(learning_note(r).startswith("learned: ") and r.endswith(": no primitives yet") for r in reasons)
    assert learning_note("x.npz: the recording y.npz changed since it was learned") == "learned again: x.npz: the recording y.npz changed since it was learned"
