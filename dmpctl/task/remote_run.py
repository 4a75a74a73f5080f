"""``dmpctl run TASK --server udp://HOST:PORT``: the task planned here, executed by ``dmpctl serve``,
as the paper's ROS-PC plans and its SL executes (section 4, Fig. 3).

The client runs the same scheduler as an in-process run (waits, repeats), reads the arms' states
and the objects' tracked poses from the server's status, plans each step's goal here
(:func:`dmpctl.task.planning.step_goal`) and sends the step's primitive (its weights), the goal,
the offsets and the duration; the server rolls the primitive out from where the arm is when the
command arrives and tracks it at 1 kHz on the wall clock. After each execution the client
fetches its recording (the arm, the objects, the states before and after) and writes it as an
in-process run does. The run is judged here by the task's checks on those recordings and on the
server's final state, rebuilt in this process's copy of the task's scene (contacts, the pull of
the cut halves). Timing differs from an in-process run (a step starts at the first status after
the previous one ended), so the recordings are not bit-identical to one; the checks are the same.
Goals are planned once, at each step's start: ``goal.follow`` and a tool's tracking during a
step apply in process only.
"""

from __future__ import annotations

import dataclasses
import json
import time as wallclock
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl import __version__
from dmpctl.errors import DmpctlError
from dmpctl.fileio import atomic_write_text
from dmpctl.maths import quat_angle
from dmpctl.robot.contract import CONTROL_RATE_HZ, SIDES
from dmpctl.task.execution import SETTLE_AFTER, RunResult, _finite, _json_default, check_run_output, run_directory, staged_directory
from dmpctl.task.frames import WORLD, Pose, compose, frame_pose, inverse, to_frame
from dmpctl.task.loading import TaskFile
from dmpctl.task.outcome import check_now, evaluate_run
from dmpctl.task.paths import execution_file
from dmpctl.task.planning import ExecutionSettings, execution_duration, step_goal
from dmpctl.task.recording import Recording, save
from dmpctl.task.runlog import ExecutionLog, RunStop
from dmpctl.task.scheduler import StepScheduler, step_orders
from dmpctl.task.schema import Task
from dmpctl.task.taught_forces import held_press


def check_served_scene(task_file: TaskFile, status: dict[str, Any], local: Any) -> None:
    """Refuse a server whose scene is not this task's: its tracked objects, and the fingerprint of
    its compiled physics against this process's copy (``local``, a Simulation of the task's
    scene), since runs and demonstrations are judged here in that copy."""
    from dmpctl.sim.simulation import model_digest

    bodies = {obj.body for obj in task_file.task.scene.objects.values()}
    missing = sorted(bodies - set(status["objects"]))
    serve = f"serve this task's scene (dmpctl serve {task_file.path})"
    if missing:
        raise DmpctlError(f"the server's scene tracks no {', '.join(missing)}: {serve}")
    scene = status.get("scene")
    if scene is None:
        raise DmpctlError(f"the server's robot is not simulated (it has no scene to judge the task in): {serve}")
    if scene.get("digest") != model_digest(local.model):
        raise DmpctlError(f"the server's scene differs from {task_file.scene_path()} (its bodies, masses, shapes or "
                          f"joints: fingerprint {scene.get('digest')} here {model_digest(local.model)}): {serve}")


@dataclasses.dataclass
class _Remote:
    log: ExecutionLog
    command_id: int
    recording: int
    samples: int
    goal_fingers: np.ndarray
    duration: float


def planned_once_over_a_server(task: Task) -> dict[str, list[str]]:
    """The steps replanned while they run in process but planned once, at the step's start, over
    a server (the server rolls the primitive out on its own): ``follow``, those whose goal follows
    its object; ``tool``, those whose tool is tracked in the hand."""
    steps = [(f"{side}.{step.name}", step) for side in SIDES for step in task.steps(side)]
    return {"follow": [name for name, step in steps if step.goal.follow],
            "tool": [name for name, step in steps if step.tool is not None]}


