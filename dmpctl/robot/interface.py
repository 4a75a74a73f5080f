"""The robot as the controller sees it: joint state in, torques and finger targets out.

This is the seam where a real Darias takes the simulator's place (the paper's SL talks to the
LWRs through their fast research interface and to the hands through their own bus). One tick of
the 1 kHz loop reads a :class:`JointState` (``read``) and writes the arm torques and finger
targets (``write``); everything the controller needs beyond that (TCP poses, Jacobians, the mass
matrix, gravity and Coriolis) it computes from a kinematic and dynamic model (Pinocchio:
``dmpctl.sim.plant.InterfacePlant``). Serving such a robot::

    robot = Robot(InterfacePlant(MyDarias(), compensated={}))   # dmpctl.sim.robot.Robot: holds where it is
    server = Server(robot, ServerConfig(port=47707))             # dmpctl.remote.server
    server.serve()                                               # server.address: where it listens

Timing: the server paces ticks to its own monotonic clock (1 ms deadlines) and calls ``read``
then ``write`` once a tick; a ``read`` that blocks until the robot's state arrives makes the
robot's clock the pace (the server counts the ticks it is late). ``JointState.time`` is what
recordings and safety events are stamped with. A ``read`` or ``write`` that raises stops the
motion: the server logs it in ``last_error`` and commands a hold, which on hardware is only as good
as the next successful ``write``; a driver that loses its robot should stop it itself.

Conventions (``dmpctl.robot.contract``): arms in ``SIDES`` order (left, right); each arm's seven
joints a1..a7; each hand's 15 actuated finger joints thumb..little, j0 j1 j2 (the distal joint
follows the medial one through the hand's coupling and is not reported); radians, rad/s, N·m,
seconds. Arm torques are the whole joint torque (the robot compensates nothing by itself); finger
targets go to the hand's own joint impedance (its firmware), whose gains :meth:`RobotIO.set_finger_gains` sets.

Implementations: the simulated Darias (``dmpctl.sim.plant.SimulatedDarias``, MuJoCo physics
with objects and contacts) and a rigid-body robot without contacts integrated by Pinocchio
(``dmpctl.sim.plant.RigidBodyDarias``: a robot where no MuJoCo runs, for tests and benches).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from dmpctl.robot.contract import SIDES

N_ARM_JOINTS, N_FINGER_JOINTS = 7, 15


@dataclass
class JointState:
    """What the robot's joint sensors report at one tick."""

    time: float  # s, the robot's clock
    arm_position: np.ndarray  # (2, 7) rad
    arm_velocity: np.ndarray  # (2, 7) rad/s
    finger_position: np.ndarray  # (2, 15) rad
    finger_velocity: np.ndarray  # (2, 15) rad/s
    #: (2, 7) N·m: the joints' estimate of the torque external forces exert on them (the LWR's
    #: τ_ext, the sign of MuJoCo's ``qfrc_constraint``: positive along the joint axis); zero where
    #: the robot has no such estimate (the contact monitor, ``SafetyLimits.max_contact_force`` at
    #: the TCP, then sees nothing).
    external_torque: np.ndarray = field(default_factory=lambda: np.zeros((len(SIDES), N_ARM_JOINTS)))

    @classmethod
    def zeros(cls, n_arms: int = len(SIDES)) -> JointState:
        return cls(0.0, np.zeros((n_arms, N_ARM_JOINTS)), np.zeros((n_arms, N_ARM_JOINTS)),
                   np.zeros((n_arms, N_FINGER_JOINTS)), np.zeros((n_arms, N_FINGER_JOINTS)), np.zeros((n_arms, N_ARM_JOINTS)))


class RobotIO(Protocol):
    """A two-armed robot ticking at 1 kHz: ``read`` this tick's state, ``write`` this tick's
    command (the robot then runs it for one control period)."""

    def read(self) -> JointState:
        """This tick's joint state (on hardware: blocks until the robot's next state arrives)."""
        ...

    def write(self, arm_torque: np.ndarray, finger_target: np.ndarray) -> None:
        """Arm joint torques (2, 7) N·m and finger joint targets (2, 15) rad for this period."""
        ...

    def set_finger_gains(self, stiffness: float, damping: float) -> None:
        """The hands' joint impedance: τ = K (target − q) − D q̇ (N·m/rad, N·m·s/rad)."""
        ...
