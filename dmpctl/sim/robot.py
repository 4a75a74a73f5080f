"""The commanded robot at 1 kHz: commands, trajectory sources, recorders and the impedance
controller over a plant, knowing nothing of MuJoCo.

One tick: take the queued commands, ``plant.begin_tick()`` (this tick's state: in the simulator
``mj_step1``, behind a robot interface the joint state read and the kinematics and dynamics
computed by Pinocchio), advance each arm's trajectory source, compute torques and safety, record,
``plant.end_tick()`` (the command sent; the robot runs one period). :class:`~dmpctl.sim.Simulation`
is this robot with MuJoCo's physics, objects, the cut and motion capture around it; on its own,
over :class:`~dmpctl.sim.plant.InterfacePlant`, it drives any :class:`~dmpctl.robot.interface.RobotIO`
(a real Darias, or :class:`~dmpctl.sim.plant.RigidBodyDarias` where no MuJoCo runs).

    robot = Robot(InterfacePlant(RigidBodyDarias(start)))
    robot.submit(ExecuteReference("left", reference, record=True, result=future))
    robot.run(reference.duration + 0.5)
"""

from __future__ import annotations

import logging
import queue
from concurrent.futures import Future
from typing import cast

import numpy as np

from dmpctl.robot import darias
from dmpctl.robot.darias import FINGER_TARGET_MARGIN
from dmpctl.sim import controller as _layout
from dmpctl.sim.commands import (
    CONTROL_PERIOD,
    ArmRecording,
    Command,
    ExecuteReference,
    GoToPosture,
    GravityCompensation,
    Reference,
    SetFingers,
    Stop,
)
from dmpctl.sim.controller import ArmMode, ControllerConfig, ImpedanceController
from dmpctl.sim.plant import Plant
from dmpctl.sim.safety import SafetyEvent

log = logging.getLogger("dmpctl.sim")

#: Finger targets may lie a little beyond the joint range (the servos' ctrlrange): a closed hand
#: then keeps squeezing (the paper's goal offsets), the joint limit stops the finger itself.
_FINGER_TARGET_RANGE = (darias.hand_lower() - FINGER_TARGET_MARGIN, darias.hand_upper() + FINGER_TARGET_MARGIN)


