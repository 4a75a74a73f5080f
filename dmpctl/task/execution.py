"""Executing a task: both arms' step sequences on one simulation at 1 kHz (``dmpctl run``).

Each arm runs its own list of steps, each step ``repeat`` times in a row. Every execution is
planned when it starts, from the arm's *actual* state (TCP pose and velocity, fingers) and the
objects' *current* tracked poses (:func:`dmpctl.task.planning.plan_step`), so the
demonstrations need not chain and the goals follow the objects. A step with ``wait_for``
starts only once the named step of the other arm has finished all its repeats; meanwhile the
arm holds its last goal: the simulator keeps the last sample of the last reference as its
target, so a goal offset keeps pressing (the left hand holds the eggplant during the cut).

Every execution is recorded in the recording format of demonstrations (source ``executed``,
``docs/recording-format.md``), one file per execution, at
:func:`dmpctl.viz.figures.execution_path` (``<task dir>/<task name>/runs/latest/ARM-STEP[-k].npz``,
or under ``--out DIR``), together with ``run.json`` (what happened, the outcome). The files go
into a staging folder next to the run folder that replaces it only when the run is over: Ctrl-C
leaves the previous run's folder as it was and no half-written file.

A safety stop or a physics blow-up ends the run (no traceback): the result says which arm, when
and why, and the outcome reports the task as failed.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
import time as wallclock
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl import __version__
from dmpctl.errors import DmpctlError, OutputError
from dmpctl.fileio import _umask, atomic_write_text
from dmpctl.maths import quat_angle
from dmpctl.robot.contract import CONTROL_PERIOD, CONTROL_RATE_HZ, SIDES
from dmpctl.task.frames import WORLD, Pose, frame_pose
from dmpctl.task.learned import LearnedStep
from dmpctl.task.loading import TaskFile
from dmpctl.task.objects import simulated_poses, tool_in_hand, tracked_poses
from dmpctl.task.outcome import Outcome, check_now, evaluate_run
from dmpctl.task.paths import execution_file
from dmpctl.task.planning import ArmState, ExecutionSettings, PlannedMotion, continue_step, execution_duration, plan_step
from dmpctl.task.recording import Recording, save
from dmpctl.task.runlog import ExecutionLog, RunStop, repeated_until
from dmpctl.task.scheduler import PlannedExecution, StepScheduler, step_orders
from dmpctl.task.taught_forces import held_press

if TYPE_CHECKING:
    from dmpctl.sim import Simulation

#: Seconds both arms keep holding after the last step ends, so the final state has settled a little.
SETTLE_AFTER = 0.2
#: A step whose goal follows its object (``goal.follow``) checks the object every this many ticks
#: and is replanned when it moved by more than these (motion capture's noise stays below them).
FOLLOW_EVERY, FOLLOW_POSITION, FOLLOW_ANGLE = 10, 0.002, math.radians(1.0)
#: N: once the hand touches the followed object with more than this, its goal follows no more
#: (a grasp pushes the eggplant as the fingers close: following that push chased the hand's own
#: motion, 17 replannings in a grasp); a place step's hand touches what it carries, not the board.
FOLLOW_CONTACT = 1.0


# --------------------------------------------------------------------------------------------
# What happened


@dataclass
class RunResult:
    """What a run did: the executions in order, the executed recordings, why it stopped (if it
    did), timing, and the outcome (:mod:`dmpctl.task.outcome`)."""

    executions: list[ExecutionLog]
    recordings: list[Recording]
    stop: RunStop | None
    speed: float | None
    placements: dict[str, dict[str, float | None]]
    simulated_seconds: float
    wall_seconds: float
    start_time: float
    outcome: Outcome | None = None
    directory: Path | None = None
    profile: dict[str, float] = field(default_factory=dict)
    nudges: list[dict[str, Any]] = field(default_factory=list)  # the bumps (--nudge) and where they moved their objects
    #: per side that holds an object from the start: which, the shift asked (--shift-held) and
    #: where it sat in the hand when the run began (the TCP's frame)
    held: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def succeeded(self) -> bool:
        return self.stop is None and self.outcome is not None and self.outcome.succeeded

    def summary(self) -> dict[str, Any]:
        """``run.json``: JSON-ready facts of the run."""
        return {
            "format": "dmpctl-run",
            "version": 1,
            "created_by": f"dmpctl {__version__} run",
            "speed": self.speed,
            "placements": self.placements,
            "start_time": self.start_time,
            "simulated_seconds": self.simulated_seconds,
            "wall_seconds": self.wall_seconds,
            "stop": None if self.stop is None else {"arm": self.stop.arm, "time": self.stop.time, "reason": self.stop.reason},
            "executions": [
                {k: v for k, v in vars(e).items()} for e in self.executions
            ],
            "repeated_until": repeated_until(self.executions),
            "nudges": self.nudges,
            "held": self.held,
            "outcome": None if self.outcome is None else self.outcome.to_json(),
            "succeeded": self.succeeded,
            "profile": self.profile,
        }


# --------------------------------------------------------------------------------------------
# Recording an execution


class RunSamples:
    """Both arms and the tracked objects, sampled once a tick for the whole run: row k is what
    tick k measured (the state before its integration), like the teaching recorder. A tick
    copies the controller's measured rows (joints, fingers, TCP pose of both arms: one block of
    MuJoCo's sensor data), the finger targets and the objects' poses: four copies, no per-arm or
    per-execution Python. Each execution's recording is a slice (:class:`ExecutionRecorder`)."""

    # The sample buffers, (capacity, *row shape) each; _allocate sets (and grows) them.
    measured: np.ndarray
    targets: np.ndarray
    wrench: np.ndarray  # (capacity, arms, 6) the contact wrench each hand applied
    finger_force: np.ndarray  # (capacity, arms, 5)
    body_position: np.ndarray
    body_quaternion: np.ndarray

    def __init__(self, sim: Simulation, bodies: dict[str, int], capacity: int = 30_000) -> None:
        ctrl, d = sim.controller, sim.data
        self.sim = sim
        self.object_names = tuple(bodies)
        ids = np.array(list(bodies.values()), dtype=int)
        # The objects' bodies are few and declared together: copy the (contiguous) range of body
        # rows that holds them, a view of MuJoCo's arrays made once, and pick them out at the end.
        span = slice(int(ids.min()), int(ids.max()) + 1) if len(ids) else slice(0, 0)
        self._pick = ids - span.start
        self._xpos, self._xquat = d.xpos[span], d.xquat[span]
        from dmpctl.sim.controller import MEASURED_COLUMNS

        self.columns = {"q": MEASURED_COLUMNS["joint_position"],
                        **{name: MEASURED_COLUMNS[name] for name in ("fingers", "tcp_position", "tcp_quaternion")}}
        # Only the measured columns up to the last one kept (the speeds after it are not recorded).
        width = max(c.stop for c in self.columns.values())
        self._measured, self._targets = ctrl.measured_rows[:, :width], ctrl.finger_target
        from dmpctl.sim.contact_wrench import HandContactSensor

        self._contacts = HandContactSensor(sim.model, sim.index)  # what each hand presses with
        self._wrench, self._finger_force = self._contacts.wrench, self._contacts.finger_force
        self.n = 0
        self._allocate(capacity)

    def _allocate(self, capacity: int) -> None:
        shapes = {"measured": self._measured.shape, "targets": self._targets.shape,
                  "wrench": self._wrench.shape, "finger_force": self._finger_force.shape,
                  "body_position": self._xpos.shape, "body_quaternion": self._xquat.shape}
        old = getattr(self, "measured", None)
        for name, shape in shapes.items():
            array = np.empty((capacity, *shape))
            if old is not None:
                array[: self.n] = getattr(self, name)[: self.n]
            setattr(self, name, array)
        self.capacity = capacity

    def take(self) -> None:
        """Sample this tick (call right after ``sim.step()``)."""
        n = self.n
        if n == self.capacity:
            self._allocate(2 * self.capacity)
        self.measured[n] = self._measured
        self.targets[n] = self._targets
        self._contacts.measure(self.sim.data)
        self.wrench[n] = self._wrench
        self.finger_force[n] = self._finger_force
        self.body_position[n] = self._xpos
        self.body_quaternion[n] = self._xquat
        self.n = n + 1

    def objects(self, rows: slice) -> np.ndarray:
        """The tracked objects' poses (n, objects, 7) over ``rows``."""
        return np.concatenate((self.body_position[rows][:, self._pick], self.body_quaternion[rows][:, self._pick]), axis=2)

    def arm(self, name: str, rows: slice, arm: int) -> np.ndarray:
        """One measured quantity (``q``, ``fingers``, ``tcp_position``, ``tcp_quaternion``) of one arm, a copy."""
        return self.measured[rows, arm, self.columns[name]].copy()


