"""The ``Darias`` robot: one MuJoCo scene, one Pinocchio model of the robot, index maps by name.

MuJoCo simulates the whole scene (robot and objects); Pinocchio holds the robot alone, read from
``robots/darias/darias.xml``, with each distal finger joint turned into a mimic of the medial one
(MuJoCo couples them by a joint equality), so Pinocchio has 44 DoF where MuJoCo's robot has 54.
Everything is mapped by joint, site and actuator name (MuJoCo's side: ``RobotIndex``, the one
map the 1 kHz loop uses too): objects' free joints shift ``qpos`` addresses, so nothing here
slices ``qpos``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from dmpctl.errors import DmpctlError
from dmpctl.robot import darias as spec
from dmpctl.robot.index import RobotIndex
from dmpctl.robot.pinocchio_model import DEFAULT_ROBOT_XML, DEFAULT_SCENE_XML, REPO_ROOT, ROBOT_DIR, build_pinocchio_model

__all__ = ["DEFAULT_ROBOT_XML", "DEFAULT_SCENE_XML", "REPO_ROOT", "ROBOT_DIR", "ArmIndex", "Darias", "HandIndex",
           "build_pinocchio_model"]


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


class _TickCache:
    """Preallocated per-arm results of ``update_kinematics`` (no allocation per tick)."""

    def __init__(self, arm_dof: np.ndarray) -> None:
        self.position = np.zeros(3)
        self.quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.jacobian = np.zeros((6, 7))
        self.velocity = np.zeros(6)
        self.mass = np.zeros((7, 7))
        self.bias = np.zeros(7)
        self.lower = np.tri(7, k=-1, dtype=bool)  # strictly lower triangle
        # An arm's seven MuJoCo dofs are consecutive (a chain of one-joint bodies).
        self.mj_dof = slice(int(arm_dof[0]), int(arm_dof[0]) + 7)


class Darias:
    """Darias in a MuJoCo scene plus its Pinocchio model; one ``update_kinematics`` per tick."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, pin_model: pin.Model,
                 home_qpos: dict[str, float], backend: str = "pinocchio") -> None:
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
        try:
            self.index = RobotIndex.from_model(model)
        except ValueError as error:
            raise DmpctlError(f"the MuJoCo scene does not hold Darias: {error}") from None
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
        if backend not in ("pinocchio", "mujoco"):
            raise DmpctlError(f"unknown kinematics backend {backend!r}: pinocchio or mujoco")
        self.backend = backend
        for side, arm in self.arms.items():
            if not np.array_equal(arm.dof, np.arange(arm.dof[0], arm.dof[0] + 7)):
                raise DmpctlError(f"{side} arm's MuJoCo dofs are not consecutive")
        self._cache = {side: _TickCache(self.arms[side].dof) for side in spec.SIDES}
        self._full_mass = np.zeros((model.nv, model.nv))
        self._jac_pos = np.zeros((3, model.nv))
        self._jac_rot = np.zeros((3, model.nv))

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def load(cls, scene: str | Path | None = None, robot: str | Path | None = None,
             backend: str = "pinocchio") -> Darias:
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
        return cls(model, mujoco.MjData(model), build_pinocchio_model(robot_path), home, backend)

    def _check_joints(self) -> None:
        missing = [self.pin_model.names[j] for j in range(1, self.pin_model.njoints)
                   if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT,
                                        self.pin_model.names[j]) < 0]
        if missing:
            raise DmpctlError(f"the MuJoCo scene lacks robot joints: {', '.join(missing[:5])}")

    def _pin_index(self, names, attr: str) -> np.ndarray:
        return np.array([getattr(self.pin_model.joints[self.pin_model.getJointId(n)], attr)
                         for n in names])

    def _arm_index(self, side: str) -> ArmIndex:
        names = tuple(spec.arm_joint_names(side))
        ix, k = self.index, self.index.side_index(side)
        frames = [self.pin_model.getFrameId(f"{side}_{s}") for s in ("tcp", "flange", "palm")]
        return ArmIndex(
            side=side, joint_names=names, qpos=ix.arm_qpos[k].copy(), dof=ix.arm_dof[k].copy(),
            actuators=ix.arm_actuator[k].copy(),
            pin_q=self._pin_index(names, "idx_q"), pin_v=self._pin_index(names, "idx_v"),
            tcp_site=int(ix.tcp_site[k]), flange_site=int(ix.flange_site[k]), palm_site=int(ix.palm_site[k]),
            tcp_frame=frames[0], flange_frame=frames[1], palm_frame=frames[2],
            lower=-spec.ARM_POSITION_LIMIT.copy(), upper=spec.ARM_POSITION_LIMIT.copy(),
            velocity_limit=spec.ARM_VELOCITY_LIMIT.copy(), torque_limit=spec.ARM_TORQUE_LIMIT.copy())

    def _hand_index(self, side: str) -> HandIndex:
        names = tuple(spec.finger_joint_names(side))
        ix, k = self.index, self.index.side_index(side)
        n = len(spec.FINGERS)
        return HandIndex(
            side=side, joint_names=names, qpos=ix.hand_qpos[k].copy(), dof=ix.hand_dof[k].copy(),
            actuators=ix.hand_actuator[k].copy(),
            pin_q=self._pin_index(names, "idx_q"), pin_v=self._pin_index(names, "idx_v"),
            lower=spec.hand_lower(), upper=spec.hand_upper(),
            velocity_limit=np.tile(spec.FINGER_VELOCITY_LIMIT, n),
            torque_limit=np.tile(spec.FINGER_TORQUE_LIMIT, n),
            distal_names=tuple(f"{side}_{finger}_j3" for finger in spec.FINGERS),
            distal_qpos=ix.hand_distal_qpos[k].copy(), distal_dof=ix.hand_distal_dof[k].copy(),
            tip_sites=ix.tip_site[k].copy(),
            tip_frames=np.array([self.pin_model.getFrameId(f"{side}_{finger}_tip") for finger in spec.FINGERS]))

    # --- once a tick ----------------------------------------------------------------------
    def update_kinematics(self, mujoco_is_current: bool = False) -> None:
        """Compute once what a controller tick needs: TCP poses and velocities, TCP Jacobians,
        arm mass matrices and bias (gravity + Coriolis) torques, hand bias torques.

        Backend ``"pinocchio"`` (default) copies the robot's MuJoCo ``qpos``/``qvel`` into
        Pinocchio and runs its algorithms. Backend ``"mujoco"`` uses MuJoCo's own quantities
        for the whole scene: it recomputes them (kinematics, inertia, bias; no collisions), or
        reads them as they are when ``mujoco_is_current`` (after ``mj_step1``/``mj_forward``).
        Both agree to ~1e-12 (``tests/test_robot_model.py``).
        """
        if self.backend == "pinocchio":
            self._update_pinocchio()
        else:
            self._update_mujoco(mujoco_is_current)

    def _update_pinocchio(self) -> None:
        np.take(self.data.qpos, self._mj_qpos, out=self.q)
        np.take(self.data.qvel, self._mj_dof, out=self.v)
        model, data = self.pin_model, self.pin_data
        pin.computeJointJacobians(model, data, self.q)  # includes forward kinematics
        pin.updateFramePlacements(model, data)
        pin.crba(model, data, self.q, pin.Convention.WORLD)  # upper triangle only
        pin.nonLinearEffects(model, data, self.q, self.v)
        world_aligned = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for side, s in self._arm_slice.items():
            arm, c = self.arms[side], self._cache[side]
            placement = data.oMf[arm.tcp_frame]
            c.position[:] = placement.translation
            mujoco.mju_mat2Quat(c.quat, placement.rotation.ravel())
            c.jacobian[:] = pin.getFrameJacobian(model, data, arm.tcp_frame, world_aligned)[:, s]
            c.mass[:] = data.M[s, s]
            np.copyto(c.mass, c.mass.T, where=c.lower)
            c.bias[:] = data.nle[s]
            np.dot(c.jacobian, self.v[s], out=c.velocity)

    def _update_mujoco(self, is_current: bool) -> None:
        m, d = self.model, self.data
        if not is_current:
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_makeM(m, d)
            mujoco.mj_comVel(m, d)
            mujoco.mj_rne(m, d, 0, d.qfrc_bias)
        mujoco.mj_fullM(m, d, self._full_mass)
        for side, arm in self.arms.items():
            c = self._cache[side]
            c.position[:] = d.site_xpos[arm.tcp_site]
            mujoco.mju_mat2Quat(c.quat, d.site_xmat[arm.tcp_site])
            mujoco.mj_jacSite(m, d, self._jac_pos, self._jac_rot, arm.tcp_site)
            s = c.mj_dof
            c.jacobian[:3] = self._jac_pos[:, s]
            c.jacobian[3:] = self._jac_rot[:, s]
            c.mass[:] = self._full_mass[s, s]
            c.bias[:] = d.qfrc_bias[s]
            np.dot(c.jacobian, d.qvel[s], out=c.velocity)

    def tcp_pose(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) and orientation (4,) as a unit quaternion (w, x, y, z)."""
        c = self._cache[side]
        return c.position.copy(), c.quat.copy()

    def tcp_jacobian(self, side: str) -> np.ndarray:
        """(6, 7) TCP Jacobian, world-aligned, rows linear then angular, columns a1..a7."""
        return self._cache[side].jacobian.copy()

    def tcp_velocity(self, side: str) -> np.ndarray:
        """(6,) TCP velocity, linear then angular, world-aligned."""
        return self._cache[side].velocity.copy()

    def arm_mass_matrix(self, side: str) -> np.ndarray:
        """(7, 7) joint-space inertia of one arm (armature included), symmetric."""
        return self._cache[side].mass.copy()

    def arm_bias(self, side: str) -> np.ndarray:
        """(7,) gravity plus Coriolis/centrifugal torques of one arm at the current state."""
        return self._cache[side].bias.copy()

    def hand_bias(self, side: str) -> np.ndarray:
        """(15,) gravity plus Coriolis torques on one hand's actuated joints (the coupled
        distal joint's share added to the medial one), in the ``hands[side]`` order, at the
        state of the last ``update_kinematics`` (computed on demand: not every tick needs it)."""
        hand = self.hands[side]
        if self.backend == "pinocchio":
            return self.pin_data.nle[hand.pin_v]
        bias = self.data.qfrc_bias[hand.dof]
        bias[2::3] += self.data.qfrc_bias[hand.distal_dof]  # the distal joint rides on j2
        return bias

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
