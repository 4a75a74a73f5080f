"""Darias' published numbers: the single source for the MJCF generator and for the controller.

MJCF has no velocity limits, so they live here, next to the joint ranges and torque limits the
generator writes into ``robots/darias/darias.xml``. Every number names its source; where no
source exists (Darias' mounting, finger link masses) the value is our estimate and says so.

Sources
- [LWR]  KUKA LWR III / LWR 4 kinematics, P. Corke's Robotics Toolbox ``mdl_LWR`` and public
         LWR URDFs (base split 0.11 + 0.2005 m); limits as in public ROS LWR 4+ descriptions.
- [ISIR] CAD-derived link masses of the ISIR LWR description (inertias there are implausible,
         so ours come from the link shapes).
- [HIT]  Liu et al., "Multisensory five-finger dexterous hand: The DLR/HIT Hand II", IROS 2008,
         and the joint ranges/torques of public DLR-HIT II descriptions.
- [MOUNT] our proposal for Darias' torso (no public data): a reachability study over the table.
"""

from __future__ import annotations

import numpy as np

from dmpctl.robot.contract import ACTUATED_FINGER_LINK_JOINTS, ARM_JOINTS, FINGER_LINK_JOINTS, FINGERS, SIDES

__all__ = ["ARM_JOINTS", "FINGERS", "SIDES"]  # the contract's names, used here and by the generator

# --- KUKA LWR III arm [LWR] -------------------------------------------------------------------
#: Offsets along the link axis in the straight (zero) pose, metres: base flange -> J1 housing
#: top (0.11), J1 -> J2 (0.2005; together d1 = 0.3105), J2 -> J3 -> J4 (d3 = 0.4 split in the
#: middle), J4 -> J5 -> J6 (d5 = 0.39 split 0.20 + 0.19), J6 -> flange (d7 = 0.078).
ARM_OFFSETS = np.array([0.11, 0.2005, 0.20, 0.20, 0.20, 0.19, 0.078])
#: Joint axes in the zero pose, in the link frame (z, -y, z, +y, z, -y, z) [LWR].
ARM_AXES = np.array([[0, 0, 1], [0, -1, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1]], float)
#: Position limits: +-170 deg for J1, J3, J5, J7, +-120 deg for J2, J4, J6 [LWR].
ARM_POSITION_LIMIT = np.deg2rad([170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0])
#: Velocity limits, rad/s (110, 110, 128, 128, 204, 184, 184 deg/s) [LWR].
ARM_VELOCITY_LIMIT = np.deg2rad([110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0])
#: Torque limits, N m [LWR].
ARM_TORQUE_LIMIT = np.array([176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0])
#: Masses, kg: base, links 1..7 [ISIR] (about 13.7 kg an arm).
ARM_BASE_MASS = 1.21
ARM_LINK_MASSES = np.array([2.30, 2.30, 2.30, 2.30, 1.60, 1.49, 0.11])
#: Reflected motor inertia (armature, kg m^2) and viscous joint damping (N m s/rad): our
#: estimates, small against the link inertias; the LWR's joint friction is not published.
ARM_ARMATURE = np.array([0.10, 0.10, 0.08, 0.08, 0.05, 0.03, 0.03])
ARM_DAMPING = np.array([0.5, 0.5, 0.3, 0.3, 0.2, 0.1, 0.1])