class ExecutionRecorder:
    """One execution of one arm: rows ``first .. first + n_samples - 1`` of the run's samples;
    ``state_start`` / ``state_end`` are the MuJoCo states the first and the last row describe
    (taken by the run loop before those ticks)."""

    def __init__(self, samples: RunSamples, side: str, n_samples: int) -> None:
        self.samples, self.side = samples, side
        self.arm = samples.sim.index.side_index(side)
        self.first = samples.n
        self.n_samples = n_samples
        self.state_start: np.ndarray | None = samples.sim.get_state()
        self.state_end: np.ndarray | None = samples.sim.get_state() if n_samples == 1 else None
        self.time_start = samples.sim.time
        self.tick_start = samples.sim.tick

    @property
    def n(self) -> int:
        """Rows sampled so far."""
        return min(self.samples.n - self.first, self.n_samples)

    @property
    def last_tick(self) -> int:
        """The simulation tick of the last row (the one ``state_end`` is taken before)."""
        return self.tick_start + self.n_samples - 1

    @property
    def complete(self) -> bool:
        return self.n == self.n_samples

    def finish(self, task: str, step: str, extra: dict[str, Any]) -> Recording:
        import mujoco

        s, arm, rows = self.samples, self.arm, slice(self.first, self.first + self.n)
        n = self.n
        objects = s.objects(rows)
        return Recording(
            task=task, step=step, arm=self.side,
            t=np.arange(n) / CONTROL_RATE_HZ,
            arm_q=s.arm("q", rows, arm), hand_q=s.arm("fingers", rows, arm), hand_target=s.targets[rows, arm].copy(),
            hand_wrench=s.wrench[rows, arm].copy(), finger_force=s.finger_force[rows, arm].copy(),
            tcp_pos=s.arm("tcp_position", rows, arm), tcp_quat=s.arm("tcp_quaternion", rows, arm),
            objects=objects, object_names=s.object_names,
            rate_hz=CONTROL_RATE_HZ, source="executed", created_by=f"dmpctl {__version__} run",
            state_start=self.state_start, state_end=self.state_end,
            state_spec=int(mujoco.mjtState.mjSTATE_INTEGRATION), extra=extra,
        )


