"""Goal frames: a step's goal is learned relative to an object and re-placed where it is now.

A pose is a pair ``(position (3,), quaternion (4,) wxyz)`` in the world frame; the functions
also take stacks ``(..., 3)`` / ``(..., 4)``. ``frame ∘ relative`` maps a pose given in the
frame of an object (whose world pose is ``frame``) to the world:
``p = p_frame + R_frame p_rel``, ``q = q_frame * q_rel``.

What a step's goal does (``docs/task-files.md``, ``dmpctl/task/schema.py``):

- ``goal.frame``: ``world`` or a tracked object; the learned goal moves with that object's
  current tracked pose. An object's goal frame is its *gravity-aligned* frame
  (:func:`gravity_aligned`): origin at the object's frame, z up, x along the object's x
  projected on the table (its yaw). The scripted teacher places a step's waypoints in the same
  frame (``dmpctl/task/teaching.py``), so a goal lands where the task file's waypoints put it,
  and an eggplant that rolled about its long axis (or a tracker's tilt noise) does not tilt the
  grasp: for objects on a table only position and yaw matter.
- ``goal.rotate_with_frame`` (default true): the goal orientation turns with the frame (its
  yaw). When false only the position follows the frame (as a point fixed in it); the
  orientation stays the demonstrated world orientation.
- ``goal.offset.position``: metres along the goal frame's axes (x, y along the object's
  heading on the table, z up: a press of z = -0.01 aims 1 cm straight down), added after the
  goal is placed; ``goal.offset.fingers``: radians added to the finger goal.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dmpctl.maths import matrix_from_quat, quat_conjugate, quat_multiply, quat_normalize

WORLD = "world"
#: How an object's goal frame is made from its tracked pose (primitives files record it).
FRAME_CONVENTION = "gravity-aligned"


class Pose(NamedTuple):
    """A world (or relative) pose: position (3,) in m and unit quaternion (4,) (w, x, y, z)."""

    position: NDArray[np.float64]
    quaternion: NDArray[np.float64]


IDENTITY = Pose(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))


def as_pose(value: Any) -> Pose:
    """A :class:`Pose` from a pair ``(position, quaternion)``, a 7-vector ``x, y, z, qw, qx, qy, qz``
    (a recording's ``objects`` row) or anything with ``.position`` and ``.quaternion`` (a tracked
    pose of the simulator). The quaternion is normalized; a non-finite or zero one is refused."""
    if hasattr(value, "position") and hasattr(value, "quaternion"):
        position, quaternion = value.position, value.quaternion
    elif isinstance(value, (tuple, list)) and len(value) == 2:
        position, quaternion = value
    else:
        array = np.asarray(value, dtype=float)
        if array.shape[-1:] != (7,):
            raise ValueError(f"a pose is (position, quaternion) or 7 values x, y, z, qw, qx, qy, qz; got shape {array.shape}")
        position, quaternion = array[..., :3], array[..., 3:]
    position = np.array(position, dtype=float)
    quaternion = np.asarray(quaternion, dtype=float)
    if position.shape[-1:] != (3,) or quaternion.shape[-1:] != (4,) or position.shape[:-1] != quaternion.shape[:-1]:
        raise ValueError(f"a pose needs position (..., 3) and quaternion (..., 4), got {position.shape} and {quaternion.shape}")
    if not np.all(np.isfinite(position)):
        raise ValueError(f"pose position has NaN or infinity: {position}")
    return Pose(position, quat_normalize(quaternion))


def compose(a: Any, b: Any) -> Pose:
    """``a ∘ b``: the pose ``b``, given in the frame ``a``, expressed where ``a`` is expressed."""
    a, b = as_pose(a), as_pose(b)
    position = a.position + np.einsum("...ij,...j->...i", matrix_from_quat(a.quaternion), b.position)
    return Pose(position, quat_normalize(quat_multiply(a.quaternion, b.quaternion)))


def inverse(pose: Any) -> Pose:
    """The inverse transform: ``compose(inverse(a), a)`` is the identity."""
    pose = as_pose(pose)
    conjugate = quat_conjugate(pose.quaternion)
    position = -np.einsum("...ij,...j->...i", matrix_from_quat(conjugate), pose.position)
    return Pose(position, conjugate)


def to_frame(world_pose: Any, frame: Any) -> Pose:
    """A world pose expressed in the frame whose world pose is ``frame``: ``frame⁻¹ ∘ pose``."""
    return compose(inverse(frame), world_pose)


def from_frame(relative_pose: Any, frame: Any) -> Pose:
    """A pose given in ``frame`` back in the world: ``frame ∘ relative``."""
    return compose(frame, relative_pose)


def express_goal(world_goal: Any, frame: Any, rotate_with_frame: bool = True) -> Pose:
    """The demonstrated goal as learned: relative to the goal frame at the demonstration.

    With ``rotate_with_frame`` the whole pose is relative; without, only the position is
    (the returned quaternion is the demonstrated world orientation, kept as it is).
    """
    world_goal = as_pose(world_goal)
    relative = to_frame(world_goal, frame)
    return relative if rotate_with_frame else Pose(relative.position, world_goal.quaternion)


def place_goal(
    relative_goal: Any,
    frame: Any,
    rotate_with_frame: bool = True,
    position_offset: ArrayLike = (0.0, 0.0, 0.0),
) -> Pose:
    """The goal in the world for the frame's current pose (inverse of :func:`express_goal`),
    plus ``position_offset`` in metres along the frame's current axes."""
    relative_goal, frame = as_pose(relative_goal), as_pose(frame)
    placed = from_frame(relative_goal, frame)
    if not rotate_with_frame:
        placed = Pose(placed.position, relative_goal.quaternion)
    offset = np.asarray(position_offset, dtype=float)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)):
        raise ValueError(f"position_offset must be 3 finite numbers (m), got {position_offset!r}")
    return Pose(placed.position + matrix_from_quat(frame.quaternion) @ offset, placed.quaternion)


