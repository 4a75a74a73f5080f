"""The robot's files and its Pinocchio model, without MuJoCo (a real Darias' controller needs
only this: ``dmpctl.sim.plant.InterfacePlant``).

``robots/darias/darias.xml`` is read by Pinocchio's MJCF parser; each distal finger joint becomes
a mimic of the medial one, as the hand's tendon couples them (MuJoCo couples them by a joint
equality), so Pinocchio has 44 DoF where MuJoCo's robot has 54.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from dmpctl.errors import DmpctlError
from dmpctl.robot import darias as spec
from dmpctl.robot.files import DEFAULT_ROBOT_XML, DEFAULT_SCENE_XML, REPO_ROOT, ROBOT_DIR

__all__ = ["DEFAULT_ROBOT_XML", "DEFAULT_SCENE_XML", "REPO_ROOT", "ROBOT_DIR", "build_pinocchio_model"]


def build_pinocchio_model(robot_xml: str | Path = DEFAULT_ROBOT_XML) -> pin.Model:
    """Pinocchio model of the robot alone, distal joints as mimics of the medial ones."""
    model = pin.buildModelFromMJCF(str(robot_xml))
    full = model
    distal_armature = {}
    for side in spec.SIDES:
        for finger in spec.FINGERS:
            medial = model.getJointId(f"{side}_{finger}_j2")
            distal = model.getJointId(f"{side}_{finger}_j3")
            if medial >= model.njoints or distal >= model.njoints:
                raise DmpctlError(f"{robot_xml}: no joints {side}_{finger}_j2/j3 in the robot")
            distal_armature[f"{side}_{finger}_j2"] = model.armature[model.joints[distal].idx_v]
            model = pin.transformJointIntoMimic(model, medial, distal, 1.0, 0.0)
    # A mimic joint's armature is dropped; MuJoCo's coupled pair moves both rotors, so the
    # medial joint carries both (G^T M G of MuJoCo's matrix).
    for name, armature in distal_armature.items():
        model.armature[model.joints[model.getJointId(name)].idx_v] += armature
    # Keyframes were read at the full size (54); restate them in the reduced coordinates (44).
    for entry in list(full.referenceConfigurations):
        key, q_full = entry.key(), entry.data()
        q = np.zeros(model.nq)
        for j in range(1, model.njoints):
            if model.joints[j].nq == 1:
                q[model.joints[j].idx_q] = q_full[full.joints[full.getJointId(model.names[j])].idx_q]
        model.referenceConfigurations[key] = q
    for side in spec.SIDES:  # MJCF has no velocity limits: they live in darias.py
        for name, limit in zip(spec.arm_joint_names(side), spec.ARM_VELOCITY_LIMIT):
            model.velocityLimit[model.joints[model.getJointId(name)].idx_v] = limit
        for name, limit in zip(spec.finger_joint_names(side),
                               np.tile(spec.FINGER_VELOCITY_LIMIT, len(spec.FINGERS))):
            model.velocityLimit[model.joints[model.getJointId(name)].idx_v] = limit
    return model
