"""Pure-numpy maths shared by the DMPs and the robot code: unit quaternions (w, x, y, z)."""

from dmpctl.maths.rotations import (
    angular_velocity_from_quats,
    canonical,
    carry_motion,
    left_jacobian,
    left_jacobian_inverse,
    make_sign_continuous,
    matrix_from_quat,
    quat_angle,
    quat_conjugate,
    quat_exp,
    quat_from_matrix,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_slerp,
    skew,
)

__all__ = [
    "angular_velocity_from_quats",
    "canonical",
    "carry_motion",
    "left_jacobian",
    "left_jacobian_inverse",
    "make_sign_continuous",
    "matrix_from_quat",
    "quat_angle",
    "quat_conjugate",
    "quat_exp",
    "quat_from_matrix",
    "quat_log",
    "quat_multiply",
    "quat_normalize",
    "quat_slerp",
    "skew",
]
