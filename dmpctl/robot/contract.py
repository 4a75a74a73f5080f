"""The robot's contract: what every layer may rely on about Darias, and nothing that needs MuJoCo.

Two arms (``SIDES``), each a KUKA LWR III with seven joints ``a1`` … ``a7`` and a DLR-HIT II hand
whose five fingers have four joints ``j0`` (abduction), ``j1`` (proximal flexion), ``j2`` (medial
flexion) and ``j3`` (distal, coupled 1:1 to ``j2``): 15 actuated finger joints a hand, in the
*contract order* thumb, index, middle, ring, little, each ``j0, j1, j2`` (``HAND_JOINTS``). The
controller runs at ``CONTROL_RATE_HZ``; every trajectory the robot is sent is sampled at
``CONTROL_PERIOD``. MJCF names are ``{side}_{joint}`` (``left_a1``, ``right_index_j2``).
"""

from __future__ import annotations

import math

SIDES: tuple[str, str] = ("left", "right")
FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
ARM_JOINTS: tuple[str, ...] = tuple(f"a{i}" for i in range(1, 8))
#: A finger's joints (the last one, j3, follows j2 and has no actuator).
FINGER_LINK_JOINTS: tuple[str, ...] = ("j0", "j1", "j2", "j3")
ACTUATED_FINGER_LINK_JOINTS: tuple[str, ...] = FINGER_LINK_JOINTS[:3]
#: The 15 actuated joints of a hand in the contract order, without the side.
HAND_JOINTS: tuple[str, ...] = tuple(f"{finger}_{joint}" for finger in FINGERS for joint in ACTUATED_FINGER_LINK_JOINTS)
FINGER_JOINT_ROLE: dict[int, str] = {0: "abduction", 1: "proximal flexion", 2: "medial flexion"}
#: Ranges (rad) of a finger's actuated joints by index: abduction ±15°, proximal flexion 0–85°,
#: medial flexion 0–65° (DLR-HIT II; the model's ranges, ``dmpctl.robot.darias``, are these).
FINGER_JOINT_RANGE: dict[int, tuple[float, float]] = {
    0: (-math.radians(15), math.radians(15)), 1: (0.0, math.radians(85)), 2: (0.0, math.radians(65)),
}
#: KUKA LWR III position limits (deg): ±170 for a1, a3, a5, a7 and ±120 for a2, a4, a6.
ARM_JOINT_LIMIT_DEG: tuple[float, ...] = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 170.0)

CONTROL_RATE_HZ = 1000.0
CONTROL_PERIOD = 1.0 / CONTROL_RATE_HZ  # s


def other_side(side: str) -> str:
    """The other arm."""
    return SIDES[1 - SIDES.index(side)]
