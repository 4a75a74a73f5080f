"""``dmpctl record TASK --all --server udp://HOST:PORT``: kinesthetic teaching through ``dmpctl
serve``, learning each step here while the next one is taught (paper, section 4: the recording
is returned to the client, which learns the DMP weights while the next step is demonstrated).

Teaching happens where the robot is: the server puts the arm into gravity compensation and
records at 1 kHz (``teach_start``), and the person who moves it stands at the robot. In the
simulation that person is the scripted teacher (:class:`~dmpctl.sim.teacher.VirtualTeacher`)
running on the server's loop; this side resolves the step's waypoints from the objects' tracked
poses in the server's status (as an in-process ``record`` does from its motion capture) and
sends them as world poses with the teacher's seed and variability. When the demonstration is
over the server holds the arm, this side fetches the recording, saves it as an in-process
``record`` would, and hands it to a learning thread, which fits and writes the step's
primitives while the next step is taught.

A robot cannot be put back into an earlier state, so every step is taught from where the one
before it in the teaching order ended on the server (the chaining rule of
:mod:`dmpctl.task.teaching`): the sequence starts with a ``reset`` to the task's initial state
and goes on from there. Only a sequence that starts at the first step can be taught this way.
"""

from __future__ import annotations

import threading
import time as wallclock
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dmpctl import __version__
from dmpctl.errors import DmpctlError
from dmpctl.robot.contract import CONTROL_RATE_HZ, SIDES
from dmpctl.task.learned import LearnedStep
from dmpctl.task.loading import TaskFile
from dmpctl.task.recording import Recording, save
from dmpctl.task.remote_run import check_served_scene
from dmpctl.task.schema import TEACH_DURATION_RANGE
from dmpctl.task.teaching import StepResult, _model_identity, resolve_waypoints, step_seed, teaching_order


@dataclass
class LearnedResult:
    """A step learned while the next one was taught: what, and when (s since teaching began)."""

    learned: LearnedStep
    path: Path
    taught_at: float  # its recording was saved
    learned_at: float  # its primitives file was written


