"""dmpctl.task.planning: a planned step starts at the arm's actual state, ends at the goal placed
at the objects' current poses plus offsets, at the speed asked, sampled like the simulator wants."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_learning import DEMO_OBJECTS, copy_task, set_default_dmp, step_entry, synthetic_recording

from dmpctl.errors import DmpctlError
from dmpctl.maths import angular_velocity_from_quats, matrix_from_quat, quat_angle
from dmpctl.task.frames import Pose, as_pose, compose, gravity_aligned, inverse
from dmpctl.task.learned import LearnedStep
from dmpctl.task.learning import learn
from dmpctl.task.loading import TaskFile
from dmpctl.task.planning import CONTROL_PERIOD, ArmState, ExecutionSettings, plan_step, step_goal
from dmpctl.task.recording import save
from dmpctl.task.schema import rpy_to_quat

STEPS = (("left", "grasp_eggplant"), ("left", "place_on_board"), ("right", "cut"), ("left", "final"))
MOVED = {
    "eggplant": np.array([0.58, 0.20, 0.78, *rpy_to_quat((0.0, 0.0, 60.0))]),  # +8 cm, turned 40 deg more
    "board": np.array([0.60, -0.12, 0.76, *rpy_to_quat((0.0, 0.0, -10.0))]),
    "knife": DEMO_OBJECTS["knife"],
}


def teach(task_file: TaskFile, steps=STEPS, duration: float = 10.0) -> dict[str, LearnedStep]:
    for arm, step in steps:
        save(synthetic_recording(task_file, arm, step, duration=duration), task_file.recording_path(arm, step), compress=False)
    return {item.name: item for arm, step in steps for item in learn(task_file, arm=arm, step=step)}


#: A user's corrections on top of what was learned (the shipped task has none: its presses are taught).
USER_OFFSETS = {("left", "place_on_board"): [0.0, 0.0, -0.01], ("right", "cut"): [0.0, 0.0, -0.03]}


def _with_user_offsets(data: dict) -> None:
    for (arm, name), offset in USER_OFFSETS.items():
        step_entry(data, arm, name)["goal"]["offset"] = {"position": offset}


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> tuple[TaskFile, dict[str, LearnedStep]]:
    task_file = copy_task(tmp_path_factory.mktemp("planning"), _with_user_offsets)
    return task_file, teach(task_file)


def moving_state(learned: LearnedStep) -> ArmState:
    """An arm 8 cm off the demo's start, turned and still moving (the previous step just ended)."""
    return ArmState(
        position=learned.primitive.start[:3] + np.array([0.05, -0.04, 0.05]),
        quaternion=rpy_to_quat((10.0, 80.0, 5.0)),
        fingers=np.full(15, 0.1),
        velocity=np.array([0.08, 0.0, -0.05, 0.0, 0.3, 0.0]),
        finger_velocity=np.full(15, 0.05),
    )


def test_reference_starts_at_the_actual_state(taught) -> None:
    task_file, learned = taught
    for name, item in learned.items():
        arm, step = name.split(".")
        state = moving_state(item)
        motion = plan_step(item, state, MOVED, ExecutionSettings.of_step(task_file.task, arm, step))
        np.testing.assert_allclose(motion.position[0], state.position, atol=1e-12)
        assert quat_angle(motion.quaternion[0], state.quaternion) < 1e-9
        np.testing.assert_allclose(motion.fingers[0], state.fingers, atol=1e-12)
        np.testing.assert_allclose(motion.velocity[0], state.velocity, atol=1e-9)
        np.testing.assert_allclose(motion.finger_velocity[0], state.finger_velocity, atol=1e-9)


