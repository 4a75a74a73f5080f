"""Kinesthetic teaching of a task's steps in the simulator: ``dmpctl record``.

One demonstration is one step of one arm (paper, section 5.3): the arm is put in gravity
compensation, a teacher moves it (the scripted :class:`~dmpctl.sim.teacher.VirtualTeacher`
through forces along the step's ``teach.waypoints``, or a person in the MuJoCo viewer), and
time, arm and finger joints, the TCP pose and the tracked objects' poses are recorded at 1 kHz
together with the full MuJoCo state at the first and the last sample.

Where a demonstration starts (the chaining rule)
    Teaching follows one global order, :func:`teaching_order`: the arms' step lists merged so
    that every ``wait_for`` is respected, the arm that taught last going on while it can (the
    paper teaches grasp and place, then the knife and the cut, then release and the final
    postures; here the knife leaves the cut before the left hand lets go).
    Each step starts from the ``state_end`` of the step taught just before it in that order; the
    first from the task's initial posture. So the scene chains across arms (the cut is taught
    with the eggplant lying where the left hand placed it) and every arm starts where its own
    previous step ended, because an arm that does not teach holds its pose (Cartesian impedance
    at its pose at the start of the step, its fingers at their last targets, so a grasp keeps
    squeezing). Re-recording a step makes the recordings after it in the order stale (they
    started from the old end state): ``record`` says so.

Waypoints relative to an object are placed from the object's tracked pose (motion capture) at
the start of the step, in its gravity-aligned frame: origin at the object's frame, z up, x along
the object's x projected on the table (an eggplant that rolled about its long axis does not tilt
the waypoints). Their orientations turn with the frame when the step's goal does
(``goal.rotate_with_frame``).
"""

from __future__ import annotations

import time as wallclock
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl import __version__
from dmpctl.errors import DmpctlError
from dmpctl.maths.rotations import matrix_from_quat, quat_multiply
from dmpctl.robot.contract import SIDES
from dmpctl.task.frames import gravity_aligned
from dmpctl.task.initial_state import initial_simulation, load_simulation
from dmpctl.task.loading import TaskFile
from dmpctl.task.objects import tracked_poses
from dmpctl.task.recorder import StepRecorder
from dmpctl.task.recording import Recording, load, save
from dmpctl.task.scheduler import completion_order, step_orders
from dmpctl.task.schema import TEACH_DURATION_RANGE, WORLD, Step, Task
from dmpctl.task.viewer_teacher import require_display, teach_in_viewer

if TYPE_CHECKING:  # MuJoCo is imported by the functions that simulate
    from dmpctl.sim import Simulation
    from dmpctl.sim.teacher import TeachWaypoint



# --------------------------------------------------------------------------------------------
# Order and chaining (no simulator needed)


def teaching_order(task: Task) -> list[tuple[str, str]]:
    """Every (arm, step) once, each after its arm's previous step and after the steps it waits
    for (:func:`dmpctl.task.scheduler.completion_order`)."""
    return completion_order(step_orders(task))


def predecessor(task: Task, side: str, step: str) -> tuple[str, str] | None:
    """The step whose end state this one is taught from (None: the task's initial posture)."""
    order = teaching_order(task)
    k = order.index((side, step))
    return order[k - 1] if k else None


def successors(task: Task, side: str, step: str) -> list[tuple[str, str]]:
    """The steps taught after this one (their recordings depend on its end state)."""
    order = teaching_order(task)
    return order[order.index((side, step)) + 1 :]


# --------------------------------------------------------------------------------------------
# The scene at the start of a step


@dataclass
class StartState:
    """Where a demonstration starts: a MuJoCo state and the finger targets of both hands."""

    state: np.ndarray | None  # None: build the task's initial posture
    finger_targets: dict[str, np.ndarray]
    origin: str  # for messages: "initial posture" or "end of right.cut (path)"


