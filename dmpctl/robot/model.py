"""The ``Darias`` robot: one MuJoCo scene, one Pinocchio model of the robot, index maps by name.

MuJoCo simulates the whole scene (robot and objects); Pinocchio holds the robot alone, read from
``robots/darias/darias.xml``, with each distal finger joint turned into a mimic of the medial one
(MuJoCo couples them by a joint equality), so Pinocchio has 44 DoF where MuJoCo's robot has 54.
Everything is mapped by joint, site and actuator name: objects' free joints shift ``qpos``
addresses, so nothing here slices ``qpos``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from dmpctl.errors import DmpctlError
from dmpctl.robot import darias as spec

REPO_ROOT = Path(__file__).resolve().parents[2]
ROBOT_DIR = REPO_ROOT / "robots" / "darias"
DEFAULT_ROBOT_XML = ROBOT_DIR / "darias.xml"
DEFAULT_SCENE_XML = ROBOT_DIR / "scene.xml"


@dataclass(frozen=True)
class ArmIndex:
    """Where one arm lives in MuJoCo (``qpos``, ``dof``, ``actuators``, ids) and Pinocchio."""

    side: str
    joint_names: tuple[str, ...]
    qpos: np.ndarray  # MuJoCo qpos addresses of a1..a7
    dof: np.ndarray  # MuJoCo dof addresses of a1..a7
    actuators: np.ndarray  # MuJoCo actuator ids of a1..a7
    pin_q: np.ndarray  # Pinocchio q indices of a1..a7
    pin_v: np.ndarray  # Pinocchio v indices of a1..a7
    tcp_site: int
    flange_site: int
    palm_site: int
    tcp_frame: int
    flange_frame: int
    palm_frame: int
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    torque_limit: np.ndarray


@dataclass(frozen=True)
class HandIndex:
    """One hand's 15 actuated joints (thumb..little; j0, j1, j2) and its coupled distal joints."""

    side: str
    joint_names: tuple[str, ...]
    qpos: np.ndarray
    dof: np.ndarray
    actuators: np.ndarray
    pin_q: np.ndarray
    pin_v: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity_limit: np.ndarray
    torque_limit: np.ndarray
    distal_names: tuple[str, ...]  # the five j3 joints, coupled 1:1 to j2
    distal_qpos: np.ndarray
    distal_dof: np.ndarray
    tip_sites: np.ndarray  # MuJoCo site ids of the fingertips, thumb..little
    tip_frames: np.ndarray  # Pinocchio frame ids of the fingertips


def build_pinocchio_model(robot_xml: str | Path = DEFAULT_ROBOT_XML) -> pin.Model:
    """Pinocchio model of the robot alone, distal joints as mimics of the medial ones."""
    model = pin.buildModelFromMJCF(str(robot_xml))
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
    for side in spec.SIDES:  # MJCF has no velocity limits: they live in darias.py
        for name, limit in zip(spec.arm_joint_names(side), spec.ARM_VELOCITY_LIMIT):
            model.velocityLimit[model.joints[model.getJointId(name)].idx_v] = limit
        for name, limit in zip(spec.finger_joint_names(side),
                               np.tile(spec.FINGER_VELOCITY_LIMIT, len(spec.FINGERS))):
            model.velocityLimit[model.joints[model.getJointId(name)].idx_v] = limit
    return model