def check_sequence(task_file: TaskFile, steps: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The steps in teaching order, refused unless they are the order's first ones (see module doc)."""
    order = teaching_order(task_file.task)
    steps = sorted(steps, key=order.index)
    if steps != order[:len(steps)]:
        first = next(s for k, s in enumerate(steps) if s != order[k])
        raise DmpctlError(f"{first[0]}.{first[1]} is taught from where {order[order.index(first) - 1][0]}."
                          f"{order[order.index(first) - 1][1]} ended, and a robot cannot be put back into that state: "
                          "through a server, teach the whole sequence (--all)")
    return steps


def record_on_server(
    task_file: TaskFile,
    url: str,
    steps: list[tuple[str, str]],
    seed: int | None = None,
    force: bool = False,
    secret_file: str | Path | None = None,
    progress: Callable[[StepResult], None] | None = None,
    learned: Callable[[LearnedResult], None] | None = None,
    started: Callable[[], None] | None = None,
    person: Callable[[str], str] | None = None,
) -> tuple[list[StepResult], list[LearnedResult]]:
    """Teach ``steps`` on the server in the teaching order, each learned while the next is taught.

    ``person``: a person teaches at the robot instead of the scripted teacher (they move the arm
    in the server's viewer, ``dmpctl serve --viewer``): ``person(prompt)`` returns their answer
    (``input``): Enter starts a step's demonstration, a hand shape's name (or ``open``) sets the
    hand, Enter alone ends it.

    ``started()`` is called once the server answered and serves this task's scene. Each recording
    is written as soon as it is fetched and each primitives file as soon as it is
    learned, both atomically: Ctrl-C keeps every step finished so far. A step the learning thread
    refuses (a recording it cannot fit) is reported at the end; the recordings stay.
    """
    import mujoco

    from dmpctl.remote.client import Client, CommandRefused, ServerUnreachable
    from dmpctl.task.initial_state import load_simulation
    from dmpctl.task.learning import learn_step
    from dmpctl.task.outputs import check_replaceable_npz
    from dmpctl.task.primitives_file import FORMAT as PRIMITIVES_FORMAT
    from dmpctl.task.primitives_file import primitives_path
    from dmpctl.task.primitives_file import save as save_primitives
    from dmpctl.task.recorder import applied_force_slices
    from dmpctl.task.recording import FORMAT as RECORDING_FORMAT

    task = task_file.task
    steps = check_sequence(task_file, steps)
    missing = [f"{s}.{n}" for s, n in steps if task.step(s, n).teach is None]
    if missing and person is None:
        raise DmpctlError(f"{', '.join(missing)}: no teach.waypoints for the scripted teacher at the robot "
                          "(a person teaching through the server is not supported yet: record those in the viewer)")
    if not force:
        existing = [str(task_file.recording_path(*s)) for s in steps if task_file.recording_path(*s).exists()]
        if existing:
            raise DmpctlError(f"recordings exist already: {', '.join(existing)} (pass --force to replace them)")
    for s in steps:  # even --force replaces only recordings and primitives, never another file
        check_replaceable_npz(task_file.recording_path(*s), RECORDING_FORMAT, "dmpctl recording")
        check_replaceable_npz(primitives_path(task_file, *s), PRIMITIVES_FORMAT, "dmpctl primitives file")
    task_file.scene_model  # noqa: B018 (the scene compiles and has every name the task uses: checked before anything moves)
    local = load_simulation(task_file, keyframe=None)  # the scene here: the state's size, the model's identity
    identity = _model_identity(local)
    bodies = {name: obj.body for name, obj in task.scene.objects.items()}
    seed = task.teacher.seed if seed is None else seed
    client = Client(url, secret_file=secret_file, timeout=1.0)
    check_served_scene(task_file, client.status(), local)
    if started is not None:
        started()
    client.reset()  # the task's initial state: the first step starts from its initial posture
    began = wallclock.perf_counter()
    results: list[StepResult] = []
    learned_results: list[LearnedResult] = []
    problems: list[str] = []
    lock = threading.Lock()

    def learn_and_save(side: str, name: str, taught_at: float) -> None:
        try:
            item = learn_step(task_file, side, name)
            path = primitives_path(task_file, side, name)
            save_primitives(item, path)
        except DmpctlError as error:
            with lock:
                problems.append(str(error))
            return
        result = LearnedResult(item, path, taught_at, wallclock.perf_counter() - began)
        with lock:
            learned_results.append(result)
        if learned is not None:
            learned(result)

    jobs: list[Future] = []
    settings = task.teacher
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="dmpctl-learn") as pool:
        before: tuple[str, str] | None = None
        for side, name in steps:
            step = task.step(side, name)
            step_began = wallclock.perf_counter()
            status = client.status()
            arm = status["arms"][side]
            poses = {n: (np.asarray(status["objects"][b][:3]), np.asarray(status["objects"][b][3:])) for n, b in bodies.items()}
            this_seed = step_seed(seed, side, name, task)
            try:
                if person is None:
                    waypoints = resolve_waypoints(task, side, step, poses, np.asarray(arm["tcp_quaternion"]))
                    teacher = {"waypoints": [{"position": w.position, "quaternion": w.quaternion, "fingers": w.fingers,
                                              "duration": w.duration, "dwell": w.dwell} for w in waypoints],
                               "seed": this_seed, "timing_jitter": settings.timing_jitter, "drift": settings.drift,
                               "tremor": settings.tremor, "total_range": list(TEACH_DURATION_RANGE)}
                    reply = client.teach_start(side, teacher)
                    try:  # the demonstration runs on the server's wall clock: poll it (a server gone is seen in seconds)
                        client.wait(side, command_id=reply["command_id"], timeout=reply["samples"] / CONTROL_RATE_HZ + 30.0, poll=0.5)
                    except KeyboardInterrupt:
                        client.stop(side)  # the teacher at the robot lets go; the arm holds where it is
                        raise
                else:
                    reply = _person_teaches(client, task, side, name, person)
                data = client.recording(reply["recording"])
                final = client.status()
            except (ServerUnreachable, CommandRefused) as error:
                kept = ", ".join(f"{r.recording.arm}.{r.recording.step}" for r in results) or "none"
                raise DmpctlError(f"{side}.{name}: {error}; the steps taught before it are saved (and learned): {kept}; "
                                  "teach the sequence again with --all --force") from None
            names = list(data["object_names"])
            pick = [names.index(body) for body in bodies.values()]
            n = len(data["time"])
            if n < 2:
                raise DmpctlError(f"{side}.{name}: the server recorded nothing (last error: {final['last_error'] or 'none'})")
            state_end = np.asarray(data["state_end"], float).copy()
            for part in applied_force_slices(local.model):
                state_end[part] = 0.0  # the teacher has let go: no force left over for the next step
            info: dict[str, Any] = data.get("teacher") or {}
            teacher_info: dict[str, Any] = {"kind": "person", "where": "server", "server": url} if person is not None else {
                "kind": "scripted", "where": "server", "server": url, "seed": this_seed,
                "variability": {"timing_jitter": settings.timing_jitter, "drift": settings.drift, "tremor": settings.tremor},
                **{k: v for k, v in info.items() if k != "lag"}}
            extra: dict[str, Any] = {
                "teacher": teacher_info,
                "started_from": "the initial posture" if before is None else f"{before[0]}.{before[1]}",
                "finger_targets_end": {s: [float(v) for v in final["arms"][s]["finger_targets"]] for s in SIDES},
                "sim_time_start": float(data["time"][0]),
                "model": identity,
                "safety_events": [final["last_error"]] if final["last_error"] else [],
            }
            if info.get("lag"):
                extra["teacher"]["lag"] = info["lag"]
            recording = Recording(
                task=task.name, step=name, arm=side, t=np.arange(n) / CONTROL_RATE_HZ,
                arm_q=data["joint_position"], hand_q=data["fingers"], hand_target=data["finger_targets"],
                hand_wrench=data.get("hand_wrench"),
                finger_force=data.get("finger_force"),
                tcp_pos=data["tcp_position"], tcp_quat=data["tcp_quaternion"], objects=data["objects"][:, pick],
                object_names=tuple(bodies), rate_hz=CONTROL_RATE_HZ, source="simulated",
                created_by=f"dmpctl {__version__} record --server", state_start=np.asarray(data["state_start"], float),
                state_end=state_end, state_spec=int(mujoco.mjtState.mjSTATE_INTEGRATION), extra=extra)
            path = task_file.recording_path(side, name)
            save(recording, path)
            result = StepResult(recording, path, info.get("lag") or {}, wallclock.perf_counter() - step_began)
            results.append(result)
            if progress is not None:
                progress(result)
            if final["last_error"]:
                raise DmpctlError(f"{side}.{name}: {final['last_error']}: teaching stopped after it "
                                  f"(its recording is in {path}; the steps before it are learned)")
            jobs.append(pool.submit(learn_and_save, side, name, wallclock.perf_counter() - began))
            before = (side, name)
        for job in jobs:
            job.result()
    if problems:
        raise DmpctlError("\n".join(problems))
    return results, learned_results


def _person_teaches(client: Any, task: Any, side: str, name: str, ask: Callable[[str], str]) -> dict[str, Any]:
    """One demonstration by a person at the robot: Enter starts gravity compensation and the
    recording, a hand shape's name sets the hand (half a second), Enter alone ends it."""
    shapes = {"open": task.hand_shape("open"), **{shape: task.hand_shape(shape) for shape in task.hand_shapes}}
    ask(f"{side}.{name}: move the {side} arm in the server's viewer (double-click the hand, Ctrl + right-drag); "
        "press Enter to start")
    reply = client.teach_start(side)
    try:
        while True:
            answer = ask(f"teaching {side}.{name}: a hand shape ({', '.join(shapes)}) sets the hand; Enter ends it").strip()
            if not answer:
                break
            if answer in shapes:
                client.hand(side, shapes[answer], 0.5)
            else:
                ask(f"no hand shape {answer!r} (the task's: {', '.join(shapes)}); press Enter")
    except BaseException:  # Ctrl-C, or no person any more: the arm holds, nothing is saved
        client.stop(side)
        raise
    client.teach_stop(side)
    return reply