def minimum_jerk(s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk phase and its derivative with respect to s, for s in [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2), 30 * s**2 * (1 - s) ** 2


class _Recorder:
    """Growable 1 kHz buffer of one arm's state; one row a tick (the time and the controller's
    measured row as it lies), no allocation per tick; sorted into a ``ArmRecording`` at the end."""

    WIDTH = 1 + _layout.MEASURED_WIDTH

    def __init__(self, side: str, arm: int, ctrl: ImpedanceController, result: Future | None,
                 capacity: int = 20000) -> None:
        self.side, self.arm, self.result = side, arm, result
        self._measured = ctrl.measured_rows[arm, : self.WIDTH - 1]
        self.buffer = np.empty((capacity, self.WIDTH))
        self.n = 0

    def append(self, t: float) -> None:
        if self.n == len(self.buffer):
            self.buffer = np.concatenate([self.buffer, np.empty_like(self.buffer)])
        row = self.buffer[self.n]
        row[0] = t
        row[1:] = self._measured
        self.n += 1

    def finish(self) -> ArmRecording:
        measured = self.buffer[: self.n, 1:]
        columns = {name: measured[:, c].copy() for name, c in _layout.MEASURED_COLUMNS.items()}
        rec = ArmRecording(self.buffer[: self.n, 0].copy(), side=self.side, **columns)
        if self.result is not None and not self.result.done():
            self.result.set_result(rec)
        return rec


class _ReferencePlayer:
    """Writes a reference's samples into the controller's target row, one copy a tick: the
    samples are packed once in the row's layout ([fingers] quaternion, position, velocity)."""

    fingers = False  # it drives the arm (and the fingers too when the reference has them)

    def __init__(self, reference: Reference, start_tick: int, ctrl: ImpedanceController, arm: int) -> None:
        self.reference, self.start_tick, self.arm = reference, start_tick, arm
        self.last = len(reference) - 1
        assert reference.velocity is not None  # Reference.__post_init__ fills it in
        parts = [reference.quaternion, reference.position, reference.velocity]
        if reference.fingers is not None:
            parts.insert(0, np.clip(reference.fingers, *_FINGER_TARGET_RANGE))
        self.samples = np.concatenate(parts, axis=1)
        end = _layout.REFERENCE_COLUMNS.stop
        self.columns = slice(end - self.samples.shape[1], end)
        self._target = ctrl.target_rows[arm, self.columns]  # the view a tick copies into
        self._velocity_target = ctrl.velocity_target[arm]

    def write(self, tick: int) -> bool:
        """Targets of this tick; False once the reference is over (the last pose is held)."""
        k = tick - self.start_tick
        if k > self.last:  # over: hold the last pose at rest
            self._velocity_target[:] = 0.0
            return False
        self._target[:] = self.samples[k]
        return True


class _Interpolation:
    """Minimum-jerk move of a joint vector (arm posture or finger targets)."""

    def __init__(self, start: np.ndarray, goal: np.ndarray, duration: float, start_tick: int, fingers: bool,
                 ctrl: ImpedanceController, arm: int) -> None:
        self.start, self.goal = start.copy(), np.asarray(goal, float).copy()
        self.ticks = max(int(round(duration / CONTROL_PERIOD)), 1)
        self.start_tick, self.fingers, self.arm = start_tick, fingers, arm
        self.ctrl = ctrl

    def write(self, tick: int) -> bool:
        ctrl, arm = self.ctrl, self.arm
        s = (tick - self.start_tick) / self.ticks
        phase, rate = minimum_jerk(s)
        value = self.start + (self.goal - self.start) * phase
        if self.fingers:
            ctrl.finger_target[arm] = value
        else:
            ctrl.joint_target[arm] = value
            ctrl.joint_velocity_target[arm] = (self.goal - self.start) * rate / (self.ticks * CONTROL_PERIOD)
        return s < 1.0


class Robot:
    """Commands (``submit``), trajectory sources, recorders and the controller, ticked by ``step``.

    ``plant``: where the controller's inputs come from and its outputs go
    (:mod:`dmpctl.sim.plant`). Nothing here resets the state by itself.
    """

    #: True for the simulator (a state to save and restore, objects, a scene to reset).
    simulated = False

    def __init__(self, plant: Plant, config: ControllerConfig | None = None, hold: bool = True) -> None:
        """``hold``: read the robot's state now and hold it (the simulator does so itself, once
        its physics is set up)."""
        self.plant = plant
        self.sides = plant.sides
        self.controller = ImpedanceController(plant, config)
        self.commands: queue.Queue[Command] = queue.Queue()
        self.events: list[SafetyEvent] = []
        self.tick = 0
        n_arms = len(self.sides)
        self._arm_source: list[_ReferencePlayer | _Interpolation | None] = [None] * n_arms
        self._finger_source: list[_Interpolation | None] = [None] * n_arms
        self._recorders: list[_Recorder | None] = [None] * n_arms
        # What a tick runs, in arm order (arm 0's source, its fingers', then arm 1's), rebuilt
        # whenever a source or recorder starts or ends (``_update_active``): the tick does not
        # look at idle slots.
        self._active_sources: tuple[_ReferencePlayer | _Interpolation, ...] = ()
        self._active_recorders: tuple[_Recorder, ...] = ()
        self.recordings: dict[str, ArmRecording] = {}
        if hold:
            plant.begin_tick()  # this tick's state into the plant's arrays (nothing is sent)
            self._initialise_targets()

    def side_index(self, side: str) -> int:
        try:
            return self.sides.index(side)
        except ValueError:
            raise ValueError(f"unknown arm {side!r}; expected one of {self.sides}") from None

    def _initialise_targets(self) -> None:
        """Every arm holds its current pose; fingers hold their current positions (the plant's
        arrays must hold the current state)."""
        ctrl = self.controller
        ctrl.refresh_dynamics()  # the state may be a new one: no stale Jacobians
        ctrl.measure()
        ctrl.finger_target[:] = ctrl.fingers
        for arm in range(len(self.sides)):
            ctrl.hold(arm)
            self._arm_source[arm] = None
            self._finger_source[arm] = None
        self._update_active()

    def _update_active(self) -> None:
        """The sources and recorders a tick runs (after any change of the slots)."""
        self._active_sources = tuple(source for pair in zip(self._arm_source, self._finger_source)
                                     for source in pair if source is not None)
        self._active_recorders = tuple(r for r in self._recorders if r is not None)

    # --- commands -------------------------------------------------------------------------------

    def submit(self, command: Command) -> None:
        """Queue a command; it takes effect at the next tick boundary."""
        self.commands.put(command)

    def _apply(self, command: Command) -> None:
        try:
            self._apply_command(command)
        finally:
            self._update_active()

    def _apply_command(self, command: Command) -> None:
        ctrl = self.controller
        # Only a Stop's side may be None (every arm); side_index refuses any other that names no arm.
        sides = self.sides if isinstance(command, Stop) and command.side is None else (cast(str, command.side),)
        arms = [self.side_index(s) for s in sides]
        arm = arms[0]
        if isinstance(command, Stop):
            for a in arms:
                self._stop_arm(a)
        elif isinstance(command, GravityCompensation):
            self._finish_recording(arm)
            self._arm_source[arm] = None
            ctrl.set_mode(arm, ArmMode.GRAVITY_COMPENSATION)
            if command.record:
                self._recorders[arm] = _Recorder(sides[0], arm, ctrl, command.result)
        elif isinstance(command, ExecuteReference):
            self._finish_recording(arm)
            ctrl.set_mode(arm, ArmMode.CARTESIAN)
            if command.gains is not None:
                ctrl.set_cartesian_gains(arm, command.gains)
            posture = ctrl.q[arm] if command.nullspace_posture is None else command.nullspace_posture
            ctrl.nullspace_posture[arm] = posture
            self._arm_source[arm] = _ReferencePlayer(command.reference, self.tick, ctrl, arm)
            if command.reference.fingers is not None:
                self._finger_source[arm] = None
            if command.record:
                self._recorders[arm] = _Recorder(sides[0], arm, ctrl, command.result, len(command.reference) + 1000)
        elif isinstance(command, GoToPosture):
            goal = np.asarray(command.arm, float)
            if goal.shape != (7,):
                raise ValueError(f"a posture needs 7 arm joint positions, got shape {goal.shape}")
            ctrl.set_mode(arm, ArmMode.JOINT)
            self._arm_source[arm] = _Interpolation(ctrl.q[arm], goal, command.duration, self.tick, False, ctrl, arm)
            if command.fingers is not None:
                self._set_fingers(arm, command.fingers, command.duration)
        elif isinstance(command, SetFingers):
            self._set_fingers(arm, command.fingers, command.duration)
        else:
            raise TypeError(f"unknown command {command!r}")

    def _set_fingers(self, arm: int, fingers: np.ndarray, duration: float) -> None:
        goal = np.asarray(fingers, float)
        if goal.shape != (15,):
            raise ValueError(f"a hand needs 15 finger joint positions, got shape {goal.shape}")
        # Targets may lie a little beyond the joint range: a closed hand then keeps squeezing
        # (the paper's goal offsets), the joint limit stops the finger itself.
        goal = np.clip(goal, *_FINGER_TARGET_RANGE)
        self._finger_source[arm] = _Interpolation(
            self.controller.finger_target[arm], goal, duration, self.tick, True, self.controller, arm)

    def _stop_arm(self, arm: int) -> None:
        self._arm_source[arm] = None
        self.controller.hold(arm)
        self._finish_recording(arm)
        self._update_active()

    def _finish_recording(self, arm: int) -> None:
        recorder = self._recorders[arm]
        if recorder is not None:
            self.recordings[recorder.side] = recorder.finish()
            self._recorders[arm] = None
            self._update_active()

    def _end_recordings(self) -> None:
        for arm in range(len(self._recorders)):
            self._finish_recording(arm)

    # --- the 1 kHz tick -------------------------------------------------------------------------

    def step(self) -> None:
        """One control period: commands, this tick's state, sources, controller, recorders, the
        command out (then whatever the plant's robot does after a tick: ``_after_tick``)."""
        ctrl = self.controller
        if self.commands.queue:  # unlocked peek; the get below takes the lock
            while True:
                try:
                    self._apply(self.commands.get_nowait())
                except queue.Empty:
                    break
        self.plant.begin_tick()
        ctrl.measure()
        tick = self.tick
        for source in self._active_sources:
            if not source.write(tick):
                self._source_over(source)
        events = ctrl.compute()
        if events:
            for event in events:
                arm = self.side_index(event.side)
                self._arm_source[arm] = None
                self._finger_source[arm] = None
                self._finish_recording(arm)
                self.events.append(event)
                log.warning("%s", event)
            self._update_active()
        if self._active_recorders:
            t = self.plant.time
            for recorder in self._active_recorders:
                recorder.append(t)
        self.plant.end_tick()
        self.tick = tick + 1
        self._after_tick()

    def _after_tick(self) -> None:
        """The simulator checks its physics, cuts, captures motion here."""

    def _source_over(self, source: _ReferencePlayer | _Interpolation) -> None:
        """A source wrote its last sample: clear its slot (a reference's recording ends with it)."""
        arm = source.arm
        if source.fingers:
            if self._finger_source[arm] is source:
                self._finger_source[arm] = None
        elif self._arm_source[arm] is source:
            self._arm_source[arm] = None
            if isinstance(source, _ReferencePlayer):
                self._finish_recording(arm)
        self._update_active()

    def run(self, seconds: float) -> None:
        """Step for a span of simulated time."""
        for _ in range(int(round(seconds / CONTROL_PERIOD))):
            self.step()

    def run_until_idle(self, side: str, timeout: float = 60.0) -> bool:
        """Step until the arm's reference or posture move is over; False on timeout."""
        arm = self.side_index(side)
        for _ in range(int(round(timeout / CONTROL_PERIOD))):
            if self._arm_source[arm] is None and self.commands.empty():
                return True
            self.step()
        return False

    # --- reading --------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        return self.plant.time

    def busy(self, side: str) -> bool:
        return self._arm_source[self.side_index(side)] is not None

    def mode(self, side: str) -> ArmMode:
        return self.controller.modes[self.side_index(side)]

    def tcp_pose(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """Measured TCP position (3,) and quaternion (4,) of the last tick."""
        arm = self.side_index(side)
        return self.controller.tcp_position[arm].copy(), self.controller.tcp_quaternion[arm].copy()

    def aimed_motion(self, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the next reference of an arm starts: the pose (3,), (4,) and velocity (6,) the
        controller is aiming the TCP at under Cartesian impedance (the last reference's end),
        else, in any other mode or after a safety stop, the measured ones.

        Why the aim and not the measured pose: under impedance the difference between the two is
        what the arm presses with (a palm held short of its target by the eggplant). A reference
        started at the measured pose would drop that press at its first tick; started at the aim,
        the press carries over, as the demonstrations' equilibrium paths do
        (:mod:`dmpctl.task.taught_forces`). A free arm's aim and pose agree to its tracking error.
        """
        ctrl, arm = self.controller, self.side_index(side)
        if ctrl.modes[arm] is ArmMode.CARTESIAN and not ctrl.stopped[arm]:
            return ctrl.position_target[arm].copy(), ctrl.quaternion_target[arm].copy(), ctrl.velocity_target[arm].copy()
        return ctrl.tcp_position[arm].copy(), ctrl.tcp_quaternion[arm].copy(), ctrl.tcp_velocity[arm].copy()

    def external_wrench(self, side: str) -> np.ndarray:
        """Contact wrench (6,) on the arm and hand at the TCP, world-aligned, from the constraint
        forces of the last step (what a wrist force/torque estimate would read)."""
        return self.controller.external_wrench[self.side_index(side)].copy()