class Darias:
    """Darias in a MuJoCo scene plus its Pinocchio model; one ``update_kinematics`` per tick."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, pin_model: pin.Model,
                 home_qpos: dict[str, float]) -> None:
        self.model = model
        self.data = data
        self.pin_model = pin_model
        self.pin_data = pin_model.createData()
        self._check_joints()
        # Pinocchio's independent (non-mimic) joints, in its q order, and their MuJoCo addresses.
        names = [pin_model.names[j] for j in range(1, pin_model.njoints)
                 if pin_model.joints[j].nq == 1]
        self._mj_qpos = np.array([model.jnt_qposadr[model.joint(n).id] for n in names])
        self._mj_dof = np.array([model.jnt_dofadr[model.joint(n).id] for n in names])
        self._pin_q = np.array([pin_model.joints[pin_model.getJointId(n)].idx_q for n in names])
        if not np.array_equal(self._pin_q, np.arange(pin_model.nq)):
            raise DmpctlError("Pinocchio's joints are not in q order; unexpected model")
        self.q = np.zeros(pin_model.nq)  # Pinocchio configuration, refreshed each tick
        self.v = np.zeros(pin_model.nv)
        self.arms = {side: self._arm_index(side) for side in spec.SIDES}
        self.hands = {side: self._hand_index(side) for side in spec.SIDES}
        self._arm_slice = {}
        for side, arm in self.arms.items():  # the arm's Pinocchio dofs are contiguous
            if not np.array_equal(arm.pin_v, np.arange(arm.pin_v[0], arm.pin_v[0] + 7)):
                raise DmpctlError(f"{side} arm's Pinocchio dofs are not contiguous")
            self._arm_slice[side] = slice(int(arm.pin_v[0]), int(arm.pin_v[0]) + 7)
        self._home_names = tuple(home_qpos)
        self._home_adr = np.array([model.jnt_qposadr[model.joint(n).id] for n in home_qpos])
        self._home_values = np.array(list(home_qpos.values()))
        self._robot_dof = np.array(
            [model.jnt_dofadr[model.joint(n).id] for n in home_qpos])
        self._robot_actuators = np.concatenate(
            [self.arms[s].actuators for s in spec.SIDES] + [self.hands[s].actuators for s in spec.SIDES])
        self._jacobian = {side: np.zeros((6, pin_model.nv)) for side in spec.SIDES}

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def load(cls, scene: str | Path | None = None,
             robot: str | Path | None = None) -> "Darias":
        """Load the scene into MuJoCo and the robot file into Pinocchio.

        ``scene`` defaults to ``robots/darias/scene.xml`` (the robot alone, ``darias.xml``, if
        there is no scene yet); ``robot`` to ``robots/darias/darias.xml``. Paths may be
        relative to the working directory; the defaults resolve relative to the repository.
        """
        robot_path = Path(robot) if robot is not None else DEFAULT_ROBOT_XML
        if scene is not None:
            scene_path = Path(scene)
        else:
            scene_path = DEFAULT_SCENE_XML if DEFAULT_SCENE_XML.exists() else robot_path
        for path in (scene_path, robot_path):
            if not path.is_file():
                raise DmpctlError(f"model file not found: {path}")
        try:
            model = mujoco.MjModel.from_xml_path(str(scene_path))
            robot_model = (model if scene_path.resolve() == robot_path.resolve()
                           else mujoco.MjModel.from_xml_path(str(robot_path)))
        except ValueError as exc:
            raise DmpctlError(f"MuJoCo cannot load {scene_path}: {exc}") from exc
        try:
            key = robot_model.key("home").id
        except KeyError as exc:
            raise DmpctlError(f"{robot_path} has no keyframe 'home'") from exc
        home = {robot_model.joint(j).name: float(robot_model.key_qpos[key][robot_model.jnt_qposadr[j]])
                for j in range(robot_model.njnt)}
        return cls(model, mujoco.MjData(model), build_pinocchio_model(robot_path), home)

    def _check_joints(self) -> None:
        missing = [self.pin_model.names[j] for j in range(1, self.pin_model.njoints)
                   if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT,
                                        self.pin_model.names[j]) < 0]
        if missing:
            raise DmpctlError(f"the MuJoCo scene lacks robot joints: {', '.join(missing[:5])}")

    def _ids(self, kind: mujoco.mjtObj, names) -> np.ndarray:
        ids = np.array([mujoco.mj_name2id(self.model, kind, n) for n in names])
        if (ids < 0).any():
            bad = [n for n, i in zip(names, ids) if i < 0]
            raise DmpctlError(f"the MuJoCo scene lacks {kind.name[6:].lower()}s: {', '.join(bad)}")
        return ids

    def _pin_index(self, names, attr: str) -> np.ndarray:
        return np.array([getattr(self.pin_model.joints[self.pin_model.getJointId(n)], attr)
                         for n in names])

    def _arm_index(self, side: str) -> ArmIndex:
        names = tuple(spec.arm_joint_names(side))
        joints = self._ids(mujoco.mjtObj.mjOBJ_JOINT, names)
        sites = self._ids(mujoco.mjtObj.mjOBJ_SITE, [f"{side}_tcp", f"{side}_flange", f"{side}_palm"])
        frames = [self.pin_model.getFrameId(f"{side}_{s}") for s in ("tcp", "flange", "palm")]
        return ArmIndex(
            side=side, joint_names=names, qpos=self.model.jnt_qposadr[joints].copy(),
            dof=self.model.jnt_dofadr[joints].copy(),
            actuators=self._ids(mujoco.mjtObj.mjOBJ_ACTUATOR, names),
            pin_q=self._pin_index(names, "idx_q"), pin_v=self._pin_index(names, "idx_v"),
            tcp_site=int(sites[0]), flange_site=int(sites[1]), palm_site=int(sites[2]),
            tcp_frame=frames[0], flange_frame=frames[1], palm_frame=frames[2],
            lower=-spec.ARM_POSITION_LIMIT.copy(), upper=spec.ARM_POSITION_LIMIT.copy(),
            velocity_limit=spec.ARM_VELOCITY_LIMIT.copy(), torque_limit=spec.ARM_TORQUE_LIMIT.copy())

    def _hand_index(self, side: str) -> HandIndex:
        names = tuple(spec.finger_joint_names(side))
        distal = tuple(f"{side}_{finger}_j3" for finger in spec.FINGERS)
        joints = self._ids(mujoco.mjtObj.mjOBJ_JOINT, names)
        distal_joints = self._ids(mujoco.mjtObj.mjOBJ_JOINT, distal)
        tips = [f"{side}_{finger}_tip" for finger in spec.FINGERS]
        n = len(spec.FINGERS)
        return HandIndex(
            side=side, joint_names=names, qpos=self.model.jnt_qposadr[joints].copy(),
            dof=self.model.jnt_dofadr[joints].copy(),
            actuators=self._ids(mujoco.mjtObj.mjOBJ_ACTUATOR, names),
            pin_q=self._pin_index(names, "idx_q"), pin_v=self._pin_index(names, "idx_v"),
            lower=spec.hand_lower(), upper=spec.hand_upper(),
            velocity_limit=np.tile(spec.FINGER_VELOCITY_LIMIT, n),
            torque_limit=np.tile(spec.FINGER_TORQUE_LIMIT, n),
            distal_names=distal, distal_qpos=self.model.jnt_qposadr[distal_joints].copy(),
            distal_dof=self.model.jnt_dofadr[distal_joints].copy(),
            tip_sites=self._ids(mujoco.mjtObj.mjOBJ_SITE, tips),
            tip_frames=np.array([self.pin_model.getFrameId(t) for t in tips]))

    # --- once a tick ----------------------------------------------------------------------
    def update_kinematics(self) -> None:
        """Copy the robot's MuJoCo state into Pinocchio and compute what a controller tick needs:
        frame placements, joint Jacobians, the mass matrix (upper triangle) and ``nle``."""
        np.take(self.data.qpos, self._mj_qpos, out=self.q)
        np.take(self.data.qvel, self._mj_dof, out=self.v)
        model, data = self.pin_model, self.pin_data
        pin.computeJointJacobians(model, data, self.q)  # includes forward kinematics
        pin.updateFramePlacements(model, data)
        pin.crba(model, data, self.q)
        pin.nonLinearEffects(model, data, self.q, self.v)

    def tcp_pose(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and orientation (4,) as a unit quaternion (w, x, y, z)."""
        placement = self.pin_data.oMf[self.arms[side].tcp_frame]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, placement.rotation.reshape(-1))
        return placement.translation.copy(), quat

    def tcp_jacobian(self, side: str) -> np.ndarray:
        """(6, 7) TCP Jacobian, world-aligned, rows linear then angular, columns a1..a7."""
        arm = self.arms[side]
        J = self._jacobian[side]
        J[:] = pin.getFrameJacobian(self.pin_model, self.pin_data, arm.tcp_frame,
                                    pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return J[:, self._arm_slice[side]].copy()

    def tcp_velocity(self, side: str) -> np.ndarray:
        """(6,) TCP velocity, linear then angular, world-aligned."""
        return self.tcp_jacobian(side) @ self.v[self._arm_slice[side]]

    def arm_mass_matrix(self, side: str) -> np.ndarray:
        """(7, 7) joint-space inertia of one arm (armature included), symmetric."""
        s = self._arm_slice[side]
        block = self.pin_data.M[s, s]
        return np.triu(block) + np.triu(block, 1).T

    def arm_bias(self, side: str) -> np.ndarray:
        """(7,) gravity plus Coriolis/centrifugal torques of one arm at the current state."""
        return self.pin_data.nle[self._arm_slice[side]].copy()

    def hand_bias(self, side: str) -> np.ndarray:
        """(15,) gravity plus Coriolis torques of one hand's actuated joints (distal folded in)."""
        return self.pin_data.nle[self.hands[side].pin_v]

    # --- state ----------------------------------------------------------------------------
    def home_qpos(self) -> dict[str, float]:
        """The keyframe ``home`` of darias.xml, joint name -> angle, all robot joints."""
        return dict(zip(self._home_names, self._home_values))

    def reset_home(self) -> None:
        """Put the robot joints at ``home`` at rest with zero commands; objects are untouched."""
        self.data.qpos[self._home_adr] = self._home_values
        self.data.qvel[self._robot_dof] = 0.0
        self.data.qacc_warmstart[self._robot_dof] = 0.0
        self.data.ctrl[self._robot_actuators] = 0.0
        mujoco.mj_forward(self.model, self.data)