def offset_fingers(goal_fingers: ArrayLike, finger_offset: ArrayLike) -> NDArray[np.float64]:
    """The finger goal (15,) plus the step's finger offset (rad): a squeeze aims further closed.

    Not clipped to the joint ranges: a target beyond what the fingers reach is what makes the
    low-gain finger controllers press (the paper's section 5.4).
    """
    goal = np.asarray(goal_fingers, dtype=float)
    offset = np.asarray(finger_offset, dtype=float)
    if goal.shape != offset.shape:
        raise ValueError(f"finger goal {goal.shape} and offset {offset.shape} differ in shape")
    return goal + offset


def gravity_aligned(pose: Any) -> Pose:
    """The frame at the pose's position with z up and x along the pose's x projected on the
    horizontal (its yaw); when that x points (nearly) straight up or down, the pose's z gives
    the heading. Same convention as the scripted teacher's waypoint frames."""
    pose = as_pose(pose)
    rotation = matrix_from_quat(pose.quaternion)
    heading = rotation[:2, 0] if np.hypot(*rotation[:2, 0]) > 1e-3 else rotation[:2, 2]
    half_yaw = 0.5 * math.atan2(heading[1], heading[0])
    return Pose(pose.position.copy(), np.array([math.cos(half_yaw), 0.0, 0.0, math.sin(half_yaw)]))


def frame_pose(frame: str, objects: Mapping[str, Any]) -> Pose:
    """The current world pose of a goal frame: identity for ``world``, else the gravity-aligned
    frame of the object's tracked pose (``objects[frame]``)."""
    if frame == WORLD:
        return IDENTITY
    if frame not in objects:
        known = ", ".join(sorted(objects)) or "none"
        raise KeyError(f"no tracked pose of {frame!r} (tracked: {known})")
    return gravity_aligned(objects[frame])
