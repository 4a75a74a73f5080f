"""One arm's kinematics and dynamics from Pinocchio: what the controller otherwise reads from MuJoCo.

The 1 kHz controller (``dmpctl.sim.controller``) takes, per arm, the TCP pose and velocity, the
TCP Jacobian J, the arm's block of M⁻¹ and the bias torques from MuJoCo's forward pass. Where no
MuJoCo runs (a real Darias: joint state in, torques out) the same quantities come from here,
computed by Pinocchio from the whole robot's joint state, and named as the plain law
(``dmpctl.sim.impedance_law``) names its inputs (``ArmQuantities.law_inputs``). This module does
not import MuJoCo, nor the layers above (the law itself lives in ``dmpctl.sim``: its caller
evaluates it, ``tests/test_pinocchio_dynamics.py`` against MuJoCo and the controller).

Conventions are MuJoCo's and the controller's: J is world-aligned (``LOCAL_WORLD_ALIGNED``, the
velocity of the TCP point in world axes), linear rows then angular, columns a1..a7; M includes
the rotor armature (``model.armature``, read from the MJCF's ``armature``); the bias is gravity
plus Coriolis/centrifugal torques of the whole tree (``qfrc_bias``: the hand's mass hangs on the
arm), and ``compensated_gravity`` is what the robot carries itself (MuJoCo's ``qfrc_gravcomp``
of bodies with ``gravcomp``; none on a real arm). Which model: ``build_pinocchio_model`` of
``dmpctl.robot.model`` (distal finger joints as mimics of the medial ones, the hand's real
coupling) or ``pin.buildModelFromMJCF`` (the distal joints free, MuJoCo's own tree and M). Both
give MuJoCo's J, M block and bias to rounding; the M⁻¹ block differs only with the mimics, by
the tied fingers' share (≲ 3e-4 of it: MuJoCo's M leaves the distal joints free and ties them
through constraint forces, which the controller's M⁻¹ does not see).
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from dmpctl.robot import darias as spec

#: The Jacobian's frame: the TCP's velocity in world axes (MuJoCo's ``mj_jacSite``).
WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def independent_joints(model: pin.Model) -> list[str]:
    """The names of the joints with coordinates of their own (mimic joints left out), in q order:
    the joint state a robot must report."""
    return [model.names[j] for j in range(1, model.njoints) if model.joints[j].nq > 0]


def joint_state(model: pin.Model, positions: Mapping[str, float],
                velocities: Mapping[str, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio's (q, v) from joint angles and speeds by MJCF name (one-DoF joints, as Darias has).

    Every independent joint must be given (a missing one is a ``KeyError`` naming it: a default
    would silently move the arm's loads); names Pinocchio has no coordinate for (the mimicked
    distal joints, or joints of other bodies) are ignored. Missing ``velocities`` are zero.
    """
    names = independent_joints(model)
    missing = [name for name in names if name not in positions]
    if missing:
        raise KeyError(f"no position for joints {missing[:5]}")
    velocities = velocities or {}
    index = np.array([model.joints[model.getJointId(name)].idx_q for name in names])
    q, v = np.zeros(model.nq), np.zeros(model.nv)
    q[index] = [positions[name] for name in names]
    v[[model.joints[model.getJointId(name)].idx_v for name in names]] = [velocities.get(name, 0.0) for name in names]
    return q, v


def mjcf_gravity_compensation(robot_xml: str | Path) -> dict[str, float]:
    """Joint name -> the fraction of its body's weight the model compensates itself (the MJCF's
    body ``gravcomp``), read without MuJoCo so that the bias matches ``qfrc_bias − qfrc_gravcomp``.

    Pinocchio keeps a body's inertia on the body's joint (and merges jointless children into it),
    so a compensated body must have exactly one joint and no jointless child bodies; anything else
    is a ``ValueError``. ``<include>`` is not followed (darias.xml has none).
    """
    root = ElementTree.parse(robot_xml).getroot()
    fractions: dict[str, float] = {}
    for body in root.iter("body"):
        fraction = float(body.get("gravcomp", "0"))
        if fraction == 0.0:
            continue
        joints = body.findall("joint")
        if len(joints) != 1 or any(not child.findall("joint") for child in body.findall("body")):
            raise ValueError(f"{robot_xml}: body {body.get('name')!r} has gravcomp but not one joint "
                             "carrying its mass alone")
        fractions[str(joints[0].get("name"))] = fraction
    return fractions


def weight_share_model(model: pin.Model, fractions: Mapping[str, float]) -> pin.Model:
    """A copy of ``model`` whose bodies keep only ``fractions`` (joint name -> share) of their mass
    and inertia (the others none): its generalized gravity is the weight the robot carries itself
    (MuJoCo's ``qfrc_gravcomp`` of bodies with ``gravcomp``)."""
    share = pin.Model(model)
    scale = np.zeros(model.njoints)
    for name, fraction in fractions.items():
        joint = model.getJointId(name)
        if joint >= model.njoints:
            raise ValueError(f"the robot model has no joint {name!r} (a compensated body)")
        scale[joint] = fraction
    for joint in range(model.njoints):
        inertia = model.inertias[joint]
        share.inertias[joint] = pin.Inertia(scale[joint] * inertia.mass, inertia.lever, scale[joint] * inertia.inertia)
    return share


