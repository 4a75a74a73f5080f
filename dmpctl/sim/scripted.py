"""Scripted 1 kHz references (minimum-jerk segments) for tests and set-up motions.

The DMPs produce references of the same shape; these stand in for them where a motion is
scripted rather than taught.
"""

from __future__ import annotations

import numpy as np

from dmpctl.sim.commands import CONTROL_PERIOD, Reference


def _slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Quaternions along the shortest arc at phases s, the arc's world axis and angle."""
    q0 = q0 / np.linalg.norm(q0)
    q1 = q1 / np.linalg.norm(q1)
    if q0 @ q1 < 0:
        q1 = -q1
    # relative rotation r = q1 ⊗ q0⁻¹ (world frame)
    w0, v0 = q0[0], q0[1:]
    w1, v1 = q1[0], q1[1:]
    rw = w1 * w0 + v1 @ v0
    rv = w0 * v1 - w1 * v0 - np.cross(v1, v0)
    angle = 2.0 * np.arctan2(np.linalg.norm(rv), rw)
    axis = rv / np.linalg.norm(rv) if np.linalg.norm(rv) > 1e-12 else np.array([1.0, 0.0, 0.0])
    half = 0.5 * angle * s
    dq = np.column_stack([np.cos(half), np.sin(half)[:, None] * axis])  # (N, 4)
    # dq ⊗ q0
    w, v = dq[:, 0], dq[:, 1:]
    out = np.empty((len(s), 4))
    out[:, 0] = w * w0 - v @ v0
    out[:, 1:] = w[:, None] * v0 + w0 * v + np.cross(v, v0)
    return out, axis, angle


def minimum_jerk_reference(
    start_position: np.ndarray, start_quaternion: np.ndarray,
    goal_position: np.ndarray, goal_quaternion: np.ndarray, duration: float,
    start_fingers: np.ndarray | None = None, goal_fingers: np.ndarray | None = None,
) -> Reference:
    """A straight, minimum-jerk TCP move with slerped orientation, velocities included."""
    if duration <= 0:
        raise ValueError("a reference needs a positive duration")
    n = int(round(duration / CONTROL_PERIOD)) + 1
    tau = np.linspace(0.0, 1.0, n)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / duration
    p0, p1 = np.asarray(start_position, float), np.asarray(goal_position, float)
    position = p0 + s[:, None] * (p1 - p0)
    quaternion, axis, angle = _slerp(np.asarray(start_quaternion, float), np.asarray(goal_quaternion, float), s)
    velocity = np.column_stack([ds[:, None] * (p1 - p0), (ds * angle)[:, None] * axis])
    fingers = None
    if goal_fingers is not None:
        f0 = np.asarray(goal_fingers if start_fingers is None else start_fingers, float)
        fingers = f0 + s[:, None] * (np.asarray(goal_fingers, float) - f0)
    return Reference(position, quaternion, velocity, fingers)


def concatenate(references: list[Reference]) -> Reference:
    """Join references end to end (each starts where the previous one ends)."""
    with_fingers = [r.fingers is not None for r in references]
    if any(with_fingers) and not all(with_fingers):
        raise ValueError("either all references carry finger targets or none does")
    return Reference(
        np.concatenate([r.position for r in references]),
        np.concatenate([r.quaternion for r in references]),
        np.concatenate([r.velocity for r in references]),
        np.concatenate([r.fingers for r in references]) if all(with_fingers) else None,
    )


# --- scripted grasps -----------------------------------------------------------------------------

#: Left-hand top grasp of a long round object lying on a surface (tuned in trials on the DLR-HIT
#: model with the shipped scene's eggplant, 44 mm thick): palm down, fingers along the object's
#: +x, pitched 25 deg fingers-down so that the thumb's knuckle clears the table; the index and
#: little fingers straddle it and close on its sides.
TOP_GRASP_PITCH = np.deg2rad(25.0)
#: Where along the object (its local x) and how far above its axis (TCP frame x) the TCP goes.
TOP_GRASP_ALONG = -0.085
TOP_GRASP_ABOVE = -0.035


def _rotation_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rotation).ravel())
    return q