def test_reference_ends_at_the_goal_at_the_objects_current_pose_plus_offsets(taught) -> None:
    task_file, learned = taught
    for name, item in learned.items():
        arm, step = name.split(".")
        settings = ExecutionSettings.of_step(task_file.task, arm, step)
        motion = plan_step(item, moving_state(item), MOVED, settings)
        # the goal, computed independently: the demo's goal carried along by the object's motion
        demo_goal = Pose(item.primitive.goal[:3], item.primitive.goal[3:7])
        if item.goal_frame == "world":
            expected, axes = demo_goal, np.eye(3)
        else:
            moved = as_pose(MOVED[item.goal_frame])
            expected = compose(compose(moved, inverse(as_pose(DEMO_OBJECTS[item.goal_frame]))), demo_goal)
            axes = matrix_from_quat(moved.quaternion)
        expected_position = expected.position + axes @ settings.position_offset
        np.testing.assert_allclose(motion.goal.position, expected_position, atol=1e-12, err_msg=name)
        assert quat_angle(motion.goal.quaternion, expected.quaternion) < 1e-6, name  # recordings store float32 poses
        np.testing.assert_allclose(motion.goal_fingers, item.primitive.goal[7:] + task_file.task.finger_offset(arm, step), atol=1e-12)
        # ... and the reference gets there, at rest (tolerance: 0.05 mm, 0.01 deg, 1 mrad)
        assert np.linalg.norm(motion.position[-1] - motion.goal.position) < 5e-5, name
        assert np.degrees(quat_angle(motion.quaternion[-1], motion.goal.quaternion)) < 0.01, name
        assert np.abs(motion.fingers[-1] - motion.goal_fingers).max() < 1e-3, name
        assert np.linalg.norm(motion.velocity[-1, :3]) < 2e-3, name


def test_offsets_are_those_of_the_task_file(taught) -> None:
    task_file, learned = taught
    no_offset = ExecutionSettings(np.zeros(3), np.zeros(15), speed=2.0)
    for name, board in (("left.place_on_board", MOVED["board"]), ("right.cut", np.array([0.6, -0.12, 0.76, *rpy_to_quat((5.0, 10.0, 30.0))]))):
        arm, step = name.split(".")
        spec = task_file.task.step(arm, step)
        settings = ExecutionSettings.of_step(task_file.task, arm, step)
        np.testing.assert_array_equal(settings.position_offset, spec.goal.offset.position)
        np.testing.assert_array_equal(settings.finger_offset, task_file.task.finger_offset(arm, step))
        assert np.any(settings.position_offset != 0.0), "the user's correction presses on the board here"
        objects = dict(MOVED, board=board)
        pressed, pressed_fingers = step_goal(learned[name], objects, settings)
        plain, plain_fingers = step_goal(learned[name], objects, no_offset)
        # along the board's gravity-aligned axes: x, y turned by its yaw, z straight up
        axes = matrix_from_quat(gravity_aligned(as_pose(board)).quaternion)
        np.testing.assert_allclose(pressed.position - plain.position, axes @ settings.position_offset, atol=1e-12)
        assert pressed.position[2] - plain.position[2] == pytest.approx(settings.position_offset[2], abs=1e-12)
        np.testing.assert_allclose(pressed_fingers - plain_fingers, settings.finger_offset, atol=1e-12)
    # The shipped grasp squeezes through its commanded finger targets (learned from hand_target),
    # not through an extra offset (measured: +0.2 rad lost the eggplant); abductions never get one.
    squeeze = ExecutionSettings.of_step(task_file.task, "left", "grasp_eggplant").finger_offset
    np.testing.assert_array_equal(squeeze, task_file.task.finger_offset("left", "grasp_eggplant"))
    assert np.all(squeeze[[0, 3, 6, 9, 12]] == 0.0)


def test_only_position_and_heading_of_an_object_matter(taught) -> None:
    # An eggplant that rolled about its long axis, a board seen tilted by the tracker: same goals.
    task_file, learned = taught
    for name, frame in (("left.grasp_eggplant", "eggplant"), ("left.place_on_board", "board")):
        arm, step = name.split(".")
        settings = ExecutionSettings.of_step(task_file.task, arm, step)
        flat, _ = step_goal(learned[name], MOVED, settings)
        yaw = {"eggplant": 60.0, "board": -10.0}[frame]
        rolled = dict(MOVED, **{frame: np.array([*MOVED[frame][:3], *rpy_to_quat((25.0, -8.0, yaw))])})
        goal, _ = step_goal(learned[name], rolled, settings)
        np.testing.assert_allclose(goal.position, flat.position, atol=1e-12)
        assert quat_angle(goal.quaternion, flat.quaternion) < 1e-9