# --- DLR-HIT II hand [HIT] --------------------------------------------------------------------
#: Link lengths, m: proximal, medial, distal [HIT].
FINGER_LINK_LENGTHS = np.array([0.055, 0.025, 0.025])
#: Finger base positions on the right palm, m (palm frame: z along the hand from the wrist,
#: +x the palm normal, thumb on +y); the left hand mirrors y [HIT].
FINGER_BASES_RIGHT = {
    "thumb": np.array([62.6, 44.5, 80.0]) * 1e-3,
    "index": np.array([-2.5, 36.8, 108.7]) * 1e-3,
    "middle": np.array([-3.7, 10.0, 119.0]) * 1e-3,
    "ring": np.array([-2.5, -16.8, 114.0]) * 1e-3,
    "little": np.array([1.0, -43.4, 95.0]) * 1e-3,
}
#: Joint ranges, rad: abduction +-15 deg, proximal 0..85 deg, medial and distal 0..65 deg [HIT].
FINGER_LOWER = np.deg2rad([-15.0, 0.0, 0.0, 0.0])
FINGER_UPPER = np.deg2rad([15.0, 85.0, 65.0, 65.0])
#: Joint torque limits, N m: proximal 1.15, medial 0.6 [HIT]; abduction shares the two base
#: motors with proximal flexion (differential), so we give it the proximal value; the distal
#: joint is driven by the medial one through the 1:1 coupling.
FINGER_TORQUE_LIMIT = np.array([1.15, 1.15, 0.6])
#: Finger joint velocity limits, rad/s: not published; our estimate of the hand's speed
#: (a full close, ~1.5 rad, in about half a second).
FINGER_VELOCITY_LIMIT = np.array([3.0, 3.0, 3.0])
#: Hand mass about 1.5 kg [HIT]: palm with wrist adapter, motors and electronics 0.90 kg;
#: each finger 0.12 kg (knuckle 0.02, proximal 0.05, medial 0.03, distal 0.02), our split.
PALM_MASS = 0.90
FINGER_LINK_MASSES = np.array([0.02, 0.05, 0.03, 0.02])
FINGER_ARMATURE = 2e-4
FINGER_DAMPING = 0.02
#: The hand runs joint impedance in its own firmware [HIT]; the model's finger actuators are
#: position servos with these default gains (our choice: a 0.3 rad offset squeezes ~1 N m, about
#: 10 N at a tip), retuned at run time from the controller's ``FingerGains``.
FINGER_STIFFNESS = 3.0  # N m/rad
FINGER_SERVO_DAMPING = 0.03  # N m s/rad (on top of the joints' passive damping)
#: How far beyond a finger joint's range a target may lie, rad: a closed hand then keeps
#: squeezing (the paper's goal offsets) while the joint limit stops the finger itself.
FINGER_TARGET_MARGIN = 0.5

# --- Mounting on the torso [MOUNT] ------------------------------------------------------------
#: Left base flange position in the world, m (the right one mirrors y).
BASE_POSITION_LEFT = np.array([0.0, 0.20, 1.25])
#: A1 points outward, 60 deg below the horizontal and turned 30 deg forward.
A1_DECLINATION = np.deg2rad(60.0)
A1_FORWARD = np.deg2rad(30.0)
#: Table the model is checked against (world frame): top height and the workspace over it.
TABLE_TOP_Z = 0.75
WORKSPACE_X = (0.30, 0.80)
WORKSPACE_Y = (-0.35, 0.35)


def arm_joint_names(side: str) -> list[str]:
    """MJCF names of one arm's seven joints, ``{side}_a1`` ... ``{side}_a7``."""
    return [f"{side}_{joint}" for joint in ARM_JOINTS]


def finger_joint_names(side: str, actuated_only: bool = True) -> list[str]:
    """MJCF names of one hand's finger joints, ordered thumb..little and j0, j1, j2 (, j3)."""
    joints = ACTUATED_FINGER_LINK_JOINTS if actuated_only else FINGER_LINK_JOINTS
    return [f"{side}_{finger}_{joint}" for finger in FINGERS for joint in joints]


def hand_lower() -> np.ndarray:
    """Lower limits of the 15 actuated finger joints in the contract order."""
    return np.tile(FINGER_LOWER[:3], len(FINGERS))


def hand_upper() -> np.ndarray:
    """Upper limits of the 15 actuated finger joints in the contract order."""
    return np.tile(FINGER_UPPER[:3], len(FINGERS))


def state_sensors(side: str) -> list[tuple[str, str, int]]:
    """The robot's state as MuJoCo sensors of one side, in the order ``darias.xml`` declares them
    (the 1 kHz loop reads a side's block as one row): (MJCF sensor type, name, dimension) for the
    TCP quaternion, the 15 finger joints, the TCP position, linear and angular velocity (world
    frame), the 7 arm joints and their velocities, then the speeds of the 7 arm motors and the 15
    finger servos (what the safety monitor watches)."""
    fingers, arm = finger_joint_names(side), arm_joint_names(side)
    return ([("framequat", f"{side}_tcp_quat", 4)] + [("jointpos", f"{j}_pos", 1) for j in fingers]
            + [("framepos", f"{side}_tcp_pos", 3), ("framelinvel", f"{side}_tcp_linvel", 3),
               ("frameangvel", f"{side}_tcp_angvel", 3)]
            + [("jointpos", f"{j}_pos", 1) for j in arm] + [("jointvel", f"{j}_vel", 1) for j in arm]
            + [("actuatorvel", f"{j}_motor_vel", 1) for j in arm + fingers])
