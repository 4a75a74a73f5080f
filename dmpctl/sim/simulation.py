"""The simulated robot: MuJoCo physics and the impedance controller stepped together at 1 kHz.

One tick: take the queued commands, ``mj_step1`` (kinematics, mass matrix, bias forces), advance
each arm's trajectory source, compute torques and safety, record, ``mj_step2`` (constraints and
integration), update the cut (when the scene has a cutting model), sample motion capture.
Nothing here resets the state by itself.

A scene is the Darias plus whatever its author puts in it: nothing here needs an object of the
shipped scene. Features of a task's physics are turned on by naming their parts: a cutting model
(``cutting=CuttingSpec(...)``), objects held from the start (:mod:`dmpctl.sim.held_start`).

    sim = Simulation.load()
    sim.submit(ExecuteReference("left", reference, record=True, result=future))
    sim.run(reference.duration + 0.5)
    recording = future.result()
"""

from __future__ import annotations

import logging
import math
import queue
from collections.abc import Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import cast

import mujoco
import numpy as np

from dmpctl.robot import darias
from dmpctl.robot.darias import FINGER_TARGET_MARGIN
from dmpctl.robot.index import RobotIndex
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
from dmpctl.sim.cutting import CuttingModel, CuttingSpec
from dmpctl.sim.safety import SafetyEvent, SimulationDiverged
from dmpctl.sim.tracking import MotionCapture, MotionCaptureSettings

log = logging.getLogger("dmpctl.sim")

SCENE_PATH = Path(__file__).resolve().parents[2] / "robots" / "darias" / "scene.xml"
#: Finger targets may lie a little beyond the joint range (the servos' ctrlrange): a closed hand
#: then keeps squeezing (the paper's goal offsets), the joint limit stops the finger itself.
_FINGER_TARGET_RANGE = (darias.hand_lower() - FINGER_TARGET_MARGIN, darias.hand_upper() + FINGER_TARGET_MARGIN)


def free_bodies(model: mujoco.MjModel) -> tuple[str, ...]:
    """The named bodies whose first joint is free (the loose objects of a scene), in model order."""
    free = mujoco.mjtJoint.mjJNT_FREE
    return tuple(model.body(b).name for b in range(1, model.nbody)
                 if model.body_jntnum[b] and model.jnt_type[model.body_jntadr[b]] == free and model.body(b).name)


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