def resolve_waypoints(task: Task, side: str, step: Step, poses: Mapping[str, tuple[np.ndarray, np.ndarray]],
                      start_quaternion: np.ndarray) -> list[TeachWaypoint]:
    """The step's ``teach.waypoints`` in the world, from the objects' poses (name -> (p, q))."""
    from dmpctl.sim.teacher import TeachWaypoint

    if step.teach is None:
        raise DmpctlError(f"step {side}.{step.name} has no teach.waypoints: teach it with --teacher viewer")
    waypoints = []
    for waypoint in step.teach.waypoints:
        frame = waypoint.frame or step.goal.frame
        position = np.asarray(waypoint.position, float)
        quaternion = waypoint.quaternion()
        if frame != WORLD:
            aligned = gravity_aligned(poses[frame])
            origin, frame_quat = aligned.position, aligned.quaternion
            position = origin + matrix_from_quat(frame_quat) @ position
            if quaternion is not None and step.goal.rotate_with_frame:
                quaternion = quat_multiply(frame_quat, quaternion)
        fingers = None if waypoint.hand is None else task.hand_shape(waypoint.hand)
        waypoints.append(TeachWaypoint(position, quaternion, fingers, waypoint.duration, waypoint.dwell))
    return waypoints


# --------------------------------------------------------------------------------------------
# One step


@dataclass
class StepResult:
    recording: Recording
    path: Path
    lag: dict[str, float] = field(default_factory=dict)
    wall_seconds: float = 0.0


def step_seed(seed: int, side: str, step: str, task: Task) -> int:
    """A per-step seed from the task's (or --seed) seed: steps vary independently, reproducibly."""
    index = teaching_order(task).index((side, step))
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def start_state(task_file: TaskFile, side: str, step: str) -> StartState:
    """Where a step is taught from: its predecessor's recorded ``state_end`` (see module doc)."""
    task = task_file.task
    before = predecessor(task, side, step)
    if before is None:
        return StartState(None, {}, "the initial posture")
    path = task_file.recording_path(*before)
    if not path.exists():
        raise DmpctlError(
            f"{side}.{step} is taught from where {before[0]}.{before[1]} ended, but {path} does not exist: "
            f"record {before[0]}.{before[1]} first (or everything with --all)"
        )
    previous = load(path, expect_task=task.name, expect_step=before[1], expect_arm=before[0])
    targets = (previous.extra.get("finger_targets_end") or {})
    if previous.state_end is None or set(targets) != set(SIDES):
        raise DmpctlError(f"{path}: has no end state and finger targets to continue from (imported?): record {before[0]}.{before[1]} in the simulator")
    return StartState(previous.state_end, {s: np.asarray(targets[s], float) for s in SIDES}, f"the end of {before[0]}.{before[1]} ({path})")


def prepare_simulation(task_file: TaskFile, start: StartState, sim: Simulation | None = None) -> tuple[Simulation, dict[str, np.ndarray]]:
    """A simulation in the start state with both arms holding and both hands at their targets."""
    if start.state is None:
        return initial_simulation(task_file)
    if sim is None:
        sim = load_simulation(task_file, keyframe=None)
    if start.state.shape != sim.get_state().shape:
        raise DmpctlError(f"the recorded end state of {start.origin} does not fit this scene (another model?): record it again")
    sim.set_state(start.state, finger_targets=np.stack([start.finger_targets[side] for side in sim.index.sides]))
    return sim, dict(start.finger_targets)


def _model_identity(sim: Simulation) -> dict[str, int]:
    m = sim.model
    return {"nq": int(m.nq), "nv": int(m.nv), "nu": int(m.nu), "nbody": int(m.nbody), "state_size": int(sim.get_state().size)}


def record_step(
    task_file: TaskFile,
    side: str,
    step_name: str,
    seed: int | None = None,
    teacher: str = "scripted",
    sim: Simulation | None = None,
    output: Path | None = None,
) -> StepResult:
    """Teach one step and save its recording (atomically); returns what was recorded and where."""
    task = task_file.task
    try:
        step = task.step(side, step_name)
    except KeyError as error:
        raise DmpctlError(error.args[0]) from None
    start = start_state(task_file, side, step_name)
    sim, finger_targets = prepare_simulation(task_file, start, sim)
    seed = task.teacher.seed if seed is None else seed
    begun = wallclock.perf_counter()
    if teacher == "scripted":
        recorder, final_fingers, lag, extra = _teach_scripted(task, sim, side, step, finger_targets, step_seed(seed, side, step_name, task))
    elif teacher == "viewer":
        bodies = {n: o.body for n, o in task.scene.objects.items()}
        recorder, final_fingers, lag, extra = teach_in_viewer(task, sim, side, step, finger_targets,
                                                              new_recorder=lambda: StepRecorder(sim, side, bodies))
    else:
        raise DmpctlError(f"--teacher {teacher!r}: expected scripted or viewer")
    finger_targets = {**finger_targets, side: final_fingers}
    started_from = start.origin
    if start.state is not None:
        before = predecessor(task, side, step_name)
        assert before is not None  # start_state: a start state is where the predecessor ended
        started_from = f"{before[0]}.{before[1]}"
    assert recorder.state_start is not None  # taken at the first tick
    extra.update({
        "teacher": {"kind": teacher, **extra.get("teacher", {})},
        "started_from": started_from,
        "finger_targets_end": {s: [float(v) for v in finger_targets[s]] for s in SIDES},
        "sim_time_start": float(recorder.state_start[0]),
        "model": _model_identity(sim),
        "safety_events": [str(e) for e in sim.events],
    })
    if lag:
        extra["teacher"]["lag"] = lag
    recording = recorder.finish(task.name, step_name, f"dmpctl {__version__} record --teacher {teacher}", extra)
    path = output or task_file.recording_path(side, step_name)
    save(recording, path)
    return StepResult(recording, path, lag, wallclock.perf_counter() - begun)