# --------------------------------------------------------------------------------------------
# One arm's sequence


@dataclass
class _Execution:
    """A running execution: what the scheduler started, its reference, recorder and log."""

    planned: PlannedExecution
    motion: PlannedMotion
    recorder: ExecutionRecorder
    log: ExecutionLog
    frame: Pose | None = None  # the goal frame's pose the motion is planned for (when its goal follows it)
    followed: list[dict[str, float]] = field(default_factory=list)  # each replanning: when, how far the frame had moved
    touched: float | None = None  # when the hand touched the followed object (its goal follows no more)


def arm_state(sim: Simulation, side: str) -> ArmState:
    """Where a step starts: where the controller aims the arm (:meth:`Robot.aimed_motion`: the
    last reference's end, the measured pose when there is none) and the hand's current finger
    *targets*, at rest.

    Why the targets and not the measured pose and joints: under impedance, what the arm presses
    with is the difference between the two. A palm pressing on the eggplant stays short of its
    target, a finger blocked by a grasped object short of its own, and that difference is the
    press and the squeeze (taught forces, :mod:`dmpctl.task.taught_forces`, or the goal offsets
    of section 5.4). Starting the next step at the measured pose and joints would drop both to
    zero at the step's start and let the object slip; starting at the targets carries the press
    and the grip over from one step to the next.
    """
    ctrl = sim.controller
    position, quaternion, velocity = sim.aimed_motion(side)
    return ArmState(
        position=position, quaternion=quaternion, fingers=ctrl.finger_target[sim.index.side_index(side)].copy(),
        velocity=velocity, finger_velocity=np.zeros(ctrl.finger_target.shape[1]),
    )


# --------------------------------------------------------------------------------------------
# The run


def run_directory(task_file: TaskFile, out: str | Path | None = None) -> Path:
    """Where a run's recordings go: ``--out DIR`` or the task's ``runs/latest``."""
    return Path(out) if out is not None else task_file.paths.run()