def left_hand_fingers(spread: float, flexion: float, thumb_flexion: float) -> np.ndarray:
    """Left finger targets: index and little abducted outward by ``spread`` (negative: squeeze
    inward), all fingers flexed by ``flexion`` (proximal) and 0.9 ``flexion`` (medial)."""
    fingers = np.tile([0.0, flexion, 0.9 * flexion], 5)
    fingers[0:3] = [-0.26 if spread < 0 else 0.26, thumb_flexion, 0.2 if spread >= 0 else 0.4]
    fingers[3] = -spread  # index j0: negative is outward on the left hand
    fingers[12] = spread  # little j0: positive is outward
    fingers[9] = 0.5 * spread  # ring follows the little finger half-way
    return fingers


#: The top grasp's finger targets: spread to straddle the object, then closed on it (a squeeze).
WRAP_PRESHAPE = left_hand_fingers(0.26, 0.3, 0.6)
WRAP_SQUEEZE = left_hand_fingers(-0.15, 1.0, 0.7)


def top_grasp_pose(object_position: np.ndarray, object_rotation: np.ndarray, along: float = TOP_GRASP_ALONG,
                   above: float = TOP_GRASP_ABOVE, pitch: float = TOP_GRASP_PITCH) -> tuple[np.ndarray, np.ndarray]:
    """Left TCP pose (position, quaternion) that grasps a long object lying on a surface from above.

    The hand's fingers point along the object's +x; the pose follows the object's yaw (its x axis
    projected on the table). The TCP is ``along`` the object's x from its frame and ``above``
    its axis along the palm normal, fingers pitched down by ``pitch`` (rad).
    """
    axis = object_rotation[:, 0].copy()
    axis[2] = 0.0
    axis /= np.linalg.norm(axis)
    # Palm normal down, palm y = world direction 90 deg to the left of the fingers, fingers = axis.
    fingers = axis
    palm_y = np.cross(fingers, [0.0, 0.0, -1.0])
    base = np.column_stack([[0.0, 0.0, -1.0], palm_y, fingers])
    rotation = _axis_angle_matrix(palm_y, pitch) @ base
    point = object_position + object_rotation @ np.array([along, 0.0, 0.0])
    position = point - rotation @ np.array([above, 0.0, 0.0])
    return position, _quaternion(rotation)


def _axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def move_tcp(sim, side: str, position: np.ndarray, quaternion: np.ndarray | None = None,
             duration: float = 1.0, fingers: np.ndarray | None = None, settle: float = 0.3,
             record: bool = False):
    """Execute a minimum-jerk TCP move from the measured pose and wait for it (plus ``settle``).

    Returns the ``ArmRecording`` when ``record`` is set. A convenience for scripts and tests.
    """
    from concurrent.futures import Future

    from dmpctl.sim.commands import ExecuteReference

    p0, q0 = sim.tcp_pose(side)
    arm = sim.index.side_index(side)
    f0 = sim.controller.finger_target[arm].copy()
    reference = minimum_jerk_reference(p0, q0, position, q0 if quaternion is None else quaternion, duration,
                                       f0, f0 if fingers is None else fingers)
    result: Future | None = Future() if record else None
    sim.submit(ExecuteReference(side, reference, record=record, result=result))
    sim.run(duration + settle)
    return result.result() if result is not None else None


class Cutter:
    """A tool held by a hand, kept as it is now held (its frame aligned with the world's),
    positioned by a point of it (``point``, in the tool's frame, e.g. on a blade's edge):
    scripted cutting strokes for tests and benchmarks. ``tool``: the tool's body (default: the
    cutting model's, ``sim.cutting.spec.tool_body``)."""

    def __init__(self, sim, point: np.ndarray, side: str = "right", tool: str | None = None) -> None:
        import mujoco

        d, m = sim.data, sim.model
        if tool is None:
            if sim.cutting is None:
                raise ValueError("Cutter: name the tool's body (the simulation has no cutting model)")
            tool = sim.cutting.spec.tool_body
        self.point = np.asarray(point, float)
        tcp = sim.index.tcp_site[sim.index.side_index(side)]
        R_tcp = d.site_xmat[tcp].reshape(3, 3)
        body = m.body(tool).id
        self.tool_in_tcp = R_tcp.T @ (d.xpos[body] - d.site_xpos[tcp])
        self.rotation = (R_tcp.T @ d.xmat[body].reshape(3, 3)).T  # TCP rotation for a tool aligned with the world
        self.quaternion = np.zeros(4)
        mujoco.mju_mat2Quat(self.quaternion, self.rotation.ravel())

    def tcp_for(self, edge_point: np.ndarray) -> np.ndarray:
        """The TCP position that puts ``point`` at ``edge_point`` (world)."""
        return edge_point - self.point - self.rotation @ self.tool_in_tcp