def run_on_server(task_file: TaskFile, url: str, speed: float | None = None, out: str | Path | None = None,
                  progress: Callable[[ExecutionLog], None] | None = None, secret_file: str | Path | None = None,
                  max_seconds: float = 600.0, poll: float = 0.005, notify: Callable[[str], None] | None = None) -> RunResult:
    """Run the task on a ``dmpctl serve`` of its scene (see the module docstring); ``notify``
    hears what differs from an in-process run (goals that would follow their objects)."""
    import mujoco

    from dmpctl.remote.client import Client
    from dmpctl.task.initial_state import load_simulation
    from dmpctl.task.staleness import load_learned

    task = task_file.task
    if speed is not None and not (0.05 < speed <= 5.0):
        raise DmpctlError(f"--speed {speed:g}: expected a factor in (0.05, 5] (2: twice as fast as taught)")
    target = check_run_output(task_file, run_directory(task_file, out))
    learned, _ = load_learned(task_file)
    client = Client(url, secret_file=secret_file, timeout=1.0)
    bodies = {name: obj.body for name, obj in task.scene.objects.items()}
    local = load_simulation(task_file, keyframe=None)  # this process's copy of the task's scene
    check_served_scene(task_file, client.status(), local)
    once = planned_once_over_a_server(task)
    if notify is not None and once["follow"]:
        notify(f"note: over a server each goal is planned once, at its step's start (goal.follow applies in process only): {', '.join(once['follow'])}")
    if notify is not None and once["tool"]:
        notify(f"note: over a server a tool's pose in the hand is taken at its step's start, not tracked during it: {', '.join(once['tool'])}")
    client.reset()  # the scene as the server started it: the task's initial state
    scheduler = StepScheduler(step_orders(task))
    running: dict[str, _Remote | None] = dict.fromkeys(SIDES)
    executions: list[ExecutionLog] = []
    recordings: list[Recording] = []
    stop: RunStop | None = None
    began = wallclock.perf_counter()
    status = client.status()
    start_time = status["time"]

    def server_state():
        """The server's whole state now, in this process's copy of the task's scene."""
        final = client.state()
        sim = local
        if len(final["state"]) != len(sim.get_state()):
            raise DmpctlError("the server's scene is not this task's (its state has another size): serve this task's scene")
        sim.set_state(final["state"], finger_targets=np.asarray(final["finger_targets"]))
        sim.data.ctrl[:] = final["ctrl"]
        return sim

    with staged_directory(target, check=lambda folder: check_run_output(task_file, folder)) as staging:

        def start(side: str, planned: Any) -> None:
            arm = status["arms"][side]
            objects = {name: (np.asarray(status["objects"][body][:3]), np.asarray(status["objects"][body][3:]))
                       for name, body in bodies.items()}
            step = learned[(side, planned.step)]
            settings = ExecutionSettings.of_step(task, side, planned.step, speed=speed)
            goal, goal_fingers = step_goal(step, objects, settings)
            plain, plain_fingers = step_goal(step, objects, dataclasses.replace(
                settings, position_offset=np.zeros(3), finger_offset=np.zeros_like(settings.finger_offset)))
            frame = None
            if settings.path == "frame" and step.goal_frame != WORLD:
                to_demo = compose(step.frame_pose_at_demo, inverse(frame_pose(step.goal_frame, objects)))
                frame = np.concatenate([to_demo.position, to_demo.quaternion])
            duration = execution_duration(step, settings)
            held = None
            if step.tool is not None:  # where the tool sits in the hand now (motion capture and the arm's pose in status)
                in_hand = to_frame(objects[step.tool], (np.asarray(arm["tcp_position"]), np.asarray(arm["tcp_quaternion"])))
                held = np.concatenate([in_hand.position, in_hand.quaternion])
            reply = client.execute(side, step.primitive, np.concatenate([plain.position, plain.quaternion, plain_fingers]),
                                   duration, offset=goal.position - plain.position, finger_offset=goal_fingers - plain_fingers,
                                   start_velocity=np.asarray(arm["aim_velocity"]), frame=frame, held=held)
            if held is not None:  # the log's goal is the TCP's, as in process
                goal = compose(goal, inverse(Pose(held[:3], held[3:])))
            log = ExecutionLog(arm=side, step=planned.step, repeat=planned.repeat, repeats=planned.repeats,
                               start=float(status["time"]), end=float("nan"), waited_from=planned.waited_from,
                               goal_position=[float(v) for v in goal.position], goal_quaternion=[float(v) for v in goal.quaternion],
                               repeats_until=task.step(side, planned.step).until is not None)
            running[side] = _Remote(log, reply["command_id"], reply["recording"], reply["samples"], goal_fingers, duration)

        def finish(side: str, complete: bool) -> None:
            current = running[side]
            running[side] = None
            assert current is not None
            data = client.recording(current.recording)
            n = min(len(data["time"]), current.samples)
            if n < 2:
                scheduler.finish(side, complete)
                return
            names = list(data["object_names"])
            pick = [names.index(body) for body in bodies.values()]
            log = current.log
            recording = Recording(
                task=task.name, step=log.step, arm=side, t=np.arange(n) / CONTROL_RATE_HZ,
                arm_q=data["joint_position"][:n], hand_q=data["fingers"][:n], hand_target=data["finger_targets"][:n],
                hand_wrench=data["hand_wrench"][:n] if "hand_wrench" in data else None,
                finger_force=data["finger_force"][:n] if "finger_force" in data else None,
                tcp_pos=data["tcp_position"][:n], tcp_quat=data["tcp_quaternion"][:n],
                objects=data["objects"][:n, pick], object_names=tuple(bodies), rate_hz=CONTROL_RATE_HZ, source="executed",
                created_by=f"dmpctl {__version__} run --server", state_start=np.asarray(data["state_start"]),
                state_end=np.asarray(data["state_end"]), state_spec=int(mujoco.mjtState.mjSTATE_INTEGRATION),
                extra={"run": {"repeat": log.repeat, "repeats": log.repeats, "speed": speed, "complete": complete,
                               "waited_from": log.waited_from, "server": url},
                       "sim_time_start": float(data["time"][0]),
                       "goal": {"position": log.goal_position, "quaternion": log.goal_quaternion,
                                "fingers": [float(v) for v in current.goal_fingers]},
                       "reference": {"duration": current.duration, "n_samples": current.samples}})
            log.start = float(data["time"][0])
            log.end = log.start + (n - 1) / CONTROL_RATE_HZ
            log.goal_error_mm = float(np.linalg.norm(recording.tcp_pos[-1] - np.array(log.goal_position)) * 1e3)
            log.goal_error_deg = float(np.degrees(quat_angle(recording.tcp_quat[-1], np.array(log.goal_quaternion))))
            if recording.hand_wrench is not None:
                log.press_n = held_press(recording.hand_wrench, recording.rate_hz)
            path = execution_file(staging, side, log.step, log.repeat)
            save(recording, path, compress=False)
            log.path = path.name
            executions.append(log)
            recordings.append(recording)
            until = task.step(side, log.step).until
            satisfied = False
            if until is not None and complete:  # judged on the server's state now, rebuilt here
                check = check_now(task_file, until, recordings, executions, server_state())
                satisfied = check.passed
                log.until = {"check": until, "held": check.passed, "detail": check.detail, "figures": check.figures}
            scheduler.finish(side, complete, satisfied)
            if progress is not None:
                progress(log)

        while True:
            status = client.status()
            if status["last_error"]:
                side = next((s for s in SIDES if f"the {s} arm" in status["last_error"] or status["last_error"].startswith(s)), None)
                stop = RunStop(side, float(status["time"]), status["last_error"], "safety")
                for s in SIDES:
                    if running[s] is not None:
                        client.wait(s, timeout=5.0)
                        finish(s, complete=False)
                break
            for side in SIDES:
                current = running[side]
                arm = status["arms"][side]
                if current is not None and arm["command_id"] == current.command_id and arm["command"] == "idle":
                    finish(side, complete=True)
            for side in SIDES:
                if running[side] is None:
                    planned = scheduler.start(side, float(status["time"]))
                    if planned is not None:
                        start(side, planned)
            if scheduler.done and all(r is None for r in running.values()):
                break
            if status["time"] - start_time > max_seconds:
                stop = RunStop(None, float(status["time"]), f"the task did not finish within {max_seconds:g} s", "deadline")
                break
            wallclock.sleep(poll)
        wallclock.sleep(SETTLE_AFTER)
        sim = server_state()
        result = RunResult(executions=executions, recordings=recordings, stop=stop, speed=speed, placements={},
                           simulated_seconds=sim.time - start_time, wall_seconds=wallclock.perf_counter() - began,
                           start_time=start_time, directory=staging, profile={})
        result.outcome = evaluate_run(task_file, recordings, executions, stop, sim)
        summary = result.summary()
        summary["server"] = url
        atomic_write_text(staging / "run.json", json.dumps(_finite(summary), indent=1, default=_json_default, allow_nan=False))
    result.directory = target
    return result

