"""Where the impedance controller's inputs come from and its outputs go, once a tick.

The controller (``dmpctl.sim.controller``) reads per arm a *measured row* (TCP quaternion,
fingers, TCP position and twist, joints, joint speeds, motor and servo speeds), the bias torques,
the weight the robot carries itself and the external joint torques, and every few ticks the TCP
Jacobian and M⁻¹Jᵀ; it writes arm torques and finger targets. A plant provides these arrays:

- :class:`MujocoPlant`, the simulator's fast path: views into MuJoCo's own arrays, filled by the
  forward pass of the tick (``mj_step1``: sensors, ``qfrc_bias``), no copy and no second model.
- :class:`InterfacePlant`, any robot behind :class:`dmpctl.robot.interface.RobotIO` (joint state
  in, torques and finger targets out): everything else computed by Pinocchio from the joint
  state, as on a real Darias. Its implementations here: :class:`SimulatedDarias` (MuJoCo physics,
  objects, contacts: the controller then sees only what a real robot's sensors give) and
  :class:`RigidBodyDarias` (Pinocchio's forward dynamics, no contacts: a robot where no MuJoCo
  runs at all).

``begin_tick`` gets this tick's state into the arrays; ``end_tick`` sends the command the
controller wrote and lets the robot run one period.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from dmpctl.robot import darias
from dmpctl.robot.contract import CONTROL_PERIOD, SIDES
from dmpctl.robot.interface import JointState, RobotIO

if TYPE_CHECKING:
    import mujoco

    from dmpctl.robot.index import RobotIndex

#: The measured row's layout (``darias.state_sensors``): where each quantity starts, and its width.
ROW_QUAT, ROW_FINGERS, ROW_POSITION, ROW_VELOCITY, ROW_Q, ROW_QD, ROW_MOTOR_SPEED, ROW_SERVO_SPEED, ROW_END = (
    0, 4, 19, 22, 28, 35, 42, 49, 64)


class Plant(Protocol):
    """What the controller reads and writes (arrays shaped (arm, ...), arms in ``sides`` order)."""

    sides: tuple[str, ...]
    arm_range: np.ndarray  # (arms, 7, 2) rad
    arm_velocity_limit: np.ndarray  # (arms, 7) rad/s
    finger_velocity_limit: np.ndarray  # (arms, 15) rad/s
    measured_rows: np.ndarray  # (arms, 64), the layout above
    bias: np.ndarray  # (arms, 7) gravity + Coriolis of the whole tree, N·m
    gravcomp: np.ndarray  # (arms, 7) the part of the weight the robot carries itself
    constraint: np.ndarray  # (arms, 7) external joint torques (contacts, joint limits)
    ctrl_arm: np.ndarray  # (arms, 7) written: arm torques
    ctrl_fingers: np.ndarray  # (arms, 15) written: finger targets
    ctrl_robot: np.ndarray  # every written value, one contiguous vector (the finite check)

    @property
    def time(self) -> float: ...

    def refresh_kinematics(self, jacobian: np.ndarray, minv_jt_T: np.ndarray) -> None:
        """Write the TCP Jacobians J (arms, 6, 7) and (M⁻¹ Jᵀ)ᵀ (arms, 6, 7), arm columns."""
        ...

    def set_finger_gains(self, stiffness: float, damping: float) -> None: ...

    def begin_tick(self) -> None: ...

    def end_tick(self) -> None: ...


def rows_view(array: np.ndarray, index: np.ndarray) -> np.ndarray:
    """A view of ``array`` (flattened) equal to ``array.ravel()[index]`` for an (n, k) index whose
    rows are consecutive and equally spaced (the robot's layout in MuJoCo's arrays), so that a
    tick copies from MuJoCo with one call instead of gathering. Raises if the layout differs."""
    flat = array.reshape(-1)
    index = np.asarray(index)
    start = int(index[0, 0])
    row_step = int(index[1, 0] - index[0, 0]) if len(index) > 1 else 0
    expected = start + row_step * np.arange(len(index))[:, None] + np.arange(index.shape[1])[None, :]
    if row_step < 0 or not np.array_equal(index, expected):
        raise ValueError("the robot's joints are not laid out as generate.py writes them "
                         f"(rows of consecutive addresses): {index.tolist()}")
    s = flat.strides[0]
    view = np.lib.stride_tricks.as_strided(flat[start:], shape=index.shape, strides=(row_step * s, s))
    assert np.shares_memory(view, array)
    return view


class MujocoPlant:
    """The simulator's own arrays as the controller's inputs and outputs (no copies): the state
    sensors and ``qfrc_bias`` of ``mj_step1``, J from ``mj_jacSite``, M⁻¹Jᵀ from ``mj_solveM`` of
    the whole tree (so the hand's inertia counts), torques and finger targets into ``ctrl``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, index: RobotIndex) -> None:
        import mujoco

        self.model, self.data, self.index = model, data, index
        self._step1, self._step2 = mujoco.mj_step1, mujoco.mj_step2  # bound once: called every tick
        self.sides = index.sides
        self.arm_range, self.arm_velocity_limit = index.arm_range, index.arm_velocity_limit
        self.finger_velocity_limit = index.finger_velocity_limit
        n_arms, nv, d = len(self.sides), model.nv, data
        self.measured_rows = rows_view(d.sensordata, index.state_sensor_adr[:, None] + np.arange(ROW_END)[None, :])
        self.bias = rows_view(d.qfrc_bias, index.arm_dof)
        self.gravcomp = rows_view(d.qfrc_gravcomp, index.arm_dof)
        self.constraint = rows_view(d.qfrc_constraint, index.arm_dof)
        self.ctrl_arm = rows_view(d.ctrl, index.arm_actuator)
        self.ctrl_fingers = rows_view(d.ctrl, index.hand_actuator)
        robot_actuators = np.sort(np.concatenate([index.arm_actuator.ravel(), index.hand_actuator.ravel()]))
        if not np.array_equal(robot_actuators, np.arange(robot_actuators[0], robot_actuators[0] + len(robot_actuators))):
            raise ValueError("the robot's actuators are not consecutive")
        self.ctrl_robot = d.ctrl[robot_actuators[0]:robot_actuators[-1] + 1]
        # [0]: the TCP Jacobians (full width), [1]: (M⁻¹ Jᵀ)ᵀ; the arms' columns as one view.
        self._jac_and_minv = np.zeros((2, n_arms, 6, nv))
        jac_full, minv_full = self._jac_and_minv
        self._jac_rows = [(jac_full[arm, :3], jac_full[arm, 3:], int(site)) for arm, site in enumerate(index.tcp_site)]
        self._jac_flat, self._minv_flat = jac_full.reshape(n_arms * 6, nv), minv_full.reshape(n_arms * 6, nv)
        rows_view(np.zeros(nv), index.arm_dof)  # checks the layout
        dof0 = int(index.arm_dof[0, 0])
        step = int(index.arm_dof[-1, 0] - index.arm_dof[0, 0]) if n_arms > 1 else 0
        s = self._jac_and_minv.strides
        self._arm_jacobian, self._arm_minv_jt_T = np.lib.stride_tricks.as_strided(
            self._jac_and_minv[..., dof0:], shape=(2, n_arms, 6, 7), strides=(s[0], s[1] + step * s[3], s[2], s[3]))

    @property
    def time(self) -> float:
        return float(self.data.time)

    def refresh_kinematics(self, jacobian: np.ndarray, minv_jt_T: np.ndarray) -> None:
        import mujoco

        m, d = self.model, self.data
        for jac_pos, jac_rot, site in self._jac_rows:
            mujoco.mj_jacSite(m, d, jac_pos, jac_rot, site)
        mujoco.mj_solveM(m, d, self._minv_flat, self._jac_flat)
        np.copyto(jacobian, self._arm_jacobian)
        np.copyto(minv_jt_T, self._arm_minv_jt_T)

    def set_finger_gains(self, stiffness: float, damping: float) -> None:
        """The hand servos' gains (the model's finger actuators): force = K (target − q) − D q̇."""
        m = self.model
        actuators = self.index.hand_actuator.ravel()
        m.actuator_gainprm[actuators, 0] = stiffness
        m.actuator_biasprm[actuators, 0] = 0.0
        m.actuator_biasprm[actuators, 1] = -stiffness
        m.actuator_biasprm[actuators, 2] = -damping

    def begin_tick(self) -> None:
        self._step1(self.model, self.data)

    def end_tick(self) -> None:
        self._step2(self.model, self.data)


def _joint_index(model: Any, names: list[str], attribute: str) -> np.ndarray:
    ids = [model.getJointId(name) for name in names]
    missing = [name for name, j in zip(names, ids) if j >= model.njoints]
    if missing:
        raise ValueError(f"the robot model has no joints {missing[:3]}")
    return np.array([getattr(model.joints[j], attribute) for j in ids])


class RobotLayout:
    """Where both arms' and hands' joints sit in a Pinocchio model's q and v (by MJCF name)."""

    def __init__(self, model: Any, sides: tuple[str, ...] = SIDES) -> None:
        self.sides = sides
        self.arm_q = np.array([_joint_index(model, darias.arm_joint_names(s), "idx_q") for s in sides])
        self.arm_v = np.array([_joint_index(model, darias.arm_joint_names(s), "idx_v") for s in sides])
        self.finger_q = np.array([_joint_index(model, darias.finger_joint_names(s), "idx_q") for s in sides])
        self.finger_v = np.array([_joint_index(model, darias.finger_joint_names(s), "idx_v") for s in sides])
        covered = np.sort(np.concatenate([self.arm_v.ravel(), self.finger_v.ravel()]))
        if model.nq != model.nv or not np.array_equal(covered, np.arange(model.nv)):
            raise ValueError("the robot model must have exactly the arms' and the hands' one-DoF joints "
                             "(the distal finger joints as mimics: dmpctl.robot.model.build_pinocchio_model)")

    def q_v(self, state: JointState, q: np.ndarray, v: np.ndarray) -> None:
        """Fill Pinocchio's q and v from a joint state."""
        q[self.arm_q], v[self.arm_v] = state.arm_position, state.arm_velocity
        q[self.finger_q], v[self.finger_v] = state.finger_position, state.finger_velocity


class InterfacePlant:
    """The controller's inputs computed by Pinocchio from a :class:`RobotIO`'s joint state.

    Every tick: forward kinematics (TCP pose and twist), the bias torques (RNEA) and the weight
    the robot carries itself; every refresh (``refresh_kinematics``): J and the arm's block of
    M⁻¹ (CRBA, one solve). ``model``: the robot's Pinocchio model (default
    ``build_pinocchio_model()``, the hand's coupling as mimic joints; its joints are found by the
    Darias MJCF names, ``{side}_a1..a7`` and ``{side}_{finger}_j0..j2``, its TCP frames are
    ``left_tcp`` and ``right_tcp``); ``compensated``: joint name → fraction of its body's weight
    the robot carries itself (default: what the MJCF's ``gravcomp`` says, the simulated Darias'
    hands; **a real Darias: pass** ``compensated={}``, it carries nothing itself).
    """

    def __init__(self, io: RobotIO, model: Any = None, compensated: dict[str, float] | None = None,
                 sides: tuple[str, ...] = SIDES) -> None:
        import pinocchio as pin

        from dmpctl.robot.dynamics import WORLD_ALIGNED, mjcf_gravity_compensation, weight_share_model
        from dmpctl.robot.pinocchio_model import DEFAULT_ROBOT_XML, build_pinocchio_model

        self._pin, self._frame = pin, WORLD_ALIGNED
        self.io = io
        self.model = build_pinocchio_model() if model is None else pin.Model(model)
        self.data = self.model.createData()
        self.sides = sides
        self.layout = RobotLayout(self.model, sides)
        n = len(sides)
        self.arm_range = np.stack([np.stack([self.model.lowerPositionLimit[ix], self.model.upperPositionLimit[ix]], axis=-1)
                                   for ix in self.layout.arm_q])
        self.arm_velocity_limit = self.model.velocityLimit[self.layout.arm_v].copy()
        self.finger_velocity_limit = self.model.velocityLimit[self.layout.finger_v].copy()
        self._tcp = [self.model.getFrameId(f"{side}_tcp") for side in sides]
        if any(frame >= self.model.nframes for frame in self._tcp):
            raise ValueError("the robot model has no frames left_tcp and right_tcp")
        fractions = mjcf_gravity_compensation(DEFAULT_ROBOT_XML) if compensated is None else compensated
        self._compensated = weight_share_model(self.model, fractions)  # its gravity: the weight the robot carries
        self._compensated_data = self._compensated.createData()
        self.q, self.v = pin.neutral(self.model), np.zeros(self.model.nv)
        self.measured_rows = np.zeros((n, ROW_END))
        self.bias, self.gravcomp, self.constraint = np.zeros((n, 7)), np.zeros((n, 7)), np.zeros((n, 7))
        self._command = np.zeros((n, 22))
        self.ctrl_arm, self.ctrl_fingers = self._command[:, :7], self._command[:, 7:]
        self.ctrl_robot = self._command.reshape(-1)
        self._time = 0.0
        self._unit_columns = np.eye(self.model.nv)

    @property
    def time(self) -> float:
        return self._time

    def begin_tick(self) -> None:
        """Read the joint state; TCP poses and twists, bias and carried weight from Pinocchio."""
        pin, model, data = self._pin, self.model, self.data
        state = self.io.read()
        self._time = state.time
        self.layout.q_v(state, self.q, self.v)
        pin.forwardKinematics(model, data, self.q, self.v)
        pin.updateFramePlacements(model, data)
        rows = self.measured_rows
        for arm, frame in enumerate(self._tcp):
            placement = data.oMf[frame]
            x, y, z, w = pin.Quaternion(placement.rotation).coeffs()
            quaternion = np.array([w, x, y, z])
            previous = rows[arm, ROW_QUAT:ROW_FINGERS]
            # the sign continuous from tick to tick (as MuJoCo's sensor is): recordings need no unflipping
            rows[arm, ROW_QUAT:ROW_FINGERS] = -quaternion if quaternion @ previous < 0 else quaternion
            rows[arm, ROW_POSITION:ROW_VELOCITY] = placement.translation
            twist = pin.getFrameVelocity(model, data, frame, self._frame)
            rows[arm, ROW_VELOCITY:ROW_VELOCITY + 3] = twist.linear
            rows[arm, ROW_VELOCITY + 3:ROW_Q] = twist.angular
        rows[:, ROW_FINGERS:ROW_POSITION] = state.finger_position
        rows[:, ROW_Q:ROW_QD] = state.arm_position
        rows[:, ROW_QD:ROW_MOTOR_SPEED] = state.arm_velocity
        rows[:, ROW_MOTOR_SPEED:ROW_SERVO_SPEED] = state.arm_velocity  # direct drives: motor speed = joint speed
        rows[:, ROW_SERVO_SPEED:ROW_END] = state.finger_velocity
        self.bias[:] = pin.nonLinearEffects(model, data, self.q, self.v)[self.layout.arm_v]
        self.gravcomp[:] = pin.computeGeneralizedGravity(self._compensated, self._compensated_data, self.q)[self.layout.arm_v]
        self.constraint[:] = state.external_torque

    def refresh_kinematics(self, jacobian: np.ndarray, minv_jt_T: np.ndarray) -> None:
        pin, model, data = self._pin, self.model, self.data
        pin.computeJointJacobians(model, data, self.q)
        upper = pin.crba(model, data, self.q, pin.Convention.WORLD)
        M = np.triu(upper) + np.triu(upper, 1).T
        for arm, frame in enumerate(self._tcp):
            columns = self.layout.arm_v[arm]
            J = pin.getFrameJacobian(model, data, frame, self._frame)[:, columns]
            minv = np.linalg.solve(M, self._unit_columns[:, columns])[columns]  # the arm's block of M⁻¹
            jacobian[arm] = J
            minv_jt_T[arm] = J @ (0.5 * (minv + minv.T))

    def set_finger_gains(self, stiffness: float, damping: float) -> None:
        self.io.set_finger_gains(stiffness, damping)

    def end_tick(self) -> None:
        self.io.write(self.ctrl_arm, self.ctrl_fingers)


class SimulatedDarias:
    """:class:`RobotIO` of the simulated Darias: MuJoCo's physics (objects, contacts, the cut)
    read only as a real robot's sensors would be (joint positions and speeds, the external joint
    torques of the last step's constraint forces) and driven only by torques and finger targets."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, index: RobotIndex) -> None:
        self.model, self.data, self.index = model, data, index
        self._mujoco_plant = MujocoPlant(model, data, index)  # its ctrl views and servo gains
        self.state = JointState.zeros(len(index.sides))

    def read(self) -> JointState:
        import mujoco

        mujoco.mj_step1(self.model, self.data)
        d, ix, s = self.data, self.index, self.state
        s.time = float(d.time)
        s.arm_position[:], s.arm_velocity[:] = d.qpos[ix.arm_qpos], d.qvel[ix.arm_dof]
        s.finger_position[:], s.finger_velocity[:] = d.qpos[ix.hand_qpos], d.qvel[ix.hand_dof]
        s.external_torque[:] = d.qfrc_constraint[ix.arm_dof]
        return s

    def write(self, arm_torque: np.ndarray, finger_target: np.ndarray) -> None:
        import mujoco

        self._mujoco_plant.ctrl_arm[:] = arm_torque
        self._mujoco_plant.ctrl_fingers[:] = finger_target
        mujoco.mj_step2(self.model, self.data)

    def set_finger_gains(self, stiffness: float, damping: float) -> None:
        self._mujoco_plant.set_finger_gains(stiffness, damping)


class RigidBodyDarias:
    """:class:`RobotIO` of a Darias integrated by Pinocchio alone (no MuJoCo, no contacts): M q̈ =
    τ + τ_carried − b(q, q̇) − d q̇ with the MJCF's armature, joint damping and carried finger weight,
    the hands' servos τ = K (target − q) − D q̇ inside, semi-implicit Euler at 1 kHz, joints
    stopped at their limits. What a controller behind :class:`RobotIO` runs on where no simulator
    does (tests, benches), standing in for hardware. ``q0``: the joint state it starts in
    (default: the MJCF's ``home`` keyframe, at rest)."""

    def __init__(self, q0: JointState | None = None, model: Any = None) -> None:
        import pinocchio as pin

        from dmpctl.robot.dynamics import mjcf_gravity_compensation, weight_share_model
        from dmpctl.robot.pinocchio_model import DEFAULT_ROBOT_XML, build_pinocchio_model

        self._pin = pin
        self.model = build_pinocchio_model() if model is None else pin.Model(model)
        self.data = self.model.createData()
        self.layout = RobotLayout(self.model)
        self._carried = weight_share_model(self.model, mjcf_gravity_compensation(DEFAULT_ROBOT_XML))
        self._carried_data = self._carried.createData()
        self.damping = np.zeros(self.model.nv)
        self.damping[self.layout.arm_v] = darias.ARM_DAMPING
        self.damping[self.layout.finger_v] = darias.FINGER_DAMPING
        # the MJCF's home keyframe unless told otherwise (all-zero joints are the straight, singular arm)
        self.q = np.array(self.model.referenceConfigurations["home"]) if "home" in self.model.referenceConfigurations \
            else pin.neutral(self.model)
        self.v = np.zeros(self.model.nv)
        self.time = 0.0
        self.finger_stiffness, self.finger_damping = darias.FINGER_STIFFNESS, darias.FINGER_SERVO_DAMPING
        if q0 is not None:
            self.layout.q_v(q0, self.q, self.v)
            self.time = q0.time
        self.state = JointState.zeros()

    def read(self) -> JointState:
        s, lay = self.state, self.layout
        s.time = self.time
        s.arm_position[:], s.arm_velocity[:] = self.q[lay.arm_q], self.v[lay.arm_v]
        s.finger_position[:], s.finger_velocity[:] = self.q[lay.finger_q], self.v[lay.finger_v]
        return s

    def write(self, arm_torque: np.ndarray, finger_target: np.ndarray) -> None:
        pin, model, data, lay = self._pin, self.model, self.data, self.layout
        tau = -self.damping * self.v
        tau[lay.arm_v] += arm_torque
        tau[lay.finger_v] += (self.finger_stiffness * (finger_target - self.q[lay.finger_q])
                              - self.finger_damping * self.v[lay.finger_v])
        tau += pin.computeGeneralizedGravity(self._carried, self._carried_data, self.q)
        upper = pin.crba(model, data, self.q, pin.Convention.WORLD)
        M = np.triu(upper) + np.triu(upper, 1).T
        acceleration = np.linalg.solve(M, tau - pin.nonLinearEffects(model, data, self.q, self.v))
        self.v += acceleration * CONTROL_PERIOD
        self.q += self.v * CONTROL_PERIOD
        low, high = model.lowerPositionLimit, model.upperPositionLimit
        stopped = (self.q < low) | (self.q > high)
        self.q[:] = np.clip(self.q, low, high)
        self.v[stopped] = 0.0
        self.time += CONTROL_PERIOD

    def set_finger_gains(self, stiffness: float, damping: float) -> None:
        self.finger_stiffness, self.finger_damping = stiffness, damping
