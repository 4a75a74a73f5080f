"""Generate ``darias.xml``: Darias (torso, two KUKA LWR III arms, two DLR-HIT II hands) as MJCF.

Two mirrored arms with ten fingers are error-prone by hand, so the MJCF is written from the
numbers in ``dmpctl/robot/darias.py``. The home keyframe is solved here by a small inverse
kinematics (TCPs over the table, palms down, elbows out and up) and baked into the file.

    python robots/darias/generate.py            # rewrite darias.xml
    python robots/darias/generate.py --check    # exit 1 if darias.xml is not current
    python robots/darias/generate.py --reach    # reachability table over the workspace

Mirroring: the right side is built from the published (right-hand) numbers; the left side is its
reflection y -> -y. Positions p -> M p, orientations R -> M R M with M = diag(1, -1, 1). The two
arms are identical LWRs (same joint axes), so a mirrored arm pose has q_left = S q_right with
S = diag(-1, 1, -1, 1, -1, 1, -1). Finger joint axes are mirrored (a -> -M a), so the same finger
angles give mirrored hand poses and positive flexion closes both hands.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO_ROOT = HERE.parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from dmpctl.robot import darias as spec  # noqa: E402

XML_PATH = HERE / "darias.xml"
MIRROR = np.diag([1.0, -1.0, 1.0])
ARM_MIRROR_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])

# --- link shapes (our estimates from photos and the LWR's ~0.12-0.14 m link diameter) -----------
#: (collision capsule radius, segment start z, segment end z) in each arm link's frame.
ARM_LINK_SHAPES = {
    "link1": (0.070, 0.02, 0.2005),
    "link2": (0.070, 0.00, 0.200),
    "link3": (0.065, 0.00, 0.200),
    "link4": (0.065, 0.00, 0.200),
    "link5": (0.060, 0.00, 0.190),
    "link6": (0.060, 0.00, 0.030),
}
TORSO_MASS = 30.0
ARM_RGBA = "0.92 0.52 0.10 1"  # KUKA orange
FINGER_RGBA = "0.25 0.25 0.28 1"
BASE_RADIUS = 0.070
FLANGE_RADIUS = 0.040
FLANGE_THICKNESS = 0.020
#: Centre of mass of link6 (the wrist housing with the J7 motor), m along its axis.
LINK6_COM_Z = 0.03

#: Palm (right hand, palm frame): wrist adapter cylinder, palm box, thumb support block.
WRIST_RADIUS, WRIST_LENGTH = 0.045, 0.030
PALM_BOX_CENTER = np.array([-0.005, 0.0, 0.060])
PALM_BOX_HALF = np.array([0.020, 0.052, 0.030])
THUMB_BLOCK_CENTER = np.array([0.040, 0.040, 0.072])
THUMB_BLOCK_HALF = np.array([0.024, 0.014, 0.012])
#: The thumb block collides as a capsule along its length (the palm normal) of about the box's
#: size: a box-box contact with the knife handle gave up to four redundant contacts; the capsule
#: gives fewer and cheaper ones (whole task: 1.4 contacts and 0.2 Newton iterations a tick fewer).
THUMB_BLOCK_CAPSULE_RADIUS = 0.013
#: The thumb points along the hand tilted 40 deg away from the palm and flexes back toward it.
THUMB_TILT = np.deg2rad(40.0)
#: Finger link capsule radii: knuckle sphere, proximal, medial, distal.
FINGER_RADII = np.array([0.011, 0.0095, 0.009, 0.0085])
#: Sites in the right palm frame: palm (centre of the palm's inner surface) and the tool centre
#: point, where a grasped object of ~0.06 m diameter sits in a wrap grasp.
PALM_SITE = np.array([PALM_BOX_CENTER[0] + PALM_BOX_HALF[0], 0.0, 0.065])
TCP_SITE = np.array([0.050, 0.0, 0.105])

#: Home IK targets (right arm; the left one mirrors): TCP position, palm normal down, fingers
#: pointing inward, toward the other hand (with the A1-outward mount the shoulder J2 sits at
#: x ~0.08 m, so fingers pointing forward near the table's front edge would fold J4 beyond its
#: limit), the elbow (J4) pulled out and up, J4 kept 26 deg inside its limit.
HOME_TCP_RIGHT = np.array([0.60, -0.20, 0.90])
HOME_FINGER_DIR_RIGHT = np.array([0.0, 1.0, 0.0])
HOME_LIMIT_FRACTION = np.array([0.92, 0.92, 0.92, 0.85, 0.92, 0.92, 0.92])
HOME_ELBOW_RIGHT = np.array([0.30, -0.60, 1.05])
#: Hands open, fingers slightly flexed (j0, j1, j2; j3 = j2).
HOME_FINGER = np.array([0.0, 0.10, 0.10])
HOME_THUMB = np.array([0.0, 0.10, 0.10])


# --- small maths -------------------------------------------------------------------------------
def fmt(values) -> str:
    """Numbers as MJCF text: 10 significant digits, no negative zero."""
    arr = np.atleast_1d(np.asarray(values, float))
    return " ".join(f"{0.0 if abs(v) < 5e-13 else v:.10g}" for v in arr)


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, w >= 0."""
    q = np.empty(4)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q[:] = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def cylinder_inertia(mass: float, radius: float, length: float) -> np.ndarray:
    """Diagonal inertia of a solid cylinder along z about its centre."""
    lateral = mass * (3.0 * radius**2 + length**2) / 12.0
    return np.array([lateral, lateral, 0.5 * mass * radius**2])


