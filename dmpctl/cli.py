"""The ``dmpctl`` command line: a thin layer over the Python API.

Heavy libraries (mujoco, pinocchio, rerun, matplotlib) are imported inside the commands so that
``dmpctl --help`` stays fast.
"""

from __future__ import annotations

import functools
import math
import os
import sys
from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, TypeVar, cast

import typer

from dmpctl.errors import DmpctlError

app = typer.Typer(
    help="Teach a two-armed robot a multi-step task from short demonstrations (DMP sequences).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

F = TypeVar("F", bound=Callable)


def user_errors(func: F) -> F:
    """Turn the user's mistakes into a one-line message and exit code 2 (no traceback)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except DmpctlError as error:
            typer.echo(f"error: {error}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo("interrupted: files already written are complete; nothing was half-written.", err=True)
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


@app.callback()
def main() -> None:
    """dmpctl: record, learn and run sequences of dynamical movement primitives on a simulated Darias."""
    single_threaded_blas()


def single_threaded_blas() -> None:
    """One OpenBLAS thread unless the user says otherwise (before numpy and scipy load: they read
    it once). Every matrix here is small (at most nv = 78 wide): worker threads only add
    synchronisation, which on a busy 2-core machine cost milliseconds a call (scipy's expm of
    the DMPs' 4×4 system: 2.4 ms with threads, 0.02 ms without; a run's planning 0.8 -> 0.4 s).
    Results are the same (a run's executed recordings are bit-identical either way)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


@app.command()
def version() -> None:
    """Print the version of dmpctl."""
    from dmpctl import __version__

    typer.echo(__version__)


@app.command()
@user_errors
def schema() -> None:
    """Print the JSON Schema of task files (for editors: completion and checks while typing)."""
    import json

    from dmpctl.task.schema import Task

    document = {"$schema": "https://json-schema.org/draft/2020-12/schema", **Task.model_json_schema()}
    typer.echo(json.dumps(document, indent=2))


@app.command()
@user_errors
def validate(
    tasks: Annotated[list[Path], typer.Argument(help="task files (YAML) to check", show_default=False)],
) -> None:
    """Check task files without moving anything; print what each task does."""
    from dmpctl.task.loading import load_task, summary

    problems = []
    for path in tasks:
        try:
            typer.echo(summary(load_task(path, check_scene=True)))
        except DmpctlError as error:
            problems.append(str(error))
    if problems:
        raise DmpctlError("\n".join(problems))


class GapPolicy(str, Enum):
    refuse = "refuse"
    trim = "trim"
    retime = "retime"


def _numbers(text: str, count: int, option: str) -> tuple[float, ...]:
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count or not all(map(math.isfinite, values)):
        raise DmpctlError(f"{option} {text!r}: expected {count} numbers separated by commas")
    return values


def _object_pose(text: str, known: list[str]) -> tuple[str, tuple[float, ...]]:
    """``name=x,y,z[,yaw_deg]`` -> (name, (x, y, z, qw, qx, qy, qz))."""
    from dmpctl.task.schema import rpy_to_quat

    name, _, numbers = text.partition("=")
    if not numbers:
        raise DmpctlError(f"--object {text!r}: expected NAME=x,y,z or NAME=x,y,z,yaw_deg")
    if name not in known:
        raise DmpctlError(f"--object {text!r}: unknown object {name!r} (known: {', '.join(known)})")
    parts = numbers.removesuffix("deg").split(",")
    values = _numbers(",".join(parts), len(parts), f"--object {name}") if len(parts) in (3, 4) else None
    if values is None:
        raise DmpctlError(f"--object {text!r}: expected NAME=x,y,z or NAME=x,y,z,yaw_deg")
    yaw = values[3] if len(values) == 4 else 0.0
    return name, (*values[:3], *rpy_to_quat((0.0, 0.0, yaw)))


@app.command("import")
@user_errors
def import_command(
    csv: Annotated[Path, typer.Argument(help="CSV with columns t,x,y,z[,vx,vy,vz] (s, m, m/s)", show_default=False)],
    task: Annotated[Path, typer.Option(help="the task file the step belongs to", show_default=False)],
    arm: Annotated[str, typer.Option(help="left or right", show_default=False)],
    step: Annotated[str, typer.Option(help="the step's name in that arm", show_default=False)],
    output: Annotated[Path | None, typer.Option("-o", "--output", help="default: the task's recording of the step")] = None,
    quat: Annotated[str, typer.Option(help="constant TCP orientation w,x,y,z (the CSV has none)")] = "1,0,0,0",
    hand: Annotated[str, typer.Option(help="constant hand shape, a name of the task's hand_shapes")] = "open",
    origin: Annotated[str, typer.Option(help="world position x,y,z (m) of the CSV's frame")] = "0,0,0",
    rpy: Annotated[str, typer.Option(help="world orientation roll,pitch,yaw (deg) of the CSV's frame")] = "0,0,0",
    objects: Annotated[
        list[str] | None,
        typer.Option("--object", help="where an object was during the demonstration: NAME=x,y,z[,yaw_deg] (repeatable)"),
    ] = None,
    gaps: Annotated[GapPolicy, typer.Option(help="what to do where samples are missing (position jumps)")] = GapPolicy.refuse,
    max_speed: Annotated[float, typer.Option(help="m/s; faster steps between samples are jumps")] = 2.0,
    force: Annotated[bool, typer.Option(help="overwrite an existing recording")] = False,
) -> None:
    """Turn a CSV of a real robot's demonstration into a recording of one step of one arm."""
    from dmpctl.robot.contract import SIDES
    from dmpctl.task.importing import import_csv
    from dmpctl.task.loading import load_task
    from dmpctl.task.outputs import check_replaceable_npz
    from dmpctl.task.recording import FORMAT as RECORDING_FORMAT
    from dmpctl.task.recording import save

    task_file = load_task(task)
    spec = task_file.task
    if output is not None:
        if output.suffix != ".npz":
            raise DmpctlError(f"--output {output}: a recording is saved as .npz")
        check_replaceable_npz(output, RECORDING_FORMAT, "dmpctl recording", option="--output")
    if arm not in SIDES:
        raise DmpctlError(f"--arm {arm!r}: expected left or right")
    try:
        step_spec = spec.step(arm, step)
    except KeyError as error:
        raise DmpctlError(f"--step: {error.args[0]}") from None
    if hand != "open" and hand not in spec.hand_shapes:
        raise DmpctlError(f"--hand {hand!r}: unknown hand shape (known: {', '.join(['open', *spec.hand_shapes])})")
    poses = dict(_object_pose(text, list(spec.scene.objects)) for text in objects or [])
    frame = step_spec.goal.frame
    if frame != "world" and frame not in poses:
        raise DmpctlError(
            f"step {arm}.{step} sets its goal relative to {frame!r}: give where it was during the demonstration "
            f"with --object {frame}=x,y,z[,yaw_deg]"
        )
    if max_speed <= 0:
        raise DmpctlError(f"--max-speed {max_speed:g}: must be positive")
    recording = import_csv(
        csv,
        task=spec.name,
        step=step,
        arm=arm,
        quat=cast(tuple[float, float, float, float], _numbers(quat, 4, "--quat")),  # _numbers checked the count
        hand=spec.hand_shape(hand),
        hand_name=hand,
        origin=cast(tuple[float, float, float], _numbers(origin, 3, "--origin")),
        rpy_deg=cast(tuple[float, float, float], _numbers(rpy, 3, "--rpy")),
        objects=poses,
        gaps=gaps.value,
        max_speed=max_speed,
    )
    target = output if output is not None else task_file.recording_path(arm, step)
    if target.exists() and not force:
        raise DmpctlError(f"{target}: a recording exists already (pass --force to replace it)")
    check_replaceable_npz(target, RECORDING_FORMAT, "dmpctl recording", option="--output" if output is not None else None)
    save(recording, target)
    found = recording.extra["gaps"]["found"]
    gap_note = f"; {found} gap(s) handled by '{gaps.value}'" if found else ""
    typer.echo(
        f"{target}: {recording.n_samples} samples, {recording.duration:.2f} s at {recording.rate_hz:.1f} Hz "
        f"({arm}.{step} of {spec.name}; orientation and fingers constant, arm joints unknown{gap_note})"
    )


RerunSpawn = Annotated[bool, typer.Option("--rerun", help="log to Rerun: spawn a viewer")]
RerunSave = Annotated[Path | None, typer.Option("--rrd", help="log to Rerun: save a recording (.rrd) to open later with `rerun FILE`")]
RerunConnect = Annotated[str | None, typer.Option("--connect", help="log to Rerun: stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")]


class Dynamics(str, Enum):
    mujoco = "mujoco"
    pinocchio = "pinocchio"


class TeacherKind(str, Enum):
    scripted = "scripted"
    viewer = "viewer"


@app.command()
@user_errors
def record(
    task: Annotated[Path, typer.Argument(help="the task file (YAML)", show_default=False)],
    arm: Annotated[str | None, typer.Option(help="the arm of the step: left or right")] = None,
    step: Annotated[str | None, typer.Option(help="the step to teach (with --arm)")] = None,
    all_steps: Annotated[bool, typer.Option("--all", help="teach every step of both arms, in the teaching order")] = False,
    teacher: Annotated[TeacherKind, typer.Option(help="scripted: a virtual teacher drags the arm; viewer: you do, in the MuJoCo viewer")] = TeacherKind.scripted,
    seed: Annotated[int | None, typer.Option(help="the scripted teacher's seed (default: the task file's teacher.seed)")] = None,
    force: Annotated[bool, typer.Option(help="replace existing recordings")] = False,
    server: Annotated[str | None, typer.Option(help="teach on a dmpctl serve of this task's scene (udp://HOST:PORT), learning each step while the next is taught")] = None,
    secret_file: Annotated[Path | None, typer.Option(help="with --server: the shared secret the server was started with")] = None,
    rerun: RerunSpawn = False,
    rrd: RerunSave = None,
    connect: RerunConnect = None,
) -> None:
    """Teach steps by kinesthetic teaching in the simulator, each from where the step before it ended."""
    from dmpctl.robot.contract import SIDES
    from dmpctl.task.feedback import report_recorded
    from dmpctl.task.loading import load_task
    from dmpctl.task.teaching import record_steps, successors, teaching_order

    if seed is not None and not 0 <= seed < 2**63:
        raise DmpctlError(f"--seed {seed}: expected a whole number from 0 to 2^63 - 1")
    task_file = load_task(task)
    order = teaching_order(task_file.task)
    if all_steps == (step is not None) or (step is not None and arm is None) or (all_steps and arm is not None):
        raise DmpctlError("give either --arm ARM --step NAME, or --all")
    if all_steps:
        chosen = order
    else:
        if arm not in SIDES:
            raise DmpctlError(f"--arm {arm!r}: expected left or right")
        if (arm, step) not in order:
            known = ", ".join(s.name for s in task_file.task.steps(arm)) or "none"
            raise DmpctlError(f"--step {step!r}: no such step of the {arm} arm (known: {known})")
        assert arm is not None and step is not None  # both given without --all
        chosen = [(arm, step)]

    def progress(result) -> None:
        rec, lag = result.recording, result.lag
        lag_text = f", TCP {lag['mean_mm']:.1f} mm behind the teacher on average" if lag else ""
        if rec.hand_wrench is not None:  # what the demonstration ends pressing with (learn turns it into the aim)
            from dmpctl.task.taught_forces import PRESS_SHOWN_N, held_press

            press = held_press(rec.hand_wrench, rec.rate_hz)
            lag_text += f", ends pressing with {press:.1f} N" if press >= PRESS_SHOWN_N else ""
        events = rec.extra.get("safety_events") or []
        typer.echo(
            f"{rec.arm}.{rec.step}: {rec.duration:.2f} s, {rec.n_samples} samples{lag_text} -> {result.path} "
            f"({result.path.stat().st_size / 1e6:.1f} MB, {result.wall_seconds:.1f} s)" + (f"; safety: {events[0]}" if events else "")
        )
        for line in report_recorded(task_file, rec):
            typer.echo(line)

    from dmpctl.viz.hooks import RecordVisualizer

    if server is None and secret_file is not None:
        raise DmpctlError("--secret-file goes with --server")
    if server is not None:
        from dmpctl.remote.client import parse_url
        from dmpctl.task.remote_record import check_sequence

        parse_url(server)  # before anything is printed
        check_sequence(task_file, chosen)
    with RecordVisualizer(task_file, len(chosen), spawn=rerun, rrd=rrd, connect=connect) as viz:
        def on_step(result) -> None:
            viz.on_step(result)
            progress(result)

        if server is not None:
            from dmpctl.task.remote_record import record_on_server

            def on_started() -> None:
                typer.echo(f"teaching {task_file.task.name} on {server} (the teacher at the robot, 1 kHz on the wall clock; "
                           "each step learned here while the next is taught)")

            def on_learned(item) -> None:
                typer.echo(f"  learned {item.learned.arm}.{item.learned.step} -> {item.path} "
                           f"({item.learned_at - item.taught_at:.1f} s after its recording)")

            def person(prompt: str) -> str:
                try:
                    return input(prompt + " ")
                except EOFError:  # no person at this terminal
                    raise DmpctlError("--teacher viewer with --server: a person answers here, at the terminal, "
                                      "but the standard input closed") from None

            results, _ = record_on_server(task_file, server, chosen, seed=seed, force=force, secret_file=secret_file,
                                          progress=on_step, learned=on_learned, started=on_started,
                                          person=person if teacher is TeacherKind.viewer else None)
        else:
            results = record_steps(task_file, chosen, seed=seed, teacher=teacher.value, force=force, progress=on_step)
    if rrd is not None:
        typer.echo(f"wrote {rrd}")
    if not all_steps and results:
        assert arm is not None and step is not None  # both given without --all
        stale = [f"{a}.{n}" for a, n in successors(task_file.task, arm, step) if task_file.recording_path(a, n).exists()]
        if stale:
            typer.echo(f"note: {', '.join(stale)} started from the old end of {arm}.{step}: record them again (or use --all --force)")


@app.command()
@user_errors
def learn(
    task: Annotated[Path, typer.Argument(help="the task file (YAML)", show_default=False)],
    step: Annotated[str | None, typer.Option(help="only the step of this name (in both arms if both have one)")] = None,
    arm: Annotated[str | None, typer.Option(help="only this arm: left or right")] = None,
) -> None:
    """Learn each step's primitives from its recording; print the fit errors per step."""
    from dmpctl.task.fit_table import fit_table, format_fit_table
    from dmpctl.task.learning import learn as learn_steps
    from dmpctl.task.learning import select_steps
    from dmpctl.task.loading import load_task
    from dmpctl.task.outputs import check_replaceable_npz
    from dmpctl.task.primitives_file import FORMAT, primitives_path, save
    from dmpctl.viz.hooks import progress_bar

    task_file = load_task(task)
    selected = select_steps(task_file, arm, step)  # a wrong --arm or --step is told before the bar
    with progress_bar() as bar:
        job = bar.add_task(f"learning {task_file.task.name}", total=len(selected))
        learned = learn_steps(task_file, arm, step, write=False, progress=lambda *_: bar.advance(job))
    for item in learned:  # replace only primitives files, never another file at their place
        check_replaceable_npz(primitives_path(task_file, item.arm, item.step), FORMAT, "dmpctl primitives file")
    for item in learned:
        save(item, primitives_path(task_file, item.arm, item.step))
    table = fit_table(learned, task_file.task.name)
    if sys.stdout.isatty():
        from rich import box
        from rich.console import Console
        from rich.table import Table

        shown = Table(title=table.title, box=box.SIMPLE_HEAD, collapse_padding=True)
        for column, justify in zip(table.columns, table.justify):
            shown.add_column(column.replace(" ", "\n"), justify=justify, no_wrap=True)
        for row in table.rows:
            shown.add_row(*row)
        console = Console()
        console.print(shown)
        if table.footnote is not None:
            console.print(table.footnote)
    else:
        typer.echo(format_fit_table(table))
    typer.echo(f"wrote {len(learned)} primitives file(s) to {task_file.paths.primitives}")


@app.command()
@user_errors
def plot(
    targets: Annotated[list[Path], typer.Argument(help="a task file (YAML), or recordings (.npz) to compare", show_default=False)],
    step: Annotated[str | None, typer.Option(help="with a task: this step over time (demonstration, DMP, execution)")] = None,
    arm: Annotated[str | None, typer.Option(help="with --step: the arm, when both arms have a step of that name")] = None,
    run: Annotated[str, typer.Option(help="with a task: the run to draw, a name under the task's runs/ or a directory (run --out)")] = "latest",
    output: Annotated[Path | None, typer.Option("--output", "-o", help="the figure file: .png, .svg or .pdf "
                                                "(default: the task's figures/ folder, or comparison.png)")] = None,
) -> None:
    """Plot a task's trajectories (the paper's Fig. 6), one step over time, or recordings against each other."""
    from dmpctl.viz import figures

    if output is not None:
        figures.figure_format(output)  # refuse an unknown format before plotting
    tasks = [t for t in targets if t.suffix.lower() in (".yaml", ".yml")]
    if tasks:
        if len(targets) != 1:
            raise DmpctlError("give one task file, or recordings (.npz) to compare, not both")
        from dmpctl.task.loading import load_task

        task_file = load_task(tasks[0])
        if step is None:
            if arm is not None:
                raise DmpctlError("--arm goes with --step")
            fig, default = figures.task_figure(task_file, run=run), "trajectories.png"
        else:
            fig = figures.step_figure(task_file, step, arm, run=run)
            default = f"{fig.get_label()}.png"
        path = output or task_file.directory / "figures" / default
    else:
        if step is not None or arm is not None:
            raise DmpctlError("--step and --arm go with a task file, not with recordings")
        fig, path = figures.compare_figure(targets), output or Path("comparison.png")
    typer.echo(f"wrote {figures.save_figure(fig, path)}")


@app.command()
@user_errors
def run(
    task: Annotated[Path, typer.Argument(help="the task file (YAML)", show_default=False)],
    speed: Annotated[float | None, typer.Option(help="execution speed relative to the demonstrations (default: the task's, 2)")] = None,
    place: Annotated[list[str] | None, typer.Option(help="move an object before the start: OBJ=x,y[,z],YAWdeg "
                                                    "(yaw relative to the scene's pose), e.g. eggplant=0.55,0.22,20deg")] = None,
    randomize: Annotated[bool, typer.Option(help="place the objects at random within the task's randomize bounds")] = False,
    seed: Annotated[int | None, typer.Option(help="with --randomize: the seed of the draw")] = None,
    nudge: Annotated[list[str] | None, typer.Option(help="bump an object while the task runs: OBJ=DX,DY[,YAWdeg]@T "
                                                    "(metres, degrees, simulated seconds), e.g. board=0.03,0@13")] = None,
    shift_held: Annotated[list[str] | None, typer.Option(help="start with the held object elsewhere in the hand: SIDE=DX,DY,DZ[,ANGLEdeg] "
                                                         "(metres in the hand's frame, degrees about its long axis), e.g. right=0.01,0,0,10deg")] = None,
    out: Annotated[Path | None, typer.Option(help="where the executed recordings go (default: the task's runs/latest)")] = None,
    rerun: RerunSpawn = False,
    rrd: RerunSave = None,
    connect: RerunConnect = None,
    snapshots: Annotated[Path | None, typer.Option(help="save a picture of the scene (PNG) at the start and at every step's end in this directory")] = None,
    video: Annotated[Path | None, typer.Option(help="save an MP4 of the run (simulated time)")] = None,
    camera: Annotated[str, typer.Option(help="the view of --snapshots and --video: overview, left_hand or right_hand (a close-up that follows the hand)")] = "overview",
    server: Annotated[str | None, typer.Option(help="plan here, execute on a dmpctl serve of this task's scene: udp://HOST:PORT")] = None,
    secret_file: Annotated[Path | None, typer.Option(help="with --server: the shared secret the server was started with")] = None,
) -> None:
    """Execute the task on the simulated robot; print each step and the outcome (exit 1 when it failed)."""
    if server is not None:
        given = [name for name, value in (("--place", place), ("--randomize", randomize), ("--nudge", nudge), ("--shift-held", shift_held), ("--snapshots", snapshots), ("--video", video),
                                          ("--rrd", rrd), ("--rerun", rerun), ("--connect", connect)) if value]
        if given:
            raise DmpctlError(f"{', '.join(given)}: not with --server yet (log on the server: dmpctl serve TASK --rrd FILE; "
                              "to move objects, a script can send the server a reset with placements: dmpctl.remote.client.Client.reset)")
        from dmpctl.remote.client import parse_url

        parse_url(server)  # before anything is printed
        _run_on_server(task, server, speed, out, secret_file)
        return
    if secret_file is not None:
        raise DmpctlError("--secret-file goes with --server")
    if snapshots is not None or video is not None:
        from dmpctl.viz.render import configure_gl

        configure_gl()  # MuJoCo reads MUJOCO_GL when first imported
    from dmpctl.task.execution import run_task
    from dmpctl.task.loading import load_task

    if seed is not None and not randomize:
        raise DmpctlError("--seed goes with --randomize")
    if seed is not None and not 0 <= seed < 2**63:
        raise DmpctlError(f"--seed {seed}: expected a whole number from 0 to 2^63 - 1")
    task_file = load_task(task)
    from dmpctl.viz.hooks import RunVisualizer

    viz = RunVisualizer(task_file, spawn=rerun, rrd=rrd, connect=connect, snapshots=snapshots, video=video, camera=camera)

    def progress(log) -> None:
        viz.on_step_end(log)
        _echo_execution(log)

    with viz:
        result = run_task(task_file, speed=speed, place=place or [], randomize_seed=(seed or 0) if randomize else None,
                          out=out, progress=progress, notify=typer.echo, on_start=viz.on_start,
                          on_tick=viz.on_tick_hook(), on_step_start=viz.on_step_start, nudge=nudge or [], shift_held=shift_held or [])
        written = viz.close(result)
    _echo_outcome(result)
    typer.echo(f"simulated {result.simulated_seconds:.1f} s in {result.wall_seconds:.1f} s of wall time "
               f"({result.simulated_seconds / max(result.wall_seconds, 1e-9):.1f}x real time); recordings in {result.directory}")
    for kind, path in written.items():
        typer.echo(f"{kind}: {path}")
    if not result.succeeded:
        raise typer.Exit(1)


def _echo_execution(log) -> None:
    """One finished execution, as run prints it while the task runs."""
    waited = "" if log.waited_from is None else f" after waiting {log.start - log.waited_from:.2f} s"
    until = "" if log.until is None else (f"; '{log.until['check']}' {'holds' if log.until['held'] else 'not yet'}: "
                                          f"{log.until['detail']}")
    from dmpctl.task.taught_forces import PRESS_SHOWN_N

    replanned = log.replanning()
    pressing = f", press {log.press_n:.1f} N" if log.press_n is not None and log.press_n >= PRESS_SHOWN_N else ""  # as learn's press N
    typer.echo(f"  {log.label}: {log.start:.3f}-{log.end:.3f} s{waited}, ends {log.goal_error_mm:.1f} mm / {log.goal_error_deg:.1f}° from its goal"
               f"{pressing}{'; ' + replanned if replanned else ''}{until}")


def _echo_outcome(result) -> None:
    """The executions' table, why the run stopped (if it did) and the checks' table."""
    from dmpctl.task.runlog import format_executions

    typer.echo("")
    typer.echo(format_executions(result.executions))
    if result.stop is not None:
        typer.echo(f"run stopped: {result.stop}", err=True)
    typer.echo("")
    assert result.outcome is not None  # the run was judged (or raised)
    typer.echo(result.outcome.table())


def _run_on_server(task: Path, server: str, speed: float | None, out: Path | None, secret_file: Path | None) -> None:
    from dmpctl.task.loading import load_task
    from dmpctl.task.remote_run import run_on_server

    task_file = load_task(task)
    typer.echo(f"running {task_file.task.name} on {server} (planned here, executed there at 1 kHz on the wall clock)")
    result = run_on_server(task_file, server, speed=speed, out=out, progress=_echo_execution, secret_file=secret_file, notify=typer.echo)
    _echo_outcome(result)
    typer.echo(f"executed {result.simulated_seconds:.1f} s on the server in {result.wall_seconds:.1f} s; recordings in {result.directory}")
    if not result.succeeded:
        raise typer.Exit(1)


@app.command("eval")
@user_errors
def evaluate(
    task: Annotated[Path, typer.Argument(help="the task file (YAML)", show_default=False)],
    trials: Annotated[int, typer.Option(help="randomized placements per setting")] = 20,
    seed: Annotated[int, typer.Option(help="the study's seed (each trial's placement seed derives from it and the trial's number)")] = 0,
    vary: Annotated[list[str] | None, typer.Option(help="sweep a setting: speed=1,2,3 | ARM.STEP.n_basis=10,30 | ARM.STEP.offset.z=-0.01,0 (repeat for a grid)")] = None,
    jobs: Annotated[int, typer.Option(help="worker processes (default: every core)")] = 0,
    out: Annotated[Path | None, typer.Option(help="the study's folder (default: the task's studies/latest); an interrupted study there is resumed")] = None,
    figures: Annotated[bool, typer.Option(help="draw the success map, the rate per setting and the checks' figures (PNG) in the folder")] = True,
    grid: Annotated[str | None, typer.Option(help="instead of random draws: one object on a grid, OBJ:NXxNY over its randomize bounds or OBJ:NXxNY:workspace over the whole workspace")] = None,
    ray: Annotated[str | None, typer.Option("--ray", help="run the trials on a Ray cluster: its address, 'auto' (the one running here) or 'local' (pip install -e '.[ray]')")] = None,
) -> None:
    """Run many randomized trials of a task (optionally over swept settings): success rate with a 95 %
    interval, refusals apart, failures by their first failing check; trials.csv and summary.json."""
    from dmpctl.task.loading import load_task
    from dmpctl.task.study import Study, parse_grid, parse_sweep

    if not 1 <= trials <= 100_000:
        raise DmpctlError(f"--trials {trials}: expected 1 to 100000")
    if not 0 <= seed < 2**63:
        raise DmpctlError(f"--seed {seed}: expected a whole number from 0 to 2^63 - 1")
    if jobs < 0:
        raise DmpctlError(f"--jobs {jobs}: expected 0 (every core) or more")
    task_file = load_task(task)
    if not any(obj.randomize is not None for obj in task_file.task.scene.objects.values()):
        raise DmpctlError(f"{task_file.path}: no object has randomize bounds: a study draws placements within them")
    task_file.scene_model  # noqa: B018 (compiled and checked before any worker starts)
    sweeps = [parse_sweep(text, task_file) for text in vary or []]
    folder = out if out is not None else task_file.paths.data / "studies" / "latest"
    study = Study(task_file, folder, trials, seed, sweeps, None if grid is None else parse_grid(grid, task_file))
    workers = jobs or os.cpu_count() or 1

    from dmpctl.viz.hooks import progress_bar

    tally = {"ran": 0, "succeeded": 0}
    bar = progress_bar(None, "rate")  # on a terminal; a line per trial on stderr otherwise
    task_id = bar.add_task(f"eval {task_file.task.name}", total=study.trials * len(study.grid), rate="")

    def progress(row: dict, done: int, total: int) -> None:
        mark = "refused" if row["refused"] else ("ok" if row["success"] else f"FAILED ({row['first_failed'] or row['reason']})")
        tally["ran"] += not row["refused"]
        tally["succeeded"] += bool(row["success"])
        rate = f"{100 * tally['succeeded'] / tally['ran']:.0f} % of those run so far" if tally["ran"] else "none run yet"
        bar.update(task_id, completed=done, total=total, rate=f"{tally['succeeded']}/{tally['ran']} succeeded ({rate})")
        if bar.disable:
            setting = ", ".join(f"{k}={row[k]:g}" for k in (s.key for s in sweeps))
            typer.echo(f"  [{done}/{total}] trial {row['trial']}{' ' + setting if setting else ''}: {mark} ({rate})", err=True)

    from dmpctl.task.study import ray_runner

    try:
        with bar:
            summary = study.run(jobs=workers, progress=progress, runner=None if ray is None else ray_runner(str(task_file.path), ray))
    except KeyboardInterrupt:
        typer.echo(f"interrupted: the finished trials are kept in {folder}; run the same command again to do the rest", err=True)
        raise typer.Exit(130) from None
    if figures:
        from dmpctl.viz.study_figures import draw_study

        for path in draw_study(task_file, folder):
            typer.echo(f"figure: {path}")
    for block in summary["per_setting"]:
        label = ", ".join(f"{k}={v:g}" for k, v in block["settings"].items()) or "the task's settings"
        rate = "n/a" if block["success_rate"] is None else f"{100 * block['success_rate']:.0f} %"
        low, high = block["ci95"]
        typer.echo(f"{label}: {block['succeeded']}/{block['trials'] - block['refused']} succeeded ({rate}, 95 % CI "
                   f"{100 * low:.0f}-{100 * high:.0f} %), {block['refused']} refused"
                   + "".join(f"; {n} x {cause}" for cause, n in block["failures_by_first_check"].items()))
    typer.echo(f"study in {folder} (trials.csv, summary.json)")


@app.command()
@user_errors
def serve(
    task: Annotated[Path | None, typer.Argument(help="a task file: serve its scene in its initial state (default: the shipped scene)", show_default=False)] = None,
    host: Annotated[str, typer.Option(help="the address to listen on (loopback unless --allow-remote)")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="the UDP port (0: any free one, printed)")] = 47707,
    allow_remote: Annotated[bool, typer.Option(help="allow a --host other than loopback (needs --secret-file)")] = False,
    secret_file: Annotated[Path | None, typer.Option(help="a file holding the shared secret every packet is authenticated with (HMAC-SHA256)")] = None,
    seconds: Annotated[float | None, typer.Option(help="stop after this many seconds of wall time (default: until Ctrl-C)")] = None,
    viewer: Annotated[bool, typer.Option(help="show the MuJoCo viewer (needs a display)")] = False,
    dynamics: Annotated[Dynamics, typer.Option(help="the controller's kinematics and dynamics: MuJoCo's forward pass, or Pinocchio from the joint state alone (the robot behind its interface, as a real Darias)")] = Dynamics.mujoco,
    rerun: RerunSpawn = False,
    rrd: RerunSave = None,
    connect: RerunConnect = None,
) -> None:
    """Run the simulated Darias at 1 kHz on the wall clock behind a UDP command server (the paper's
    SL_robcom; protocol: docs/protocol.md; client: dmpctl.remote.client.Client)."""
    import signal

    from dmpctl.remote.client import read_secret
    from dmpctl.remote.server import ServerConfig

    secret = None if secret_file is None else read_secret(secret_file)
    if seconds is not None and not (math.isfinite(seconds) and seconds > 0):
        raise DmpctlError(f"--seconds {seconds}: expected a positive number")
    config = ServerConfig(host=host, port=port, secret=secret, allow_remote=allow_remote)
    if viewer and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise DmpctlError("--viewer needs a display (DISPLAY is not set)")
    if task is not None:
        from dmpctl.task.initial_state import initial_simulation
        from dmpctl.task.loading import load_task

        sim, _ = initial_simulation(load_task(task, check_scene=True), dynamics=dynamics.value)  # a scene that does not compile: one clear line
    else:
        from dmpctl.sim import Simulation

        sim = Simulation.load(dynamics=dynamics.value)
    from dmpctl.remote.server import Server
    from dmpctl.viz.rerun_log import RerunLogger

    logger = RerunLogger.open(spawn=rerun, save=rrd, connect=connect, name="dmpctl serve")
    hooks: list[Callable[[Any], Any]] = []
    if logger.enabled:
        logger.log_model(sim.model, sim.data)
        hooks.append(logger.tick)
    window = None
    if viewer:
        from dmpctl.sim.viewer import close_viewer, open_viewer

        window = open_viewer(sim.model, sim.data, show_left_ui=False, show_right_ui=False)
        hooks.append(lambda s: window.sync() if s.tick % 33 == 0 and window.is_running() else None)
    def on_tick(s: Any) -> None:
        for hook in hooks:
            hook(s)

    server = Server(sim, config, on_tick=on_tick if hooks else None)
    signal.signal(signal.SIGTERM, lambda *_: server.stop())
    signal.signal(signal.SIGINT, lambda *_: server.stop())
    where = f"udp://{server.address[0]}:{server.address[1]}"
    typer.echo(f"serving the simulated Darias on {where} at 1 kHz"
               + (" (authenticated)" if secret else "")
               + (", the controller's dynamics from Pinocchio behind the robot interface" if dynamics is Dynamics.pinocchio else "")
               + "; Ctrl-C stops it")  # on stdout: scripts read the port
    if not config.host.startswith("127.") and config.host != "localhost":
        typer.echo(f"warning: serving on {config.host}: anyone who knows the secret can move the robot", err=True)
    try:
        counters = server.serve(seconds=seconds)
    finally:
        if window is not None:
            close_viewer(window)
        logger.close("served")
    typer.echo(f"stopped after {counters.ticks / 1000:.1f} s: the arms hold; {counters.messages} commands, "
               f"{sum(counters.dropped.values())} packets dropped, {counters.overruns} overruns "
               f"(max lateness {counters.max_lateness_ms:.2f} ms)", err=True)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