class Simulation:
    """Physics + controller at 1 kHz, driven by command messages (``submit``).

    ``cutting``: the scene's cuttable object and tool (``sim.cutting`` is then its
    :class:`~dmpctl.sim.cutting.CuttingModel`, else None and nothing of a cut is required).
    ``tracked``: the bodies motion capture follows (``sim.mocap``); default: every body of the
    scene with a free joint.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, config: ControllerConfig | None = None,
                 cutting: CuttingSpec | None = None, mocap: MotionCaptureSettings | None = None,
                 tracked: Sequence[str] | None = None) -> None:
        if not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET:
            raise ValueError("the scene must disable autoreset (<flag autoreset=\"disable\"/>)")
        if abs(model.opt.timestep - CONTROL_PERIOD) > 1e-12:
            raise ValueError(f"the scene's timestep must be {CONTROL_PERIOD} s (1 kHz control)")
        self.model, self.data = model, data
        self.index = RobotIndex.from_model(model)
        self.controller = ImpedanceController(model, data, self.index, config)
        self.cutting = None if cutting is None else CuttingModel(model, data, cutting)
        self.mocap = MotionCapture(model, data, bodies=free_bodies(model) if tracked is None else tuple(tracked),
                                   settings=mocap)
        self.commands: queue.Queue[Command] = queue.Queue()
        self.events: list[SafetyEvent] = []
        self.tick = 0
        self._arm_source: list[_ReferencePlayer | _Interpolation | None] = [None, None]
        self._finger_source: list[_Interpolation | None] = [None, None]
        self._recorders: list[_Recorder | None] = [None, None]
        # What a tick runs, in arm order (arm 0's source, its fingers', then arm 1's), rebuilt
        # whenever a source or recorder starts or ends (``_update_active``): the tick does not
        # look at idle slots.
        self._active_sources: tuple[_ReferencePlayer | _Interpolation, ...] = ()
        self._active_recorders: tuple[_Recorder, ...] = ()
        self.recordings: dict[str, ArmRecording] = {}
        self._qvel = data.qvel
        self._ones_nv = np.ones(model.nv)
        self._initialise_targets()

    @classmethod
    def load(cls, scene: str | Path = SCENE_PATH, keyframe: str | None = "home", **kwargs) -> Simulation:
        """Load the scene (default ``robots/darias/scene.xml``), start from a keyframe; ``kwargs``
        as the constructor's (``config``, ``cutting``, ``mocap``, ``tracked``)."""
        model = mujoco.MjModel.from_xml_path(str(scene))
        data = mujoco.MjData(model)
        if keyframe is not None:
            mujoco.mj_resetDataKeyframe(model, data, model.key(keyframe).id)
        mujoco.mj_forward(model, data)
        return cls(model, data, **kwargs)

    # --- state ----------------------------------------------------------------------------------

    def _initialise_targets(self) -> None:
        """Every arm holds its current pose; fingers hold their current positions."""
        mujoco.mj_forward(self.model, self.data)
        ctrl = self.controller
        ctrl.refresh_dynamics()  # the state may be a new one: no stale Jacobians
        ctrl.measure()
        ctrl.finger_target[:] = ctrl.fingers
        for arm in range(len(self.index.sides)):
            ctrl.hold(arm)
            self._arm_source[arm] = None
            self._finger_source[arm] = None
        self._update_active()
        self.tick = int(round(self.data.time / CONTROL_PERIOD))

    def _update_active(self) -> None:
        """The sources and recorders a tick runs (after any change of the slots)."""
        self._active_sources = tuple(source for pair in zip(self._arm_source, self._finger_source)
                                     for source in pair if source is not None)
        self._active_recorders = tuple(r for r in self._recorders if r is not None)

    def get_state(self) -> np.ndarray:
        """The full integration state (incl. userdata, where a cut keeps its depth, and eq_active)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def set_state(self, state: np.ndarray, finger_targets: np.ndarray | None = None) -> None:
        """Restore a state from ``get_state``; the arms then hold where they are.

        The finger targets are controller state, not physics: pass the saved ones
        (``controller.finger_target``) to keep a grasp squeezing; by default the fingers hold
        their current positions (which lets a squeezing grasp relax).
        """
        mujoco.mj_setState(self.model, self.data, np.asarray(state, float), mujoco.mjtState.mjSTATE_INTEGRATION)
        self.mocap.reset()
        self._end_recordings()
        self._initialise_targets()  # runs mj_forward
        if self.cutting is not None:
            self.cutting.sync()
        if finger_targets is not None:
            self.controller.finger_target[:] = finger_targets

    def reset_robot_home(self) -> None:
        """Robot joints to the ``home`` keyframe, objects and the cut untouched."""
        key = self.model.key("home").id
        ix = self.index
        qpos = np.concatenate([ix.arm_qpos.ravel(), ix.hand_qpos.ravel()])
        self.data.qpos[qpos] = self.model.key_qpos[key][qpos]
        self.data.qvel[np.concatenate([ix.arm_dof.ravel(), ix.hand_dof.ravel()])] = 0.0
        self._end_recordings()
        self._initialise_targets()

    def welded_bodies(self, body: str) -> list[int]:
        """The body and every body welded to it (an active weld equality): they move together."""
        m, d = self.model, self.data
        group = {m.body(body).id}
        changed = True
        while changed:
            changed = False
            for e in range(m.neq):
                if m.eq_type[e] != mujoco.mjtEq.mjEQ_WELD or not d.eq_active[e] or m.eq_objtype[e] != mujoco.mjtObj.mjOBJ_BODY:
                    continue
                a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
                if (a in group) != (b in group):
                    group |= {a, b}
                    changed = True
        return sorted(group)

    def place_body(self, body: str, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Put a free body at a pose (world frame, wxyz) at rest, the bodies welded to it moved
        rigidly with it; motion capture starts again from the new state."""
        from dmpctl.maths.rotations import matrix_from_quat, quat_multiply, quat_normalize

        m, d = self.model, self.data
        try:
            b = m.body(body).id
        except KeyError:
            raise ValueError(f"no body {body!r} in the scene") from None
        new_quaternion = quat_normalize(quaternion)
        old_position, old_quaternion = d.xpos[b].copy(), d.xquat[b].copy()
        rotation = matrix_from_quat(new_quaternion) @ matrix_from_quat(old_quaternion).T
        turn = quat_normalize(quat_multiply(new_quaternion, np.array([1.0, -1, -1, -1]) * old_quaternion))
        for g in self.welded_bodies(body):
            joint = m.body_jntadr[g]
            if m.body_jntnum[g] != 1 or m.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
                raise ValueError(f"body {m.body(g).name!r} has no free joint: it cannot be placed")
            q, v = m.jnt_qposadr[joint], m.jnt_dofadr[joint]
            d.qpos[q:q + 3] = np.asarray(position, float) + rotation @ (d.qpos[q:q + 3] - old_position)
            d.qpos[q + 3:q + 7] = quat_normalize(quat_multiply(turn, d.qpos[q + 3:q + 7]))
            d.qvel[v:v + 6] = 0.0
        mujoco.mj_forward(m, d)
        self.mocap.reset()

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
        sides = self.index.sides if isinstance(command, Stop) and command.side is None else (cast(str, command.side),)
        arms = [self.index.side_index(s) for s in sides]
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
        """One control period: commands, physics, controller, cut (if any), motion capture."""
        m, d, ctrl = self.model, self.data, self.controller
        if self.commands.queue:  # unlocked peek; the get below takes the lock
            while True:
                try:
                    self._apply(self.commands.get_nowait())
                except queue.Empty:
                    break
        mujoco.mj_step1(m, d)
        ctrl.measure()
        tick = self.tick
        for source in self._active_sources:
            if not source.write(tick):
                self._source_over(source)
        events = ctrl.compute()
        if events:
            for event in events:
                arm = self.index.side_index(event.side)
                self._arm_source[arm] = None
                self._finger_source[arm] = None
                self._finish_recording(arm)
                self.events.append(event)
                log.warning("%s", event)
            self._update_active()
        if self._active_recorders:
            t = d.time
            for recorder in self._active_recorders:
                recorder.append(t)
        mujoco.mj_step2(m, d)
        self.tick = tick + 1
        # A NaN anywhere reaches the velocities within a step (a dot product: no Python wrapper).
        if not math.isfinite(np.dot(self._qvel, self._ones_nv)):
            for arm in (0, 1):
                self._arm_source[arm] = None
            self._update_active()
            self._end_recordings()
            raise SimulationDiverged(
                f"the physics diverged at t = {d.time:.3f} s (NaN/inf in qpos or qvel); "
                "the state is left as it is, nothing was reset")
        cutting = self.cutting
        if cutting is not None:
            cutting.update()
        mocap = self.mocap
        if d.time + 1e-9 >= mocap.next_capture:  # (what capture() checks first, without the call)
            mocap.capture()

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
        arm = self.index.side_index(side)
        for _ in range(int(round(timeout / CONTROL_PERIOD))):
            if self._arm_source[arm] is None and self.commands.empty():
                return True
            self.step()
        return False

    # --- reading --------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        return float(self.data.time)

    def busy(self, side: str) -> bool:
        return self._arm_source[self.index.side_index(side)] is not None

    def mode(self, side: str) -> ArmMode:
        return self.controller.modes[self.index.side_index(side)]

    def tcp_pose(self, side: str) -> tuple[np.ndarray, np.ndarray]:
        """Measured TCP position (3,) and quaternion (4,) of the last tick."""
        arm = self.index.side_index(side)
        return self.controller.tcp_position[arm].copy(), self.controller.tcp_quaternion[arm].copy()

    def external_wrench(self, side: str) -> np.ndarray:
        """Contact wrench (6,) on the arm and hand at the TCP, world-aligned, from the constraint
        forces of the last step (what a wrist force/torque estimate would read)."""
        return self.controller.external_wrench[self.index.side_index(side)].copy()

    def contact_force(self, bodies_a: str | list[str], bodies_b: str | list[str] | None = None,
                      data: mujoco.MjData | None = None) -> np.ndarray:
        """Net contact force (3,), world frame, that bodies ``b`` (default: anything) exert on
        bodies ``a``; names are bodies, each taken with its whole subtree. ``data``: read these
        contacts instead of the simulation's own (e.g. a copy of its state, all islands awake)."""
        m, d = self.model, self.data if data is None else data
        set_a = self._subtree_bodies(bodies_a)
        set_b = None if bodies_b is None else self._subtree_bodies(bodies_b)
        total = np.zeros(3)
        wrench = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.efc_address < 0:
                continue
            b1, b2 = m.geom_bodyid[c.geom[0]], m.geom_bodyid[c.geom[1]]
            if b1 in set_a and (set_b is None or b2 in set_b) and b2 not in set_a:
                sign = -1.0  # contact force acts on geom2 along +normal; on geom1 it is opposite
            elif b2 in set_a and (set_b is None or b1 in set_b) and b1 not in set_a:
                sign = 1.0
            else:
                continue
            mujoco.mj_contactForce(m, d, i, wrench)
            total += sign * (c.frame.reshape(3, 3).T @ wrench[:3])
        return total

    def _subtree_bodies(self, names: str | list[str]) -> set[int]:
        names = [names] if isinstance(names, str) else names
        roots = {self.model.body(n).id for n in names}
        out = set()
        for b in range(self.model.nbody):
            a = b
            while True:
                if a in roots:
                    out.add(b)
                    break
                if a == 0:
                    break
                a = self.model.body_parentid[a]
        return out