def test_speed_and_duration(taught, tmp_path: Path) -> None:
    task_file, learned = taught
    item = learned["left.final"]
    state = moving_state(item)
    default = plan_step(item, state, MOVED, ExecutionSettings.of_step(task_file.task, "left", "final"))
    speed = task_file.task.step("left", "final").speed
    assert default.duration == pytest.approx(round(10.0 / speed, 3))  # 10 s taught, run at the step's speed
    assert len(default) == round(10.0 / speed / CONTROL_PERIOD) + 1
    taught_speed = plan_step(item, state, MOVED, ExecutionSettings.of_step(task_file.task, "left", "final", speed=1.0))
    assert len(taught_speed) == 10001
    odd = plan_step(item, state, MOVED, ExecutionSettings(np.zeros(3), np.zeros(15), speed=3.0))
    assert len(odd) == round(10.0 / 3.0 / CONTROL_PERIOD) + 1  # whole control periods
    def fixed_duration(data: dict) -> None:
        entry = step_entry(data, "left", "final")
        entry.pop("speed", None)
        entry["duration"] = 4.0

    fixed_file = copy_task(tmp_path, fixed_duration)
    fixed = ExecutionSettings.of_step(fixed_file.task, "left", "final", speed=1.0)
    assert fixed.duration == 4.0 and fixed.speed is None  # a fixed duration wins over a speed override
    assert len(plan_step(item, state, MOVED, fixed)) == 4001


def test_faster_execution_follows_the_demonstrated_path(taught) -> None:
    task_file, learned = taught
    for arm, step in (("left", "grasp_eggplant"), ("right", "cut")):
        item = learned[f"{arm}.{step}"]
        demo = synthetic_recording(task_file, arm, step)
        state = ArmState(position=demo.tcp_pos[0], quaternion=demo.tcp_quat[0], fingers=demo.hand_q[0])
        # without the offsets (the cut's aims 2 cm lower), at the default speed 2
        motion = plan_step(item, state, DEMO_OBJECTS, ExecutionSettings(np.zeros(3), np.zeros(15), speed=2.0))
        # twice as fast: sample k of the run is sample 2k of the demonstration
        error = np.linalg.norm(motion.position - demo.tcp_pos[::2], axis=1)
        assert error.max() < 1e-3, step
        assert np.degrees(quat_angle(motion.quaternion, demo.tcp_quat[::2])).max() < 0.1, step
        demo_speed = np.linalg.norm(np.gradient(demo.tcp_pos, demo.t, axis=0), axis=1).max()
        assert np.linalg.norm(motion.velocity[:, :3], axis=1).max() == pytest.approx(2 * demo_speed, rel=0.01)


def test_reference_is_sampled_as_the_simulator_wants(taught) -> None:
    task_file, learned = taught
    item = learned["left.grasp_eggplant"]
    motion = plan_step(item, moving_state(item), MOVED, ExecutionSettings.of_step(task_file.task, "left", "grasp_eggplant"))
    n = len(motion)
    np.testing.assert_allclose(motion.t, np.arange(n) * CONTROL_PERIOD, atol=1e-15)
    assert motion.position.shape == (n, 3) and motion.quaternion.shape == (n, 4)
    assert motion.velocity.shape == (n, 6) and motion.fingers.shape == (n, 15)
    np.testing.assert_allclose(np.linalg.norm(motion.quaternion, axis=1), 1.0, atol=1e-12)
    # velocities are those of the sampled path: linear, angular (world frame), fingers
    linear = np.gradient(motion.position, motion.t, axis=0)
    assert np.abs(linear[1:-1] - motion.velocity[1:-1, :3]).max() < 1e-4
    angular = angular_velocity_from_quats(motion.t, motion.quaternion)
    assert np.abs(angular[1:-1] - motion.velocity[1:-1, 3:]).max() < 1e-3
    fingers = np.gradient(motion.fingers, motion.t, axis=0)
    assert np.abs(fingers[1:-1] - motion.finger_velocity[1:-1]).max() < 1e-3


def test_reference_for_the_simulator(taught) -> None:
    pytest.importorskip("mujoco")
    from dmpctl.sim import commands

    assert commands.CONTROL_PERIOD == CONTROL_PERIOD
    task_file, learned = taught
    item = learned["right.cut"]
    motion = plan_step(item, moving_state(item), MOVED, ExecutionSettings.of_step(task_file.task, "right", "cut"))
    reference = motion.reference()
    assert isinstance(reference, commands.Reference)
    assert len(reference) == len(motion) and reference.duration == pytest.approx(motion.duration)
    np.testing.assert_array_equal(reference.position, motion.position)
    np.testing.assert_allclose(reference.quaternion, motion.quaternion, atol=1e-15)
    np.testing.assert_array_equal(reference.velocity, motion.velocity)
    np.testing.assert_array_equal(reference.fingers, motion.fingers)