@contextlib.contextmanager
def staged_directory(target: Path, check: Callable[[Path], Any] | None = None):
    """A fresh folder next to ``target`` that replaces it when the block succeeds; on any
    exception (Ctrl-C included) it is removed and ``target`` stays as it was. ``check(target)``
    runs again just before the replacement (the folder may have changed while the run ran): it
    raises to keep ``target`` as it is."""
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise OutputError(f"{target}: exists and is not a directory (--out needs a directory)")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".staging", dir=target.parent))
        os.chmod(staging, 0o777 & ~_umask())  # mkdtemp makes 0700; the run folder follows the umask like every file
    except OSError as error:
        raise OutputError(f"{target}: cannot write the run folder: {error.strerror or error}") from None
    old: Path | None = None
    try:
        yield staging
        if check is not None:
            try:
                check(target)
            except OutputError as error:  # keep this run's files beside the folder, under a new name
                kept = Path(tempfile.mkdtemp(prefix=f"{target.name}-", dir=target.parent))
                kept.rmdir()
                staging.rename(kept)
                raise OutputError(f"{error} (this run's files are in {kept})") from None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
            old.rmdir()
            target.rename(old)
        staging.rename(target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        if old is not None and old.exists() and not target.exists():
            old.rename(target)  # interrupted between the two renames: put the previous run back
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def execute(
    task_file: TaskFile,
    learned: dict[tuple[str, str], LearnedStep],
    sim: Simulation,
    speed: float | None = None,
    directory: Path | None = None,
    progress: Callable[[ExecutionLog], None] | None = None,
    max_seconds: float = 600.0,
    on_tick: Callable[[Simulation], None] | None = None,
    on_step_start: Callable[[ExecutionLog, PlannedMotion, LearnedStep], None] | None = None,
) -> RunResult:
    """Run both arms' sequences on ``sim`` (already in the task's initial state, objects placed).

    ``speed`` replaces the task's speeds (``--speed``); ``directory`` receives each executed
    recording as soon as the execution ends (atomically); ``progress`` is called after each
    execution; ``on_tick(sim)`` after every tick (a Rerun logger, a video); ``on_step_start(log,
    motion, learned_step)`` when an execution has been planned, before its first tick. Stops at the first
    safety event or physics blow-up (see :class:`RunStop`), or after ``max_seconds`` of simulated time.
    """
    from dmpctl.sim import ExecuteReference, SimulationDiverged

    task = task_file.task
    missing = [f"{arm}.{s.name}" for arm in SIDES for s in task.steps(arm) if (arm, s.name) not in learned]
    if missing:
        raise DmpctlError(f"no learned primitives for {', '.join(missing)}: run dmpctl learn {task_file.path}")
    bodies = {name: sim.model.body(obj.body).id for name, obj in task.scene.objects.items()}
    # At most every execution of both arms one after the other: one buffer, never grown.
    ticks = sum(step.repeats * (round(execution_duration(learned[(side, step.name)],
                                                         ExecutionSettings.of_step(task, side, step.name, speed=speed)) * CONTROL_RATE_HZ) + 1)
                for side in SIDES for step in task.steps(side))
    samples = RunSamples(sim, bodies, capacity=min(ticks, int(round(max_seconds * CONTROL_RATE_HZ))) + int(round(SETTLE_AFTER * CONTROL_RATE_HZ)) + 1)
    scheduler = StepScheduler(step_orders(task))
    running: dict[str, _Execution | None] = dict.fromkeys(SIDES)
    executions: list[ExecutionLog] = []
    recordings: list[Recording] = []
    stop: RunStop | None = None
    events_seen = len(sim.events)
    begun = wallclock.perf_counter()
    start_time = sim.time
    timing = {"planning": 0.0, "saving": 0.0, "stepping": 0.0}
    deadline = sim.tick + int(round(max_seconds * CONTROL_RATE_HZ))

    def start_next(side: str) -> None:
        """Plan and submit the arm's next execution if the scheduler lets it start now."""
        planned = scheduler.start(side, sim.time)
        if planned is None:
            return
        t0 = wallclock.perf_counter()
        settings = ExecutionSettings.of_step(task, side, planned.step, speed=speed)
        step = learned[(side, planned.step)]
        poses = tracked_poses(task, sim)
        held = None if step.tool is None else tool_in_hand(sim, side, poses[step.tool])
        motion = plan_step(step, arm_state(sim, side), poses, settings, held=held)
        sim.submit(ExecuteReference(side, motion.reference()))
        timing["planning"] += wallclock.perf_counter() - t0
        recorder = ExecutionRecorder(samples, side, len(motion))
        frame = None
        step_spec = task.step(side, planned.step)
        if step_spec.goal.follow and step_spec.goal.frame != WORLD:
            frame = frame_pose(step_spec.goal.frame, tracked_poses(task, sim))
        log = ExecutionLog(
            arm=side, step=planned.step, repeat=planned.repeat, repeats=planned.repeats, start=sim.time,
            end=float("nan"), waited_from=planned.waited_from,
            goal_position=[float(v) for v in motion.goal.position],
            goal_quaternion=[float(v) for v in motion.goal.quaternion], repeats_until=step_spec.until is not None,
        )
        running[side] = _Execution(planned, motion, recorder, log, frame)
        if on_step_start is not None:
            on_step_start(log, motion, learned[(side, planned.step)])

    def finish(side: str, complete: bool) -> None:
        """The arm's execution ended: its recording, log and file; for a step repeated until a
        check holds, the check on the run so far decides whether it runs again."""
        current = running[side]
        running[side] = None
        assert current is not None  # called for a running execution only
        if current.recorder.n < 2:
            scheduler.finish(side, complete)
            return
        log, planned = current.log, current.planned
        recording = current.recorder.finish(task.name, planned.step, {
            "run": {"repeat": planned.repeat, "repeats": planned.repeats, "speed": speed,
                    "complete": complete, "waited_from": log.waited_from},
            "sim_time_start": current.recorder.time_start,
            "goal": {"position": log.goal_position, "quaternion": log.goal_quaternion,
                     "fingers": [float(v) for v in current.motion.goal_fingers]},
            "reference": {"duration": current.motion.duration, "n_samples": len(current.motion)},
            **({} if sim.cutting is None else {"cut_depth": float(sim.cutting.depth)}),  # after this execution
            **({"followed": current.followed} if current.followed else {}),
            **({"follow_ended": {"time": current.touched, "why": "the hand touches the goal's object"}} if current.touched is not None else {}),
        })
        log.end = current.recorder.time_start + (recording.n_samples - 1) / CONTROL_RATE_HZ
        step_spec = task.step(side, planned.step)
        log.replans = len(current.followed)
        if current.touched is not None:
            log.follow_ended = {"time": current.touched, "object": step_spec.goal.frame}
        if current.followed:
            log.largest_moves = {}
            if step_spec.goal.follow:
                log.largest_moves.update(object_mm=1e3 * max(f["moved"] for f in current.followed),
                                         object_deg=max(f["turned_deg"] for f in current.followed))
            if step_spec.tool is not None:
                log.largest_moves.update(tool_mm=1e3 * max(f["tool_slipped"] for f in current.followed),
                                         tool_deg=max(f["tool_turned_deg"] for f in current.followed))
        log.goal_error_mm = float(np.linalg.norm(recording.tcp_pos[-1] - current.motion.goal.position) * 1e3)
        log.goal_error_deg = float(np.degrees(quat_angle(recording.tcp_quat[-1], current.motion.goal.quaternion)))
        if recording.hand_wrench is not None:
            log.press_n = held_press(recording.hand_wrench, recording.rate_hz)
        if directory is not None and recording.state_end is not None:
            t0 = wallclock.perf_counter()
            path = execution_file(directory, side, planned.step, planned.repeat)
            save(recording, path, compress=False)  # stored: 15 MB a run instead of 7.7, 0.3-0.5 s less CPU than deflate level 1
            log.path = path.name
            timing["saving"] += wallclock.perf_counter() - t0
        executions.append(log)
        recordings.append(recording)
        until = step_spec.until
        satisfied = False
        if until is not None and complete:
            check = check_now(task_file, until, recordings, executions, sim)
            satisfied = check.passed
            log.until = {"check": until, "held": check.passed, "detail": check.detail, "figures": check.figures}
        scheduler.finish(side, complete, satisfied)
        if progress is not None:
            progress(log)

    def _touches(side: str, body: str) -> bool:
        """Whether the arm's hand touches ``body`` (a grasp's goal must not follow the hand's own push)."""
        return float(np.linalg.norm(sim.contact_force([f"{side}_hand"], [body]))) > FOLLOW_CONTACT

    def follow(side: str) -> None:
        """Replan the rest of a running execution whose goal follows an object that has moved, or
        whose tool has moved in the hand (:func:`dmpctl.task.planning.continue_step`): from the
        sample the next tick plays."""
        current = running[side]
        if current is None or (current.frame is None and current.motion.held is None):
            return
        step_spec = task.step(side, current.planned.step)
        poses = tracked_poses(task, sim)
        moved = turned = slipped = twisted = 0.0
        now, held = current.frame, None
        if current.frame is not None and _touches(side, task.scene.objects[step_spec.goal.frame].body):
            current.frame, now, current.touched = None, None, sim.time  # from here on the hand moves the object itself
        if current.frame is not None:
            now = frame_pose(step_spec.goal.frame, poses)
            moved = float(np.linalg.norm(now.position - current.frame.position))
            turned = float(quat_angle(now.quaternion, current.frame.quaternion))
        if current.motion.held is not None:
            assert step_spec.tool is not None  # a motion holds a tool's pose for a tool step only
            held = tool_in_hand(sim, side, poses[step_spec.tool])
            slipped = float(np.linalg.norm(held.position - current.motion.held.position))
            twisted = float(quat_angle(held.quaternion, current.motion.held.quaternion))
        k = sim.tick - current.recorder.tick_start
        if (max(moved, slipped) < FOLLOW_POSITION and max(turned, twisted) < FOLLOW_ANGLE) or not 0 < k < len(current.motion) - 1:
            return
        t0 = wallclock.perf_counter()
        settings = ExecutionSettings.of_step(task, side, current.planned.step, speed=speed)
        motion = continue_step(learned[(side, current.planned.step)], current.motion, k, poses, settings, held=held)
        sim.submit(ExecuteReference(side, motion.reference(k)))
        timing["planning"] += wallclock.perf_counter() - t0
        entry = {"time": sim.time, "moved": moved, "turned_deg": math.degrees(turned)}
        if held is not None:
            entry.update(tool_slipped=slipped, tool_turned_deg=math.degrees(twisted))
        current.followed.append(entry)
        current.motion, current.frame = motion, now
        current.log.goal_position = [float(v) for v in motion.goal.position]
        current.log.goal_quaternion = [float(v) for v in motion.goal.quaternion]

    def interrupt(state_end: np.ndarray | None) -> None:
        """End every running execution where the run stops; keep what each did so far."""
        for side in SIDES:
            current = running[side]
            if current is not None:
                current.recorder.state_end = state_end
                finish(side, complete=False)

    # The loop works at boundaries only (an execution's last tick, the settling's end, the
    # deadline): in between, a tick is the physics step and one sample of both arms, nothing else.
    step, take, events = sim.step, samples.take, sim.events
    settle_end: int | None = None
    t_loop = wallclock.perf_counter()
    while True:
        for side in SIDES:
            start_next(side)
        if scheduler.done:
            if settle_end is None:
                settle_end = sim.tick + int(round(SETTLE_AFTER * CONTROL_RATE_HZ))
            if sim.tick >= settle_end:
                break
        if sim.tick >= deadline:
            stop = RunStop(None, sim.time, f"the task did not finish within {max_seconds:g} s (an arm waits forever?)", "deadline")
            interrupt(sim.get_state())
            break
        currents = [c for c in running.values() if c is not None]
        following = any(c.frame is not None or c.motion.held is not None for c in currents)
        boundary = min([c.recorder.last_tick for c in currents] + [deadline if settle_end is None else settle_end]
                       + ([sim.tick + FOLLOW_EVERY - 1] if following else []))  # the boundary tick itself is stepped too
        try:
            for _ in range(boundary - sim.tick):  # the ticks before the boundary
                step()
                take()
                if on_tick is not None:
                    on_tick(sim)
                if len(events) > events_seen:
                    break
            if len(sim.events) == events_seen and currents and sim.tick == boundary:
                for current in currents:  # the last tick of these: the state it starts from ends their recordings
                    if current.recorder.last_tick == boundary:
                        current.recorder.state_end = sim.get_state()
                step()
                take()
                if on_tick is not None:
                    on_tick(sim)
        except SimulationDiverged as error:
            stop = RunStop(None, sim.time, str(error), "diverged")
            interrupt(None)  # nothing valid to continue from
            break
        if len(sim.events) > events_seen:
            event = sim.events[events_seen]
            stop = RunStop(event.side, event.time, event.reason, "safety")
            interrupt(sim.get_state())
            break
        for side in SIDES:
            execution = running[side]
            if execution is not None and execution.recorder.complete:
                finish(side, complete=True)
            elif execution is not None and (execution.frame is not None or execution.motion.held is not None):
                follow(side)
    wall = wallclock.perf_counter() - begun
    timing["stepping"] = wallclock.perf_counter() - t_loop - timing["saving"] - timing["planning"]
    return RunResult(
        executions=executions, recordings=recordings, stop=stop, speed=speed, placements={},
        simulated_seconds=sim.time - start_time, wall_seconds=wall, start_time=start_time,
        directory=directory, profile=timing,
    )


# --------------------------------------------------------------------------------------------
# The whole command


def parse_shift_held(text: str) -> tuple[str, tuple[float, float, float, float]]:
    """``SIDE=DX,DY,DZ[,ANGLEdeg]`` (metres in the hand's frame, degrees about the held object's
    long axis) as ``(side, (dx, dy, dz, radians))``."""
    shape = "--shift-held SIDE=DX,DY,DZ[,ANGLEdeg] (metres in the hand's frame, degrees), e.g. right=0.01,0,0,10deg"
    side, _, rest = text.partition("=")
    if side not in SIDES:
        raise DmpctlError(f"--shift-held {text!r}: the side is left or right ({shape})")
    parts = [part.strip() for part in rest.split(",")]
    try:
        if len(parts) not in (3, 4):
            raise ValueError
        dx, dy, dz = (float(v) for v in parts[:3])
        angle = float(parts[3].removesuffix("deg")) if len(parts) == 4 else 0.0
    except ValueError:
        raise DmpctlError(f"--shift-held {text!r}: expected {shape}") from None
    if not all(math.isfinite(v) for v in (dx, dy, dz, angle)) or math.sqrt(dx * dx + dy * dy + dz * dz) > 0.03 or abs(angle) > 30:
        raise DmpctlError(f"--shift-held {text!r}: at most 3 cm and 30 degrees (further, the hand does not hold it)")
    return side, (dx, dy, dz, math.radians(angle))


def held_at_start(task_file: TaskFile, sim: Simulation, shifts: dict[str, tuple[float, float, float, float]]) -> dict[str, dict[str, Any]]:
    """What each hand holds from the start, the shift asked for it and where it sits in the hand
    now (the fingers put it where they can hold it: not necessarily where it was asked)."""
    poses = tracked_poses(task_file.task, sim)
    out = {}
    for side in SIDES:
        name = getattr(task_file.task.initial_posture, side).holding
        if name is None:
            continue
        in_hand = tool_in_hand(sim, side, poses[name])
        shift = shifts.get(side)
        out[side] = {"object": name,
                     "shift": None if shift is None else {"position": list(shift[:3]), "angle_deg": math.degrees(shift[3])},
                     "in_hand": {"position": [float(v) for v in in_hand.position], "quaternion": [float(v) for v in in_hand.quaternion]}}
    return out


def parse_nudge(text: str, task_file: TaskFile) -> Any:
    """``OBJ=DX,DY[,YAWdeg]@T`` (m, m, degrees, simulated s) as a :class:`dmpctl.sim.push.Push`."""
    from dmpctl.sim.push import Push

    objects = task_file.task.scene.objects
    shape = "--nudge OBJ=DX,DY[,YAWdeg]@T (metres, degrees, simulated seconds), e.g. board=0.03,0@13"
    name, equals, rest = text.partition("=")
    move, _, when = rest.partition("@")
    if not equals:
        raise DmpctlError(f"--nudge {text!r}: expected {shape}")
    if name not in objects:
        raise DmpctlError(f"--nudge {text!r}: no object {name!r} (known: {', '.join(objects)})")
    parts = [part.strip() for part in move.split(",")]
    try:
        if len(parts) not in (2, 3) or not when:
            raise ValueError
        dx, dy = float(parts[0]), float(parts[1])
        yaw = float(parts[2].removesuffix("deg")) if len(parts) == 3 else 0.0
        start = float(when)
    except ValueError:
        raise DmpctlError(f"--nudge {text!r}: expected {shape}") from None
    if not all(math.isfinite(v) for v in (dx, dy, yaw, start)) or start < 0 or math.hypot(dx, dy) > 0.2 or abs(yaw) > 90:
        raise DmpctlError(f"--nudge {text!r}: a bump moves an object by at most 20 cm and 90 degrees, from T >= 0")
    return Push(objects[name].body, np.array([dx, dy]), math.radians(yaw), start)


def run_task(
    task_file: TaskFile,
    speed: float | None = None,
    place: list[str] | tuple[str, ...] = (),
    randomize_seed: int | None = None,
    out: str | Path | None = None,
    progress: Callable[[ExecutionLog], None] | None = None,
    notify: Callable[[str], None] | None = None,
    learned: dict[tuple[str, str], LearnedStep] | None = None,
    on_start: Callable[[Simulation], None] | None = None,
    on_tick: Callable[[Simulation], None] | None = None,
    on_step_start: Callable[[ExecutionLog, PlannedMotion, LearnedStep], None] | None = None,
    nudge: list[str] | tuple[str, ...] = (),
    shift_held: list[str] | tuple[str, ...] = (),
) -> RunResult:
    """``dmpctl run``: learn what is stale, build the initial state, place the objects (refused
    before anything moves when unreachable or overlapping), execute, judge the outcome, and
    publish the executed recordings and ``run.json`` in the run directory.

    ``nudge``: ``OBJ=DX,DY[,YAWdeg]@T`` each, a person bumping the object by that much at
    simulated time T s (:class:`dmpctl.sim.push.Push`: a push through forces).
    ``shift_held``: ``SIDE=DX,DY,DZ[,ANGLEdeg]`` each, the object that hand holds from the start
    held that much elsewhere in it (metres in the hand's frame, degrees about the object's long axis).

    ``on_start(sim)`` is called once the objects are placed, just before the arms move, and
    ``on_tick(sim)`` after every tick, ``on_step_start`` as in :func:`execute` (hooks for
    pictures, videos and Rerun logging)."""
    from dmpctl.task import placement
    from dmpctl.task.footprints import footprints
    from dmpctl.task.initial_state import initial_simulation
    from dmpctl.task.staleness import learning_note, load_learned

    say = notify or (lambda message: None)
    if speed is not None and not (0.05 < speed <= 5.0):
        raise DmpctlError(f"--speed {speed:g}: expected a factor in (0.05, 5] (2: twice as fast as taught)")
    task_file.scene_model  # noqa: B018 (the scene compiles and has every name the task uses: checked before anything moves)
    target = check_run_output(task_file, run_directory(task_file, out))
    placements = placement.parse_placements(place, task_file.task)
    pushes = [parse_nudge(text, task_file) for text in nudge]
    shifts = dict(parse_shift_held(text) for text in shift_held)
    for side in shifts:
        if getattr(task_file.task.initial_posture, side).holding is None:
            raise DmpctlError(f"--shift-held {side}=...: the {side} hand holds nothing at the start of {task_file.task.name}")
    if learned is None:
        learned, reasons = load_learned(task_file)
        for reason in reasons:
            say(learning_note(reason))
    sim, _ = initial_simulation(task_file, shift_held=shifts)
    if randomize_seed is not None:
        placements = placement.random_placements(
            task_file.task, randomize_seed, fixed=placements,
            footprints=footprints(task_file.task, sim), scene_poses=simulated_poses(task_file.task, sim))
    for p in placements.values():
        say(f"placing {p}")
    placement.prepare(task_file, learned, sim, placements, speed)
    for push, text in zip(pushes, nudge):
        if push.start < sim.time - 0.5 * CONTROL_PERIOD:  # the start is 5 s to rounding
            raise DmpctlError(f"--nudge {text!r}: the run starts at {sim.time:.1f} s of simulated time (the hands take hold of what "
                              f"they hold first): bump at T >= {sim.time:.1f}, or put the object elsewhere with --place")
    held = held_at_start(task_file, sim, shifts)
    if on_start is not None:
        on_start(sim)
    if pushes:
        hook = on_tick

        def on_tick(s: Simulation) -> None:
            for push in pushes:
                push.apply(s)
            if hook is not None:
                hook(s)
    failure: DmpctlError | None = None
    with staged_directory(target, check=lambda folder: check_run_output(task_file, folder)) as staging:
        result = execute(task_file, learned, sim, speed=speed, directory=staging, progress=progress, on_tick=on_tick,
                         on_step_start=on_step_start)
        result.placements = {name: p.to_json() for name, p in placements.items()}
        result.held = held
        for push in pushes:
            if push.began is None:
                say(f"note: the nudge of {push.body} at {push.start:g} s did not happen: the run ended at {sim.time:.1f} s")
        result.nudges = [{"body": push.body, "shift": [float(v) for v in push.shift], "yaw_deg": math.degrees(push.yaw),
                          "time": push.start, "began": push.began, "moved": None if push.moved is None else
                          {"x": push.moved[0], "y": push.moved[1], "yaw_deg": math.degrees(push.moved[2])}} for push in pushes]
        try:
            result.outcome = evaluate_run(task_file, result.recordings, result.executions, result.stop, sim)
        except DmpctlError as error:  # keep what was executed, for plot and debugging, marked failed
            failure = error
        summary = result.summary()
        if failure is not None:
            summary["error"] = str(failure)
        atomic_write_text(staging / "run.json", json.dumps(_finite(summary), indent=1, default=_json_default, allow_nan=False))
    result.directory = target
    if failure is not None:
        raise DmpctlError(f"{failure} (the executed recordings are kept in {target})")
    return result


def check_run_output(task_file: TaskFile, target: str | Path) -> Path:
    """Refuse a run folder that would replace what dmpctl did not write
    (:func:`dmpctl.task.outputs.check_run_folder`), or the task's own files."""
    from dmpctl.task.outputs import check_run_folder

    holds = [(task_file.path.parent, "the folder holding the task file"), (task_file.directory, "the task's data folder")]
    keep_out = [(task_file.paths.recordings, "the task's recordings"),
                (task_file.paths.primitives, "the task's primitives")]
    return check_run_folder(target, holds=holds, keep_out=keep_out)


def _finite(value: Any) -> Any:
    """NaN (an unknown goal error of an interrupted execution) as null: strict JSON."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
