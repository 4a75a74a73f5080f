"""Index maps of Darias inside a whole MuJoCo scene, by the MJCF names of ``darias.py``.

Looked up by name, never by slicing ``qpos``: the objects' free joints shift addresses. MuJoCo
only (no Pinocchio): the 1 kHz loop uses it, and ``Darias`` builds its per-side maps from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dmpctl.robot import darias
from dmpctl.robot.contract import SIDES


def _ids(model: mujoco.MjModel, kind: mujoco.mjtObj, names: list[str]) -> np.ndarray:
    ids = np.array([mujoco.mj_name2id(model, kind, name) for name in names])
    missing = [name for name, i in zip(names, ids) if i < 0]
    if missing:
        raise ValueError(f"the model lacks {kind.name.removeprefix('mjOBJ_').lower()}s {missing}")
    return ids


@dataclass(frozen=True)
class RobotIndex:
    """qpos/dof/actuator/site indices of both arms and hands, shaped (arm, joint)."""

    sides: tuple[str, ...]
    arm_qpos: np.ndarray  # (2, 7)
    arm_dof: np.ndarray  # (2, 7)
    arm_actuator: np.ndarray  # (2, 7)
    hand_qpos: np.ndarray  # (2, 15) actuated finger joints, contract order
    hand_dof: np.ndarray  # (2, 15)
    hand_actuator: np.ndarray  # (2, 15)
    hand_distal_qpos: np.ndarray  # (2, 5) the coupled distal joints (j3), thumb..little
    hand_distal_dof: np.ndarray  # (2, 5)
    tcp_site: np.ndarray  # (2,)
    flange_site: np.ndarray  # (2,)
    palm_site: np.ndarray  # (2,)
    tip_site: np.ndarray  # (2, 5) fingertips, thumb..little
    state_sensor_adr: np.ndarray  # (2,) where each side's block of darias.state_sensors starts in sensordata
    arm_range: np.ndarray  # (2, 7, 2) joint position limits, rad
    arm_velocity_limit: np.ndarray  # (2, 7) rad/s
    arm_torque_limit: np.ndarray  # (2, 7) N·m (the motors' ctrlrange)
    finger_velocity_limit: np.ndarray  # (2, 15)
    finger_torque_limit: np.ndarray  # (2, 15) N·m (the finger servos' forcerange)
    finger_lower: np.ndarray  # (15,)
    finger_upper: np.ndarray  # (15,)

    @classmethod
    def from_model(cls, model: mujoco.MjModel, sides: tuple[str, ...] = SIDES) -> RobotIndex:
        J, A, S = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_SITE
        arm_joints = [_ids(model, J, darias.arm_joint_names(s)) for s in sides]
        hand_joints = [_ids(model, J, darias.finger_joint_names(s)) for s in sides]
        arm_act = np.array([_ids(model, A, darias.arm_joint_names(s)) for s in sides])
        hand_act = np.array([_ids(model, A, darias.finger_joint_names(s)) for s in sides])
        torque = np.abs(model.actuator_ctrlrange[arm_act]).min(axis=-1)
        finger_torque = np.abs(model.actuator_forcerange[hand_act]).min(axis=-1)
        distal = [_ids(model, J, [f"{s}_{f}_j3" for f in darias.FINGERS]) for s in sides]
        sensor_adr = []
        for s in sides:
            sensors = darias.state_sensors(s)
            ids = _ids(model, mujoco.mjtObj.mjOBJ_SENSOR, [name for _, name, _ in sensors])
            offsets = np.cumsum([0] + [dim for *_, dim in sensors[:-1]])
            adr = model.sensor_adr[ids]
            if not np.array_equal(adr - adr[0], offsets) or not np.array_equal(model.sensor_dim[ids],
                                                                                [d for *_, d in sensors]):
                raise ValueError(f"the {s} state sensors are not one block in darias.state_sensors' order")
            sensor_adr.append(int(adr[0]))
        return cls(
            sides=tuple(sides),
            arm_qpos=np.array([model.jnt_qposadr[j] for j in arm_joints]),
            arm_dof=np.array([model.jnt_dofadr[j] for j in arm_joints]),
            arm_actuator=arm_act,
            hand_qpos=np.array([model.jnt_qposadr[j] for j in hand_joints]),
            hand_dof=np.array([model.jnt_dofadr[j] for j in hand_joints]),
            hand_actuator=hand_act,
            hand_distal_qpos=np.array([model.jnt_qposadr[j] for j in distal]),
            hand_distal_dof=np.array([model.jnt_dofadr[j] for j in distal]),
            tcp_site=_ids(model, S, [f"{s}_tcp" for s in sides]),
            flange_site=_ids(model, S, [f"{s}_flange" for s in sides]),
            palm_site=_ids(model, S, [f"{s}_palm" for s in sides]),
            tip_site=np.array([_ids(model, S, [f"{s}_{f}_tip" for f in darias.FINGERS]) for s in sides]),
            state_sensor_adr=np.array(sensor_adr),
            arm_range=np.array([model.jnt_range[j] for j in arm_joints]),
            arm_velocity_limit=np.tile(darias.ARM_VELOCITY_LIMIT, (len(sides), 1)),
            arm_torque_limit=torque,
            finger_velocity_limit=np.tile(np.tile(darias.FINGER_VELOCITY_LIMIT, 5), (len(sides), 1)),
            finger_torque_limit=finger_torque,
            finger_lower=darias.hand_lower(),
            finger_upper=darias.hand_upper(),
        )

    def side_index(self, side: str) -> int:
        try:
            return self.sides.index(side)
        except ValueError:
            raise ValueError(f"unknown arm {side!r}; expected one of {self.sides}") from None