def test_planning_is_deterministic(taught) -> None:
    task_file, learned = taught
    item = learned["left.place_on_board"]
    settings = ExecutionSettings.of_step(task_file.task, "left", "place_on_board")
    a = plan_step(item, moving_state(item), MOVED, settings)
    b = plan_step(item, moving_state(item), {k: v.copy() for k, v in MOVED.items()}, settings)
    for name in ("t", "position", "quaternion", "velocity", "fingers", "finger_velocity"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_goal_that_does_not_rotate_with_the_board(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path, lambda data: step_entry(data, "left", "release")["goal"].update(rotate_with_frame=False))
    (item,) = teach(task_file, steps=(("left", "release"),)).values()
    assert item.goal_frame == "board" and not item.rotate_with_frame
    turned = dict(MOVED, board=np.array([0.55, -0.05, 0.76, *rpy_to_quat((0.0, 0.0, 50.0))]))
    goal, _ = step_goal(item, turned, ExecutionSettings(np.zeros(3), np.zeros(15), speed=2.0))
    demo_goal_quat = item.primitive.goal[3:7]
    assert quat_angle(goal.quaternion, demo_goal_quat) < 1e-9  # orientation kept in the world
    # the position turned with the board about its origin (45 deg more than at the demo)
    demo_board = as_pose(DEMO_OBJECTS["board"])
    radius = item.primitive.goal[:3] - demo_board.position
    expected = demo_board.position + matrix_from_quat(rpy_to_quat((0.0, 0.0, 45.0))) @ radius
    np.testing.assert_allclose(goal.position, expected, atol=1e-12)


def test_untracked_goal_frame_and_bad_states_are_refused(taught) -> None:
    task_file, learned = taught
    item = learned["left.grasp_eggplant"]
    settings = ExecutionSettings.of_step(task_file.task, "left", "grasp_eggplant")
    with pytest.raises(DmpctlError, match="left.grasp_eggplant: no tracked pose of 'eggplant'"):
        plan_step(item, moving_state(item), {"board": MOVED["board"]}, settings)
    with pytest.raises(ValueError, match="fingers must be 15"):
        ArmState(position=np.zeros(3), quaternion=np.array([1.0, 0, 0, 0]), fingers=np.zeros(14))
    with pytest.raises(ValueError, match="exactly one of speed and duration"):
        ExecutionSettings(np.zeros(3), np.zeros(15))


@pytest.mark.parametrize("mode", ["so3", "components"])
def test_sign_of_the_actual_quaternion_does_not_matter(tmp_path: Path, mode: str) -> None:
    # q and -q are one orientation: a tracker may report either; the reference must not swing.
    task_file = copy_task(tmp_path, set_default_dmp(orientation=mode))
    (item,) = teach(task_file, steps=(("left", "final"),)).values()
    settings = ExecutionSettings.of_step(task_file.task, "left", "final")
    state = moving_state(item)
    flipped = ArmState(position=state.position, quaternion=-state.quaternion, fingers=state.fingers,
                       velocity=state.velocity, finger_velocity=state.finger_velocity)
    a = plan_step(item, state, MOVED, settings)
    b = plan_step(item, flipped, MOVED, settings)
    assert np.degrees(quat_angle(a.quaternion, b.quaternion)).max() < 1e-6
    np.testing.assert_allclose(a.velocity, b.velocity, atol=1e-9)
    assert np.linalg.norm(b.velocity[:, 3:], axis=1).max() < 2.0  # rad/s: no half-turn swing


def test_path_frame_turns_the_whole_demonstrated_path_with_the_goal_frame(taught) -> None:
    """``goal.path: frame`` (the cut): for an eggplant moved and turned, from a start carried by
    the same rigid motion, the planned path is the demonstrated placement's plan carried along;
    with ``path: world`` only the goal follows, and the stroke keeps its world direction."""
    import dataclasses

    task_file, learned = taught
    item = learned["right.cut"]
    settings = ExecutionSettings.of_step(task_file.task, "right", "cut")
    assert settings.path == "frame"  # the shipped task's cut
    demo_frame = gravity_aligned(as_pose(DEMO_OBJECTS["eggplant"]))
    moved_frame = gravity_aligned(as_pose(MOVED["eggplant"]))
    motion = compose(moved_frame, inverse(demo_frame))  # demonstrated placement -> moved placement
    turn = matrix_from_quat(motion.quaternion)
    at_demo = moving_state(item)
    carried = compose(motion, Pose(at_demo.position, at_demo.quaternion))
    velocity = np.concatenate((turn @ at_demo.velocity[:3], turn @ at_demo.velocity[3:]))
    moved_state = ArmState(carried.position, carried.quaternion, at_demo.fingers, velocity, at_demo.finger_velocity)
    reference = plan_step(item, at_demo, DEMO_OBJECTS, settings)
    expected = compose(motion, Pose(reference.position, reference.quaternion))
    turned = plan_step(item, moved_state, MOVED, settings)
    np.testing.assert_allclose(turned.position, expected.position, atol=1e-9)
    assert quat_angle(turned.quaternion, expected.quaternion).max() < 1e-7
    np.testing.assert_allclose(turned.velocity[:, :3], reference.velocity[:, :3] @ turn.T, atol=1e-9)
    world = plan_step(item, moved_state, MOVED, dataclasses.replace(settings, path="world"))
    np.testing.assert_allclose(world.goal.position, turned.goal.position, atol=1e-12)  # the same goal ...
    assert np.linalg.norm(world.position - expected.position, axis=1).max() > 0.01  # ... another path


def test_a_motion_continued_to_the_same_goal_is_the_motion(taught) -> None:
    """``continue_step`` at any sample with the objects where they were: the same reference, to
    rounding (the DMP's own state and phase at that sample, the forcing scaled from its start)."""
    from dmpctl.task.planning import continue_step

    task_file, learned = taught
    for name, item in learned.items():
        arm, step = name.split(".")
        settings = ExecutionSettings.of_step(task_file.task, arm, step)
        motion = plan_step(item, moving_state(item), MOVED, settings)
        for k in (0, 1, len(motion) // 3, len(motion) - 1):
            again = continue_step(item, motion, k, MOVED, settings)
            assert len(again) == len(motion) and np.array_equal(again.t, motion.t)
            np.testing.assert_allclose(again.position, motion.position, atol=1e-9, err_msg=f"{name} at {k}")
            assert quat_angle(again.quaternion, motion.quaternion).max() < 1e-8
            np.testing.assert_allclose(again.velocity, motion.velocity, atol=1e-7)
            np.testing.assert_allclose(again.fingers, motion.fingers, atol=1e-9)


def test_a_goal_that_moves_while_the_step_runs_is_followed_smoothly(taught) -> None:
    """The eggplant moved by 3 cm a third into the grasp: the continued reference is the old one
    up to the switch, continuous there (position and velocity), and ends at the goal of the new
    pose, as a plan made for the new pose from the start would."""
    from dmpctl.task.planning import continue_step

    task_file, learned = taught
    item = learned["left.grasp_eggplant"]
    settings = ExecutionSettings.of_step(task_file.task, "left", "grasp_eggplant")
    motion = plan_step(item, moving_state(item), MOVED, settings)
    nudged = dict(MOVED, eggplant=MOVED["eggplant"] + np.array([0.03, -0.01, 0, 0, 0, 0, 0]))
    k = len(motion) // 3
    followed = continue_step(item, motion, k, nudged, settings)
    np.testing.assert_array_equal(followed.position[:k], motion.position[:k])
    np.testing.assert_allclose(followed.position[k], motion.position[k], atol=1e-12)  # no jump ...
    np.testing.assert_allclose(followed.velocity[k], motion.velocity[k], atol=1e-9)  # ... in velocity either
    step = np.linalg.norm(np.diff(followed.position, axis=0), axis=1)
    assert step.max() < 1.5 * np.linalg.norm(np.diff(motion.position, axis=0), axis=1).max() + 1e-4  # smooth
    fresh = plan_step(item, moving_state(item), nudged, settings)
    np.testing.assert_allclose(followed.goal.position, fresh.goal.position, atol=1e-12)
    assert np.linalg.norm(followed.position[-1] - fresh.goal.position) < 2e-3  # it gets there
    assert np.linalg.norm(followed.goal.position - motion.goal.position) == pytest.approx(np.hypot(0.03, 0.01), abs=1e-9)