def box_inertia(mass: float, half: np.ndarray) -> np.ndarray:
    """Diagonal inertia of a solid box with half sizes ``half`` about its centre."""
    a, b, c = 2.0 * np.asarray(half)
    return mass / 12.0 * np.array([b**2 + c**2, a**2 + c**2, a**2 + b**2])


def base_rotation(side: str) -> np.ndarray:
    """Orientation of an arm's base flange: z (A1) outward, 60 deg down, 30 deg forward."""
    outward = 1.0 if side == "left" else -1.0
    dec, fwd = spec.A1_DECLINATION, spec.A1_FORWARD
    z = np.array([np.cos(dec) * np.sin(fwd), outward * np.cos(dec) * np.cos(fwd), -np.sin(dec)])
    y = np.cross([0.0, 0.0, 1.0], z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.column_stack([x, y, z])
    if side == "left":  # build the right one and mirror it, so the pair is exactly symmetric
        R = MIRROR @ base_rotation("right") @ MIRROR
    return R


def thumb_rotation_right() -> np.ndarray:
    """Thumb base frame in the right palm: z along the thumb, x its flexion direction (to the palm)."""
    a = THUMB_TILT
    x = np.array([-np.cos(a), 0.0, np.sin(a)])
    z = np.array([np.sin(a), 0.0, np.cos(a)])
    return np.column_stack([x, np.cross(z, x), z])


def side_pos(side: str, p) -> np.ndarray:
    """A right-side position, mirrored for the left side."""
    p = np.asarray(p, float)
    return MIRROR @ p if side == "left" else p


def side_rot(side: str, R: np.ndarray) -> np.ndarray:
    """A right-side orientation, mirrored for the left side."""
    return MIRROR @ R @ MIRROR if side == "left" else R


def side_axis(side: str, a) -> np.ndarray:
    """A right-side joint axis, mirrored for the left side (so equal angles mirror the motion)."""
    a = np.asarray(a, float)
    return -MIRROR @ a if side == "left" else a


# --- XML writing -------------------------------------------------------------------------------
class Xml:
    """A tiny indenting writer: deterministic output, attributes in the order given."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.depth = 0

    @staticmethod
    def _attrs(attrs: dict) -> str:
        return "".join(f' {k}="{v}"' for k, v in attrs.items() if v is not None)

    def leaf(self, tag: str, **attrs) -> None:
        self.lines.append("  " * self.depth + f"<{tag}{self._attrs(attrs)}/>")

    def open(self, tag: str, **attrs) -> None:
        self.lines.append("  " * self.depth + f"<{tag}{self._attrs(attrs)}>")
        self.depth += 1

    def close(self, tag: str) -> None:
        self.depth -= 1
        self.lines.append("  " * self.depth + f"</{tag}>")

    def comment(self, text: str) -> None:
        self.lines.append("  " * self.depth + f"<!-- {text} -->")

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def capsule_z(z0: float, z1: float) -> str:
    return fmt([0, 0, z0, 0, 0, z1])


def write_defaults(x: Xml) -> None:
    x.open("default")
    x.open("default", **{"class": "darias"})
    x.leaf("joint", type="hinge", limited="true")
    x.leaf("geom", type="capsule", contype="0", conaffinity="0", group="2", density="0")
    x.leaf("site", group="4", size="0.005", rgba="1 0.3 0.3 1")
    x.leaf("motor", ctrllimited="true", gear="1")
    x.open("default", **{"class": "visual"})
    x.leaf("geom", contype="0", conaffinity="0", group="2")
    x.close("default")
    x.open("default", **{"class": "collision"})
    x.leaf("geom", contype="1", conaffinity="1", group="3", rgba="0.5 0.6 0.7 0.3",
           friction="0.6 0.005 0.0001")
    x.open("default", **{"class": "finger_pad"})
    x.leaf("geom", friction="1.0 0.005 0.0001", solref="0.004 1", solimp="0.95 0.99 0.001",
           priority="1")
    x.close("default")
    x.close("default")
    x.open("default", **{"class": "arm"})
    x.leaf("joint", damping="0.2", armature="0.05")
    x.close("default")
    x.open("default", **{"class": "finger"})
    x.leaf("joint", damping=fmt(spec.FINGER_DAMPING), armature=fmt(spec.FINGER_ARMATURE))
    x.close("default")
    x.close("default")
    x.close("default")


def inertial(x: Xml, pos, mass: float, diag) -> None:
    x.leaf("inertial", pos=fmt(pos), mass=fmt(mass), diaginertia=fmt(diag))


def write_arm(x: Xml, side: str) -> None:
    R = base_rotation(side)
    pos = side_pos(side, spec.BASE_POSITION_LEFT * np.array([1, -1, 1]))
    x.open("body", name=f"{side}_base", pos=fmt(pos), quat=fmt(quat_from_matrix(R)),
           childclass="arm")
    base_len = spec.ARM_OFFSETS[0]
    inertial(x, [0, 0, base_len / 2], spec.ARM_BASE_MASS,
             cylinder_inertia(spec.ARM_BASE_MASS, BASE_RADIUS, base_len))
    x.leaf("geom", name=f"{side}_base_visual", **{"class": "visual"}, type="cylinder",
           fromto=capsule_z(0, base_len), size=fmt(BASE_RADIUS), rgba="0.6 0.6 0.62 1")
    x.leaf("geom", name=f"{side}_base_collision", **{"class": "collision"}, type="cylinder",
           fromto=capsule_z(0, base_len), size=fmt(BASE_RADIUS))
    depth = 1
    for i in range(7):
        link = f"link{i + 1}"
        j = i + 1
        x.open("body", name=f"{side}_{link}", pos=fmt([0, 0, spec.ARM_OFFSETS[i]]))
        depth += 1
        mass = spec.ARM_LINK_MASSES[i]
        x.leaf("joint", name=f"{side}_a{j}", axis=fmt(spec.ARM_AXES[i]),
               range=fmt([-spec.ARM_POSITION_LIMIT[i], spec.ARM_POSITION_LIMIT[i]]),
               actuatorfrcrange=fmt([-spec.ARM_TORQUE_LIMIT[i], spec.ARM_TORQUE_LIMIT[i]]),
               armature=fmt(spec.ARM_ARMATURE[i]), damping=fmt(spec.ARM_DAMPING[i]))
        if link in ARM_LINK_SHAPES:
            r, z0, z1 = ARM_LINK_SHAPES[link]
            length = z1 - z0
            com_z = LINK6_COM_Z if link == "link6" else 0.5 * (z0 + z1)
            shape_len = 0.10 if link == "link6" else length + r
            inertial(x, [0, 0, com_z], mass, cylinder_inertia(mass, r, shape_len))
            x.leaf("geom", name=f"{side}_{link}_visual", **{"class": "visual"},
                   fromto=capsule_z(z0, z1), size=fmt(r * 0.98), rgba=ARM_RGBA)
            x.leaf("geom", name=f"{side}_{link}_collision", **{"class": "collision"},
                   fromto=capsule_z(z0, z1), size=fmt(r))
        else:  # link7: the flange disc, its frame at the flange
            inertial(x, [0, 0, -FLANGE_THICKNESS / 2], mass,
                     cylinder_inertia(mass, FLANGE_RADIUS, FLANGE_THICKNESS))
            x.leaf("geom", name=f"{side}_link7_visual", **{"class": "visual"}, type="cylinder",
                   fromto=capsule_z(-FLANGE_THICKNESS, 0), size=fmt(FLANGE_RADIUS),
                   rgba="0.3 0.3 0.3 1")
            x.leaf("site", name=f"{side}_flange", pos="0 0 0")
            write_hand(x, side)
    for _ in range(depth):
        x.close("body")


def write_hand(x: Xml, side: str) -> None:
    x.open("body", name=f"{side}_hand", pos="0 0 0")
    x.comment("palm frame: z along the hand from the wrist, +x the palm normal, thumb on "
              + ("+y (right hand)" if side == "right" else "-y (left hand mirrors y)"))
    # Inertia of the palm: its mass lumped into the palm box (motors and electronics sit there).
    inertial(x, side_pos(side, PALM_BOX_CENTER + [0.005, 0, 0]), spec.PALM_MASS,
             box_inertia(spec.PALM_MASS, PALM_BOX_HALF + [0.005, 0, 0.015]))
    x.leaf("geom", name=f"{side}_wrist_visual", **{"class": "visual"}, type="cylinder",
           fromto=capsule_z(0, WRIST_LENGTH), size=fmt(WRIST_RADIUS), rgba="0.3 0.3 0.3 1")
    x.leaf("geom", name=f"{side}_wrist_collision", **{"class": "collision"}, type="cylinder",
           fromto=capsule_z(0, WRIST_LENGTH), size=fmt(WRIST_RADIUS))
    for kind in ("visual", "collision"):
        x.leaf("geom", name=f"{side}_palm_{kind}", **{"class": kind}, type="box",
               pos=fmt(side_pos(side, PALM_BOX_CENTER)), size=fmt(PALM_BOX_HALF),
               rgba="0.35 0.35 0.38 1" if kind == "visual" else None)
    x.leaf("geom", name=f"{side}_thumb_base_visual", **{"class": "visual"}, type="box",
           pos=fmt(side_pos(side, THUMB_BLOCK_CENTER)), size=fmt(THUMB_BLOCK_HALF), rgba="0.35 0.35 0.38 1")
    along = np.array([THUMB_BLOCK_HALF[0] - THUMB_BLOCK_CAPSULE_RADIUS, 0.0, 0.0])
    x.leaf("geom", name=f"{side}_thumb_base_collision", **{"class": "collision"}, type="capsule",
           fromto=fmt([*side_pos(side, THUMB_BLOCK_CENTER - along), *side_pos(side, THUMB_BLOCK_CENTER + along)]),
           size=fmt(THUMB_BLOCK_CAPSULE_RADIUS))
    x.leaf("site", name=f"{side}_palm", pos=fmt(side_pos(side, PALM_SITE)))
    x.leaf("site", name=f"{side}_tcp", pos=fmt(side_pos(side, TCP_SITE)), rgba="0.2 0.9 0.2 1",
           size="0.008")
    for finger in spec.FINGERS:
        write_finger(x, side, finger)
    x.close("body")


def write_finger(x: Xml, side: str, finger: str) -> None:
    name = f"{side}_{finger}"
    R = thumb_rotation_right() if finger == "thumb" else np.eye(3)
    R = side_rot(side, R)
    pos = side_pos(side, spec.FINGER_BASES_RIGHT[finger])
    abduction, flexion = side_axis(side, [1, 0, 0]), side_axis(side, [0, 1, 0])
    lengths = spec.FINGER_LINK_LENGTHS
    masses = spec.FINGER_LINK_MASSES
    radii = FINGER_RADII
    lo, hi = spec.FINGER_LOWER, spec.FINGER_UPPER
    tau = spec.FINGER_TORQUE_LIMIT

    def joint(k: int, axis) -> None:
        limit = tau[min(k, 2)] if k < 3 else tau[2]
        x.leaf("joint", name=f"{name}_j{k}", axis=fmt(axis), range=fmt([lo[k], hi[k]]),
               actuatorfrcrange=fmt([-limit, limit]))

    # The hand compensates its fingers' weight itself (body gravcomp on the flexing links, passive:
    # a few 0.01 N m beside the servos' torque limits; routed through them, the saturated squeeze
    # of the shipped task's grasp lost the eggplant). The knuckle's centre of mass lies on the
    # abduction axis: its weight loads only the arm, which the controller compensates.
    x.open("body", name=f"{name}_knuckle", pos=fmt(pos), quat=fmt(quat_from_matrix(R)),
           childclass="finger")
    joint(0, abduction)
    r = radii[0]
    inertial(x, [0, 0, 0], masses[0], np.full(3, 0.4 * masses[0] * r**2))
    x.leaf("geom", name=f"{name}_knuckle_visual", **{"class": "visual"}, type="sphere",
           size=fmt(r), rgba=FINGER_RGBA)
    segments = [("proximal", 0.0), ("medial", lengths[0]), ("distal", lengths[1])]
    for k, (link, offset) in enumerate(segments, start=1):
        x.open("body", name=f"{name}_{link}", pos=fmt([0, 0, offset]), gravcomp="1")
        joint(k, flexion)
        L, r, m = lengths[k - 1], radii[k], masses[k]
        z1 = L - r if link == "distal" else L
        inertial(x, [0, 0, L / 2], m, cylinder_inertia(m, r, L))
        x.leaf("geom", name=f"{name}_{link}_visual", **{"class": "visual"},
               fromto=capsule_z(0, z1), size=fmt(r * 0.98), rgba=FINGER_RGBA)
        x.leaf("geom", name=f"{name}_{link}_pad", **{"class": "finger_pad"},
               fromto=capsule_z(0, z1), size=fmt(r))
    x.leaf("site", name=f"{name}_tip", pos=fmt([0, 0, lengths[2]]))
    for _ in range(4):
        x.close("body")


def write_torso(x: Xml) -> None:
    x.open("body", name="torso", pos="0 0 0", childclass="darias")
    x.comment("fixed torso: a column behind the table and a shoulder block carrying both arms")
    # Fixed, so its mass does not enter the dynamics; Pinocchio's reader needs an inertial.
    inertial(x, [-0.18, 0, 0.9], TORSO_MASS, box_inertia(TORSO_MASS, [0.10, 0.12, 0.62]))
    for kind in ("visual", "collision"):
        rgba = "0.75 0.75 0.78 1" if kind == "visual" else None
        x.leaf("geom", name=f"torso_column_{kind}", **{"class": kind}, type="box",
               pos="-0.22 0 0.62", size="0.10 0.12 0.62", rgba=rgba)
        x.leaf("geom", name=f"torso_shoulder_{kind}", **{"class": kind}, type="box",
               pos="-0.12 0 1.25", size="0.12 0.14 0.10", rgba=rgba)
    for side in spec.SIDES:
        write_arm(x, side)
    x.close("body")


def contact_excludes(x: Xml) -> None:
    x.open("contact")
    for side in spec.SIDES:
        # Welded to the world through the torso, so MuJoCo's parent filter does not apply.
        x.leaf("exclude", body1="torso", body2=f"{side}_link1")
        x.leaf("exclude", body1=f"{side}_base", body2=f"{side}_link1")
        x.leaf("exclude", body1=f"{side}_link5", body2=f"{side}_link7")
        x.leaf("exclude", body1=f"{side}_link5", body2=f"{side}_hand")
        for finger in spec.FINGERS:
            # The proximal link starts inside the palm's knuckle housing.
            x.leaf("exclude", body1=f"{side}_hand", body2=f"{side}_{finger}_proximal")
        x.leaf("exclude", body1=f"{side}_thumb_proximal", body2=f"{side}_index_proximal")
        x.leaf("exclude", body1=f"{side}_thumb_knuckle", body2=f"{side}_index_proximal")
    # Within one arm (links and palm; MuJoCo already filters parent and child) and between an arm
    # and the torso: the joint ranges and the home keep them apart, and the collision checks of
    # their capsules cost the physics 10 % in the cutting stroke (bench/profile_physics.py,
    # variant "x arm-self/torso": the same motion to the micrometre). The hands' own pairs, the
    # fingers, and left against right stay.
    done = {("torso", f"{side}_link1") for side in spec.SIDES} | {
        (f"{side}_{a}", f"{side}_{b}") for side in spec.SIDES
        for a, b in (("base", "link1"), ("link5", "link7"), ("link5", "hand"))}
    for side in spec.SIDES:
        links = [f"{side}_base"] + [f"{side}_link{i}" for i in range(1, 8)] + [f"{side}_hand"]
        pairs = [("torso", link) for link in links[1:]]
        pairs += [(a, b) for i, a in enumerate(links) for b in links[i + 2:]]
        for a, b in pairs:
            if (a, b) not in done:
                x.leaf("exclude", body1=a, body2=b)
    x.close("contact")


def equalities(x: Xml) -> None:
    x.open("equality")
    for side in spec.SIDES:
        for finger in spec.FINGERS:
            x.leaf("joint", name=f"{side}_{finger}_coupling", joint1=f"{side}_{finger}_j3",
                   joint2=f"{side}_{finger}_j2", polycoef="0 1 0 0 0", solref="0.004 1",
                   solimp="0.99 0.999 0.001")
    x.close("equality")


def actuators(x: Xml) -> None:
    x.open("actuator")
    for side in spec.SIDES:
        for i in range(7):
            t = spec.ARM_TORQUE_LIMIT[i]
            x.leaf("motor", name=f"{side}_a{i + 1}", joint=f"{side}_a{i + 1}",
                   **{"class": "darias"}, ctrlrange=fmt([-t, t]))
    # The DLR-HIT II hand runs joint impedance in its firmware: each actuated finger joint is a
    # position servo, force = kp (ctrl - q) - kv q', clamped to the joint's torque limit; ctrl is
    # the joint target, allowed FINGER_TARGET_MARGIN beyond the range (a closed hand squeezes).
    kp, kv = spec.FINGER_STIFFNESS, spec.FINGER_SERVO_DAMPING
    margin = spec.FINGER_TARGET_MARGIN
    for side in spec.SIDES:
        for finger in spec.FINGERS:
            for k in range(3):
                t = spec.FINGER_TORQUE_LIMIT[k]
                x.leaf("general", name=f"{side}_{finger}_j{k}", joint=f"{side}_{finger}_j{k}",
                       **{"class": "darias"}, gaintype="fixed", biastype="affine",
                       gainprm=fmt(kp), biasprm=fmt([0.0, -kp, -kv]),
                       ctrlrange=fmt([spec.FINGER_LOWER[k] - margin, spec.FINGER_UPPER[k] + margin]),
                       forcerange=fmt([-t, t]))
    x.close("actuator")


def sensors(x: Xml) -> None:
    """The robot's state as MuJoCo sensors (``spec.state_sensors``: TCP pose and velocity, arm and
    finger joints): MuJoCo fills them in mj_step1, as a real robot's interface delivers its
    state, and the 1 kHz loop reads each side's block as one row."""
    x.open("sensor")
    for side in spec.SIDES:
        for kind, name, _ in spec.state_sensors(side):
            if kind.startswith("frame"):
                x.leaf(kind, name=name, objtype="site", objname=f"{side}_tcp")
            elif kind == "actuatorvel":
                x.leaf(kind, name=name, actuator=name.removesuffix("_motor_vel"))
            else:
                x.leaf(kind, name=name, joint=name.rsplit("_", 1)[0])
    x.close("sensor")