def _teach_scripted(task: Task, sim: Simulation, side: str, step: Step, finger_targets: dict[str, np.ndarray],
                    seed: int) -> tuple[StepRecorder, np.ndarray, dict[str, float], dict[str, Any]]:
    from dmpctl.sim import GravityCompensation
    from dmpctl.sim.teacher import DragGains, HumanVariability, VirtualTeacher, plan_demonstration

    position, quaternion = sim.tcp_pose(side)  # fresh: set_state runs mj_forward
    waypoints = resolve_waypoints(task, side, step, tracked_poses(task, sim, capture=True), quaternion)
    settings = task.teacher
    variability = HumanVariability(seed=seed, timing_jitter=settings.timing_jitter, drift=settings.drift, tremor=settings.tremor)
    plan = plan_demonstration(position, quaternion, waypoints, variability, total_range=TEACH_DURATION_RANGE)
    gains = DragGains()
    drag = VirtualTeacher(sim, side, plan, gains)
    recorder = StepRecorder(sim, side, {n: o.body for n, o in task.scene.objects.items()}, capacity=len(plan) + 1)
    sim.submit(GravityCompensation(side, record=False))
    fingers = finger_targets[side]
    for k in range(len(plan)):
        recorder.before_tick()  # the state this tick starts from (the drag is this tick's input)
        if k == len(plan) - 1:
            drag.release()  # let go at the last sample
        else:
            drag.apply()
        sim.step()
        recorder.after_tick()
    for command in plan.hand_commands:
        fingers = command.fingers
    extra = {"teacher": {"seed": seed, "variability": {"timing_jitter": variability.timing_jitter, "drift": variability.drift,
                                                       "tremor": variability.tremor},
                         "gains": {"stiffness": gains.stiffness, "damping": gains.damping,
                                   "rotational_stiffness": gains.rotational_stiffness, "rotational_damping": gains.rotational_damping},
                         "segments": [[round(a, 4), round(b, 4)] for a, b in plan.durations],
                         "reference_end": [float(v) for v in plan.position[-1]]}}
    return recorder, np.asarray(fingers, float), drag.lag.summary(), extra


# --------------------------------------------------------------------------------------------
# Several steps


def record_steps(
    task_file: TaskFile,
    steps: list[tuple[str, str]],
    seed: int | None = None,
    teacher: str = "scripted",
    force: bool = False,
    progress: Callable[[StepResult], None] | None = None,
) -> list[StepResult]:
    """Record steps in the teaching order, each saved as soon as it is done (Ctrl-C keeps those)."""
    task = task_file.task
    order = teaching_order(task)
    steps = sorted(steps, key=order.index)
    if teacher == "viewer":
        require_display()
    task_file.scene_model  # noqa: B018 (the scene compiles and has every name the task uses: checked before anything moves)
    if not force:
        existing = [str(task_file.recording_path(*s)) for s in steps if task_file.recording_path(*s).exists()]
        if existing:
            raise DmpctlError(f"recordings exist already: {', '.join(existing)} (pass --force to replace them)")
    from dmpctl.task.outputs import check_replaceable_npz
    from dmpctl.task.recording import FORMAT as RECORDING_FORMAT

    for s in steps:  # even --force replaces only recordings, never another file at their place
        check_replaceable_npz(task_file.recording_path(*s), RECORDING_FORMAT, "dmpctl recording")
    results = []
    for side, name in steps:
        result = record_step(task_file, side, name, seed=seed, teacher=teacher)
        results.append(result)
        if progress is not None:
            progress(result)
    return results