@dataclass(frozen=True)
class ArmQuantities:
    """One arm's inputs to the control law at one joint state (copies, owned by the caller)."""

    q: np.ndarray  # (7,) a1..a7
    qd: np.ndarray  # (7,)
    position: np.ndarray  # (3,) TCP position, world
    quaternion: np.ndarray  # (4,) TCP orientation, w x y z with w ≥ 0 (the law is sign-blind)
    jacobian: np.ndarray  # (6, 7) world-aligned, [linear; angular]
    velocity: np.ndarray  # (6,) TCP twist J q̇ = [ṗ, ω]
    inertia: np.ndarray  # (7, 7) the arm's block of M (armature included)
    inverse_inertia: np.ndarray  # (7, 7) the arm's block of M⁻¹ of the whole tree (the hand counts)
    bias: np.ndarray  # (7,) gravity + Coriolis/centrifugal torques (MuJoCo's qfrc_bias)
    compensated_gravity: np.ndarray  # (7,) the weight the robot carries itself (qfrc_gravcomp)

    def law_inputs(self) -> dict[str, np.ndarray]:
        """The keyword arguments of ``impedance_law.arm_torque`` this state fixes (J, M_inv, bias,
        q, qd, v); the pose error comes from ``position`` and ``quaternion``."""
        return dict(J=self.jacobian, M_inv=self.inverse_inertia, bias=self.bias - self.compensated_gravity,
                    q=self.q, qd=self.qd, v=self.velocity)


class ArmDynamics:
    """One arm of a Pinocchio robot model: ``compute(q, v)`` gives its ``ArmQuantities``.

    ``q`` and ``v`` are the whole robot's, in the model's order (``joint_state`` builds them by
    joint name): the other arm and the hand move the arm's loads. ``compensated`` maps joint names
    to the fraction of their body's weight the robot compensates itself
    (``mjcf_gravity_compensation`` of the MJCF for the simulated Darias; empty for a real arm,
    which carries its fingers). The model is copied: the caller may change its own afterwards.
    """

    def __init__(self, model: pin.Model, side: str, compensated: Mapping[str, float] | None = None,
                 tcp_frame: str | None = None) -> None:
        self.model = pin.Model(model)
        self.data = self.model.createData()
        self.side = side
        frame = tcp_frame or f"{side}_tcp"
        if not self.model.existFrame(frame):
            raise ValueError(f"the robot model has no frame {frame!r}")
        self.tcp_frame = self.model.getFrameId(frame)
        joints = [self.model.getJointId(name) for name in spec.arm_joint_names(side)]
        if any(j >= self.model.njoints or self.model.joints[j].nv != 1 for j in joints):
            raise ValueError(f"the robot model lacks the {side} arm's one-DoF joints {spec.arm_joint_names(side)}")
        self.arm_q = np.array([self.model.joints[j].idx_q for j in joints])
        self.arm_v = np.array([self.model.joints[j].idx_v for j in joints])
        self._arm_block = np.ix_(self.arm_v, self.arm_v)
        self._unit_columns = np.eye(self.model.nv)[:, self.arm_v]  # M⁻¹'s arm columns: M X = E
        # The compensated share of the bodies' weight: gravity of a model holding only that share.
        self._compensated_model = weight_share_model(self.model, compensated or {})
        self._compensated_data = self._compensated_model.createData()

    def compute(self, q: np.ndarray, v: np.ndarray) -> ArmQuantities:
        """The arm's quantities at the robot's state (q, v): forward kinematics, the Jacobian, the
        CRBA inertia, RNEA bias and the compensated gravity, one pass each over the whole tree."""
        model, data = self.model, self.data
        q, v = np.asarray(q, float), np.asarray(v, float)
        if q.shape != (model.nq,) or v.shape != (model.nv,):
            raise ValueError(f"q and v must have shapes ({model.nq},) and ({model.nv},), not {q.shape} and {v.shape}")
        pin.computeJointJacobians(model, data, q)  # forward kinematics included
        pin.updateFramePlacements(model, data)
        upper = pin.crba(model, data, q, pin.Convention.WORLD)  # the upper triangle only
        M = np.triu(upper) + np.triu(upper, 1).T
        bias = pin.nonLinearEffects(model, data, q, v)[self.arm_v]
        compensated = pin.computeGeneralizedGravity(self._compensated_model, self._compensated_data, q)[self.arm_v]
        placement = data.oMf[self.tcp_frame]
        x, y, z, w = pin.Quaternion(placement.rotation).coeffs()
        quaternion = np.copysign(1.0, w) * np.array([w, x, y, z])
        jacobian = pin.getFrameJacobian(model, data, self.tcp_frame, WORLD_ALIGNED)[:, self.arm_v]
        qd = v[self.arm_v]
        # The arm's columns of M⁻¹ by one solve (no 44 × 44 inverse), symmetrized against rounding.
        inverse_inertia = np.linalg.solve(M, self._unit_columns)[self.arm_v]
        # (Fancy indexing copies: nothing returned aliases Pinocchio's data or the caller's q, v.)
        return ArmQuantities(q=q[self.arm_q], qd=qd, position=np.array(placement.translation), quaternion=quaternion,
                             jacobian=jacobian, velocity=jacobian @ qd, inertia=M[self._arm_block],
                             inverse_inertia=0.5 * (inverse_inertia + inverse_inertia.T), bias=bias,
                             compensated_gravity=compensated)