def build_xml(home_qpos: np.ndarray | None = None) -> str:
    """The whole MJCF text; ``home_qpos`` (robot nq) becomes the ``home`` keyframe."""
    x = Xml()
    x.lines.append("<!-- Generated by robots/darias/generate.py from dmpctl/robot/darias.py: "
                   "do not edit by hand. -->")
    x.open("mujoco", model="darias")
    x.leaf("compiler", angle="radian", autolimits="true")
    x.open("option", timestep="0.001", integrator="implicitfast", cone="elliptic",
           impratio="10")
    x.leaf("flag", autoreset="disable")
    x.close("option")
    write_defaults(x)
    x.open("worldbody")
    write_torso(x)
    x.close("worldbody")
    contact_excludes(x)
    equalities(x)
    actuators(x)
    sensors(x)
    if home_qpos is not None:
        x.open("keyframe")
        x.leaf("key", name="home", qpos=fmt(np.round(home_qpos, 6)))
        x.close("keyframe")
    x.close("mujoco")
    return x.text()


# --- home keyframe -----------------------------------------------------------------------------
def _arm_ik(model, data, side: str, tcp_target: np.ndarray, palm_normal: np.ndarray,
            finger_dir: np.ndarray | None, elbow_target: np.ndarray | None, q0: np.ndarray,
            weights=(1.0, 0.3, 0.05, 0.01), limit_fraction: np.ndarray | float = 0.92):
    """Least-squares IK of one arm on MuJoCo kinematics; returns (q, position error)."""
    import mujoco
    from scipy.optimize import least_squares

    names = spec.arm_joint_names(side)
    adr = np.array([model.jnt_qposadr[model.joint(n).id] for n in names])
    tcp = model.site(f"{side}_tcp").id
    elbow = model.body(f"{side}_link4").id
    w_pos, w_rot, w_elbow, w_post = weights
    limit = spec.ARM_POSITION_LIMIT * limit_fraction
    mid = np.zeros(7)

    def residual(q):
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        R = data.site_xmat[tcp].reshape(3, 3)
        res = [w_pos * (data.site_xpos[tcp] - tcp_target) / 0.01,
               w_rot * (R[:, 0] - palm_normal)]
        if finger_dir is not None:
            res.append(w_rot * (R[:, 2] - finger_dir))
        if elbow_target is not None:
            res.append(w_elbow * (data.xpos[elbow] - elbow_target) / 0.1)
        res.append(w_post * (q - mid))
        return np.concatenate(res)

    sol = least_squares(residual, q0, bounds=(-limit, limit), xtol=1e-12, ftol=1e-12,
                        gtol=1e-12, max_nfev=2000)
    residual(sol.x)
    err = float(np.linalg.norm(data.site_xpos[tcp] - tcp_target))
    return sol.x, err, float(sol.cost)


