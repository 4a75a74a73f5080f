"""Goal frames: world <-> object round trips, goals that follow the object, offsets on its axes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dmpctl.maths import quat_angle
from dmpctl.task.frames import (
    IDENTITY,
    Pose,
    as_pose,
    compose,
    express_goal,
    frame_pose,
    from_frame,
    gravity_aligned,
    inverse,
    offset_fingers,
    place_goal,
    to_frame,
)


def random_pose(rng: np.random.Generator) -> Pose:
    quaternion = rng.normal(size=4)
    return Pose(rng.uniform(-1, 1, 3), quaternion / np.linalg.norm(quaternion))


def yaw(deg: float) -> np.ndarray:
    half = np.radians(deg) / 2
    return np.array([np.cos(half), 0.0, 0.0, np.sin(half)])


def assert_same_pose(a: Pose, b: Pose, tol: float = 1e-12) -> None:
    np.testing.assert_allclose(a.position, b.position, atol=tol)
    assert np.all(quat_angle(a.quaternion, b.quaternion) < 1e-7)


def test_to_frame_and_back_is_the_identity() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        world, frame = random_pose(rng), random_pose(rng)
        assert_same_pose(from_frame(to_frame(world, frame), frame), world)
        assert_same_pose(to_frame(from_frame(world, frame), frame), world)
        assert_same_pose(compose(inverse(frame), frame), IDENTITY)


def test_compose_agrees_with_scipy_rotation() -> None:
    rng = np.random.default_rng(1)
    a, b = random_pose(rng), random_pose(rng)
    ra = Rotation.from_quat(a.quaternion, scalar_first=True)
    rb = Rotation.from_quat(b.quaternion, scalar_first=True)
    expected_position = a.position + ra.apply(b.position)
    expected_quat = (ra * rb).as_quat(scalar_first=True)
    result = compose(a, b)
    np.testing.assert_allclose(result.position, expected_position, atol=1e-12)
    assert quat_angle(result.quaternion, expected_quat) < 1e-7


def test_vectorized_over_stacks() -> None:
    rng = np.random.default_rng(2)
    poses = [random_pose(rng) for _ in range(5)]
    stack = Pose(np.stack([p.position for p in poses]), np.stack([p.quaternion for p in poses]))
    frame = random_pose(rng)
    stacked = to_frame(stack, frame)
    for k, pose in enumerate(poses):
        single = to_frame(pose, frame)
        np.testing.assert_allclose(stacked.position[k], single.position, atol=1e-12)
        np.testing.assert_allclose(stacked.quaternion[k], single.quaternion, atol=1e-12)


def test_to_frame_of_a_known_case() -> None:
    # A board turned 90 deg about z at (0.5, 0, 0.75); a point 0.1 m in front of it (world +y).
    board = Pose(np.array([0.5, 0.0, 0.75]), yaw(90))
    relative = to_frame(Pose(np.array([0.5, 0.1, 0.75]), yaw(90)), board)
    np.testing.assert_allclose(relative.position, [0.1, 0.0, 0.0], atol=1e-12)
    assert quat_angle(relative.quaternion, IDENTITY.quaternion) < 1e-9


def test_goal_follows_a_moved_and_turned_object_exactly() -> None:
    rng = np.random.default_rng(3)
    demo_object = Pose(np.array([0.5, 0.25, 0.78]), yaw(10))
    demo_goal = Pose(np.array([0.46, 0.26, 0.80]), random_pose(rng).quaternion)
    relative = express_goal(demo_goal, demo_object)
    # The object moves 8 cm and turns by 35 deg more: the goal must keep its pose on the object.
    moved = Pose(np.array([0.58, 0.20, 0.78]), yaw(45))
    goal = place_goal(relative, moved)
    motion = compose(moved, inverse(demo_object))  # the rigid motion the object made
    assert_same_pose(goal, compose(motion, demo_goal))
    # Distance to the object's origin and orientation relative to the object are unchanged.
    assert np.linalg.norm(goal.position - moved.position) == pytest.approx(np.linalg.norm(demo_goal.position - demo_object.position))
    assert_same_pose(to_frame(goal, moved), to_frame(demo_goal, demo_object))
    # At the demonstrated pose the goal is the demonstrated one.
    assert_same_pose(place_goal(relative, demo_object), demo_goal)


def test_goal_that_does_not_rotate_with_its_frame_keeps_its_world_orientation() -> None:
    demo_object = Pose(np.array([0.5, 0.0, 0.75]), yaw(0))
    demo_goal = Pose(np.array([0.6, 0.0, 0.85]), yaw(20))
    relative = express_goal(demo_goal, demo_object, rotate_with_frame=False)
    turned = Pose(np.array([0.5, 0.0, 0.75]), yaw(90))
    goal = place_goal(relative, turned, rotate_with_frame=False)
    # the position follows the object (a point fixed on it), the orientation does not turn
    np.testing.assert_allclose(goal.position, [0.5, 0.1, 0.85], atol=1e-12)
    assert quat_angle(goal.quaternion, yaw(20)) < 1e-9
    # with rotation the orientation turns by the frame's 90 deg too
    turning = place_goal(express_goal(demo_goal, demo_object), turned)
    assert quat_angle(turning.quaternion, yaw(110)) < 1e-9


def test_position_offset_is_along_the_frames_current_axes() -> None:
    relative = Pose(np.zeros(3), IDENTITY.quaternion)
    frame = Pose(np.array([0.5, 0.0, 0.75]), yaw(90))
    goal = place_goal(relative, frame, position_offset=(0.02, 0.0, -0.01))
    # frame x points along world +y after a 90 deg yaw; z stays up
    np.testing.assert_allclose(goal.position, [0.5, 0.02, 0.74], atol=1e-12)
    tilted = Pose(np.zeros(3), Rotation.from_euler("x", 90, degrees=True).as_quat(scalar_first=True))
    goal = place_goal(relative, tilted, position_offset=(0.0, 0.0, -0.01))
    np.testing.assert_allclose(goal.position, [0.0, 0.01, 0.0], atol=1e-12)  # frame z is world -y
    world = place_goal(relative, frame_pose("world", {}), position_offset=(0.0, 0.0, -0.02))
    np.testing.assert_allclose(world.position, [0.0, 0.0, -0.02], atol=1e-15)


def test_finger_offsets_are_added() -> None:
    goal = np.linspace(0.0, 1.0, 15)
    offset = np.full(15, 0.2)
    np.testing.assert_allclose(offset_fingers(goal, offset), goal + 0.2)
    with pytest.raises(ValueError, match="shape"):
        offset_fingers(goal, np.zeros(14))


def test_as_pose_accepts_recording_rows_and_tracked_poses() -> None:
    row = np.array([0.1, 0.2, 0.3, 2.0, 0.0, 0.0, 0.0])
    pose = as_pose(row)
    np.testing.assert_allclose(pose.quaternion, [1, 0, 0, 0])  # normalized

    class Tracked:
        position = np.array([1.0, 2.0, 3.0])
        quaternion = np.array([0.0, 0.0, 0.0, 1.0])

    assert_same_pose(as_pose(Tracked()), Pose(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, 0.0, 1.0])))
    with pytest.raises(ValueError, match="pose"):
        as_pose(np.zeros(6))
    with pytest.raises(ValueError, match="quaternion"):
        as_pose((np.zeros(3), np.zeros(4)))
    with pytest.raises(KeyError, match="egplant"):
        frame_pose("egplant", {"eggplant": row})


def test_gravity_aligned_frame_keeps_position_and_heading_only() -> None:
    tilted = Pose(np.array([0.5, 0.2, 0.78]), rpy_to_quat_deg(20.0, -10.0, 35.0))
    frame = gravity_aligned(tilted)
    np.testing.assert_allclose(frame.position, tilted.position)
    # z up; x is the tilted x projected on the table
    axes = Rotation.from_quat(frame.quaternion, scalar_first=True).as_matrix()
    np.testing.assert_allclose(axes[:, 2], [0, 0, 1], atol=1e-12)
    x = Rotation.from_quat(tilted.quaternion, scalar_first=True).as_matrix()[:, 0]
    np.testing.assert_allclose(axes[:, 0], np.append(x[:2], 0) / np.linalg.norm(x[:2]), atol=1e-12)
    # a frame whose x points up takes its heading from z (here world -x: yaw 180 deg)
    up = Pose(np.zeros(3), Rotation.from_euler("y", -90, degrees=True).as_quat(scalar_first=True))
    assert quat_angle(gravity_aligned(up).quaternion, yaw(180)) < 1e-9
    # goal frames of objects are gravity-aligned; the world is the identity
    assert_same_pose(frame_pose("board", {"board": tilted}), frame)
    assert_same_pose(frame_pose("world", {"board": tilted}), IDENTITY)


def rpy_to_quat_deg(roll: float, pitch: float, yaw_deg: float) -> np.ndarray:
    return Rotation.from_euler("xyz", [roll, pitch, yaw_deg], degrees=True).as_quat(scalar_first=True)