def solve_home(xml_without_key: str) -> np.ndarray:
    """Home qpos of the robot: right arm by IK, left arm its mirror, hands open."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(xml_without_key)
    data = mujoco.MjData(model)
    starts = np.random.default_rng(0).uniform(-0.8, 0.8, (12, 7)) * spec.ARM_POSITION_LIMIT
    starts = np.clip(starts, -0.9 * HOME_LIMIT_FRACTION * spec.ARM_POSITION_LIMIT,
                     0.9 * HOME_LIMIT_FRACTION * spec.ARM_POSITION_LIMIT)
    best = None
    for q0 in starts:  # several deterministic starts: keep the lowest cost
        q, err, cost = _arm_ik(model, data, "right", HOME_TCP_RIGHT, np.array([0.0, 0.0, -1.0]),
                               HOME_FINGER_DIR_RIGHT, HOME_ELBOW_RIGHT, q0,
                               weights=(10.0, 1.0, 0.2, 0.01),
                               limit_fraction=HOME_LIMIT_FRACTION)
        if best is None or cost < best[2]:
            best = (q, err, cost)
    q_right, err, _ = best
    if err > 1e-4:
        raise RuntimeError(f"home IK did not converge: TCP error {err:.4f} m")
    qpos = model.qpos0.copy()
    for side, q in (("right", q_right), ("left", ARM_MIRROR_SIGNS * q_right)):
        for name, value in zip(spec.arm_joint_names(side), q):
            qpos[model.jnt_qposadr[model.joint(name).id]] = value
        for finger in spec.FINGERS:
            values = HOME_THUMB if finger == "thumb" else HOME_FINGER
            for k, value in enumerate([*values, values[2]]):
                qpos[model.jnt_qposadr[model.joint(f"{side}_{finger}_j{k}").id]] = value
    return qpos


def generate() -> str:
    """The complete darias.xml text, home keyframe included."""
    bare = build_xml(None)
    return build_xml(solve_home(bare))


#: The scene's table (box centre and half sizes), for the reachability check only.
REACH_TABLE = ("0.6 0 0.375", "0.4 0.7 0.375")


def reachability(step: float = 0.10, heights=(0.05, 0.15, 0.30)) -> dict:
    """Share of palm-down TCP positions over the table each arm reaches, yaw free.

    Reached: IK within 2 mm inside 92 % of the joint ranges, and no contact of the arm's links or
    palm with itself, the torso or a table box like the scene's. Fingers are left out (they are
    pre-shaped for a grasp), and so is the other arm (it stays at home here; the task moves it).
    Prints a table; returns {(height, side): share}.
    """
    import mujoco

    table = (f'<body name="reach_table" pos="0 0 0"><geom type="box" pos="{REACH_TABLE[0]}" '
             f'size="{REACH_TABLE[1]}"/></body>')
    model = mujoco.MjModel.from_xml_string(build_xml(None).replace("</worldbody>",
                                                                   table + "</worldbody>"))
    data = mujoco.MjData(model)
    home = solve_home(build_xml(None))
    finger_geom = np.array([any(f"_{finger}_" in model.body(model.geom_bodyid[g]).name
                                for finger in spec.FINGERS) for g in range(model.ngeom)])
    xs = np.arange(spec.WORKSPACE_X[0], spec.WORKSPACE_X[1] + 1e-9, step)
    ys = np.arange(spec.WORKSPACE_Y[0], spec.WORKSPACE_Y[1] + 1e-9, step)

    def other_side(geom: int, prefix: str) -> bool:
        return model.body(model.geom_bodyid[geom]).name.startswith(prefix)

    extra_starts = np.random.default_rng(1).uniform(-0.7, 0.7, (5, 7)) * spec.ARM_POSITION_LIMIT
    shares = {}
    print(f"{'TCP above table':>16} {'side':>6} {'reached':>8}")
    for h in heights:
        for side in ("right", "left"):
            sign = -1.0 if side == "right" else 1.0
            ok = 0
            for px in xs:
                for py in ys:
                    target = np.array([px, py, spec.TABLE_TOP_Z + h])
                    elbow = np.array([0.30, sign * 0.60, 1.05])
                    reached = False
                    for q0 in (np.array([-0.17, 1.25, -1.75, -1.68, 0.43, 0.86, 1.19]),
                               np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]),
                               np.array([0.8, -0.6, 0.5, 1.2, 0.0, -0.6, 0.0]), *extra_starts):
                        q0 = q0 if side == "right" else ARM_MIRROR_SIGNS * q0
                        data.qpos[:] = home
                        _, err, _ = _arm_ik(model, data, side, target, np.array([0.0, 0.0, -1.0]),
                                            None, elbow, q0, weights=(1.0, 0.3, 0.001, 0.0))
                        mujoco.mj_forward(model, data)
                        other = "left_" if side == "right" else "right_"
                        collisions = [c for c in data.contact[: data.ncon]
                                      if not (finger_geom[c.geom1] or finger_geom[c.geom2]
                                              or other_side(c.geom1, other)
                                              or other_side(c.geom2, other))]
                        if err < 2e-3 and not collisions:
                            reached = True
                            break
                    ok += reached
            shares[(h, side)] = ok / (len(xs) * len(ys))
            print(f"{h:16.2f} {side:>6} {shares[(h, side)]:8.0%}")
    return shares


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check darias.xml is current")
    parser.add_argument("--reach", action="store_true", help="print a reachability table")
    args = parser.parse_args()
    if args.reach:
        reachability()
        return 0
    text = generate()
    if args.check:
        current = XML_PATH.read_text() if XML_PATH.exists() else ""
        if current != text:
            print(f"{XML_PATH} is not current: run python robots/darias/generate.py")
            return 1
        return 0
    from dmpctl.fileio import atomic_write_text

    atomic_write_text(XML_PATH, text)
    print(f"wrote {XML_PATH}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
