"""Figures of demonstrations, learned primitives and executions (matplotlib, headless).

- :func:`task_figure`: the paper's Fig. 6: demonstrated (green) and executed (blue) TCP paths of
  both arms on the XY plane, seen from above and from behind the robot (x up the page, the
  robot's left, +y, to the left), each step's end marked (a)...(f) on the demonstration and
  (a')...(f') on the execution.
- :func:`step_figure`: one step of one arm over time, per dimension: the demonstration, the
  learned DMP's reproduction and the execution, with the fit errors.
- :func:`compare_figure`: any recordings against each other.

Figures are ``matplotlib.figure.Figure`` objects made without pyplot (no global state, no
display): :func:`save_figure` writes PNG, SVG or PDF by the file's suffix, atomically.
matplotlib is imported only when a figure is made.

Executed recordings are read from :func:`execution_path` (``dmpctl run`` writes them there):
``<task dir>/<task name>/runs/latest/<arm>-<step>.npz``, in the recording format
(``docs/recording-format.md``, source ``executed``); a step executed several times in a row
(``repeat``) either records all repeats in that one file, or its 2nd, 3rd, ... repeats in
``<arm>-<step>-2.npz``, ``<arm>-<step>-3.npz``, ...
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dmpctl.errors import DataFileError, DmpctlError
from dmpctl.fileio import atomic_open
from dmpctl.robot.contract import FINGERS, HAND_JOINTS, SIDES
from dmpctl.task.loading import TaskFile
from dmpctl.task.recording import Recording
from dmpctl.task.recording import load as load_recording

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from dmpctl.task.learned import LearnedStep

DEMONSTRATED = "tab:green"
EXECUTED = "tab:blue"
REPRODUCED = "tab:orange"
FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}
#: The label of each axis of the robot's-view XY plots (horizontal: y; vertical: x).
ROBOT_VIEW_XLABEL = "y (m), robot's left ←   [seen from behind the robot]"
ROBOT_VIEW_YLABEL = "x (m), the robot looks up the page ↑"


# --------------------------------------------------------------------------------------------
# Where executions live


def runs_directory(task_file: TaskFile, run: str | Path = "latest") -> Path:
    """The folder of one run's executed recordings (:meth:`dmpctl.task.paths.TaskPaths.run`)."""
    return task_file.paths.run(run)


def check_run(task_file: TaskFile, run: str | Path = "latest") -> Path:
    """The folder of ``run`` if it is a dmpctl run's folder (its run.json says so), else a
    :class:`DataFileError`; the default ``latest`` may be missing (no run yet: nothing executed
    to draw)."""
    from dmpctl.task.outputs import run_files

    folder = runs_directory(task_file, run)
    if run == "latest" and not folder.exists():
        return folder
    if not folder.is_dir():
        raise DataFileError(f"--run {run}: no run folder {folder} (runs so far: {', '.join(_run_names(task_file)) or 'none'})")
    if run_files(folder) is None:
        raise DataFileError(f"--run {run}: {folder} is not the folder of a dmpctl run (it has no dmpctl run.json)")
    return folder


def _run_names(task_file: TaskFile) -> list[str]:
    runs = task_file.directory / "runs"
    return sorted(p.name for p in runs.iterdir() if p.is_dir() and not p.name.startswith(".")) if runs.is_dir() else []


def execution_path(task_file: TaskFile, arm: str, step: str, repeat: int = 1, run: str | Path = "latest") -> Path:
    """Where ``dmpctl run`` saves the executed recording of a step (``repeat`` counts from 1)."""
    return task_file.paths.execution(arm, step, repeat, run)


# --------------------------------------------------------------------------------------------
# Loading what a figure needs


def step_letters(task_file: TaskFile) -> dict[tuple[str, str], str]:
    """The paper's annotation letter of every (arm, step), one letter per step *name* (both arms'
    ``final`` share one), in the order the steps complete: each arm runs its steps in order, a
    step starts once the steps it waits for are done, an arm keeps going while it can, and a
    name gets its letter when its last step is done. The cut task gives grasp (a), place (b),
    position knife (c), cut (d), release (e), final (f), as in the paper's Fig. 5."""
    from dmpctl.task.scheduler import completion_order, step_orders

    task = task_file.task
    members: dict[str, set[tuple[str, str]]] = {}
    for arm in SIDES:
        for spec in task.steps(arm):
            members.setdefault(spec.name, set()).add((arm, spec.name))
    done: set[tuple[str, str]] = set()
    letters: dict[str, str] = {}
    for arm, name in completion_order(step_orders(task)):
        done.add((arm, name))
        if members[name] <= done:
            letters[name] = chr(ord("a") + len(letters)) if len(letters) < 26 else str(len(letters) + 1)
    return {(arm, spec.name): letters[spec.name] for arm in SIDES for spec in task.steps(arm)}


def load_demonstration(task_file: TaskFile, arm: str, step: str) -> Recording:
    """The step's recording, or a :class:`DmpctlError` saying which command makes it."""
    path = task_file.recording_path(arm, step)
    if not path.exists():
        raise DmpctlError(
            f"{path}: no recording of step {arm}.{step} yet: run `dmpctl record {task_file.path} --all` "
            f"(or `--arm {arm} --step {step}`) first"
        )
    return load_recording(path, expect_task=task_file.task.name, expect_step=step, expect_arm=arm)


def load_execution(task_file: TaskFile, arm: str, step: str, run: str | Path = "latest") -> list[Recording]:
    """The executed recordings of a step, one per repeat file present (empty before ``run``)."""
    repeats = task_file.task.step(arm, step).repeats
    found = []
    for repeat in range(1, repeats + 1):
        path = execution_path(task_file, arm, step, repeat, run)
        if not path.exists():
            break
        found.append(load_recording(path, expect_task=task_file.task.name, expect_step=step, expect_arm=arm))
    return found


def load_primitive(task_file: TaskFile, arm: str, step: str) -> LearnedStep:
    """The step's learned primitive, or a :class:`DmpctlError` saying which command makes it."""
    from dmpctl.task import primitives_file

    path = primitives_file.primitives_path(task_file, arm, step)
    if not path.exists():
        raise DmpctlError(f"{path}: step {arm}.{step} is not learned yet: run `dmpctl learn {task_file.path}` first")
    return primitives_file.load(path, expect_task=task_file.task.name, expect_arm=arm, expect_step=step)


# --------------------------------------------------------------------------------------------
# Figures


def _new_figure(width: float, height: float) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _robot_view(ax: Axes) -> None:
    """XY axes as seen from above and behind the robot: x up, y increasing to the left."""
    ax.set_xlabel(ROBOT_VIEW_XLABEL)
    ax.set_ylabel(ROBOT_VIEW_YLABEL)
    if not ax.xaxis_inverted():
        ax.invert_xaxis()
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)


def _annotate(ax: Axes, point: np.ndarray, text: str, color: str, below: bool = False) -> None:
    """Mark a step's end; execution labels go below the point so that they never hide the
    demonstration's label when both end at the same goal."""
    ax.plot(point[1], point[0], "o", color=color, markersize=4, gid=f"mark:{text}")
    ax.annotate(text, (point[1], point[0]), xytext=(5, -13 if below else 4), textcoords="offset points", color=color,
                fontsize=10, fontweight="bold")


def task_figure(task_file: TaskFile, run: str | Path = "latest") -> Figure:
    """The paper's Fig. 6 for a task: every step's demonstrated TCP path of both arms (green) and,
    where the run's executed recordings exist, the executed ones (blue), on the XY plane.

    Each line's ``gid`` is ``demonstrated:ARM:STEP`` or ``executed:ARM:STEP[:REPEAT]``.
    """
    check_run(task_file, run)
    letters = step_letters(task_file)
    demos = {key: load_demonstration(task_file, *key) for key in letters}  # refuse early: nothing drawn
    executions = {key: load_execution(task_file, *key, run=run) for key in letters}
    fig = _new_figure(8.0, 8.0)
    fig.set_label("trajectories")
    ax = fig.add_subplot()
    for (arm, step), letter in letters.items():
        demo = demos[(arm, step)]
        ax.plot(demo.tcp_pos[:, 1], demo.tcp_pos[:, 0], color=DEMONSTRATED, linewidth=1.0, gid=f"demonstrated:{arm}:{step}")
        _annotate(ax, demo.tcp_pos[-1], f"({letter})", DEMONSTRATED)
        for k, executed in enumerate(executions[(arm, step)], start=1):
            ax.plot(executed.tcp_pos[:, 1], executed.tcp_pos[:, 0], color=EXECUTED, linewidth=1.2,
                    gid=f"executed:{arm}:{step}" + ("" if k == 1 else f":{k}"))
        if executions[(arm, step)]:
            _annotate(ax, executions[(arm, step)][-1].tcp_pos[-1], f"({letter}')", EXECUTED, below=True)
    for arm in SIDES:
        if not task_file.task.steps(arm):  # an arm without steps (a one-arm task) has no path to label
            continue
        first = demos[(arm, task_file.task.steps(arm)[0].name)].tcp_pos[0]
        ax.annotate(f"{arm} arm", (first[1], first[0]), xytext=(0, -14), textcoords="offset points", ha="center",
                    fontsize=9, style="italic")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=DEMONSTRATED, label="demonstrated")]
    executed_any = any(executions.values())
    if executed_any:
        handles.append(Line2D([], [], color=EXECUTED, label=f"executed (run '{Path(run).name}')"))
    ax.legend(handles=handles, loc="best")
    _robot_view(ax)
    note = "" if executed_any else f"\n(no execution yet: `dmpctl run {task_file.path}` adds it)"
    ax.set_title(f"{task_file.task.name}: TCP trajectories on the XY plane, robot's perspective{note}")
    return fig


@dataclass
class _Series:
    """One trajectory in the primitive's layout (n, 22) over time since its start."""

    label: str
    t: np.ndarray
    y: np.ndarray
    color: str
    style: str = "-"


def _layout(recording: Recording) -> np.ndarray:
    from dmpctl.maths import make_sign_continuous

    quat = make_sign_continuous(recording.tcp_quat)
    return np.concatenate((recording.tcp_pos, quat, recording.hand_q), axis=1)


def _interpolate_columns(t: np.ndarray, y: np.ndarray, at: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(at, t, column) for column in y.T], axis=1)


def step_figure(task_file: TaskFile, step: str, arm: str | None = None, run: str | Path = "latest") -> Figure:
    """One step over time: per dimension (x, y, z, quaternion w, x, y, z, the five fingers' joints)
    the demonstration (green), the learned DMP's reproduction (orange, dashed: rolled out from the
    demonstration's start to its goal over its duration) and the execution (blue), with the
    reproduction's RMSE per dimension in the titles.

    Each line's ``gid`` is ``KIND:COLUMN`` (KIND demonstrated, reproduced or executed[:REPEAT];
    COLUMN x, y, z, qw, qx, qy, qz or a finger joint's name without the arm).
    """
    check_run(task_file, run)
    arm = _resolve_arm(task_file, step, arm)
    demo = load_demonstration(task_file, arm, step)
    learned = load_primitive(task_file, arm, step)
    executions = load_execution(task_file, arm, step, run=run)
    t_demo = demo.t - demo.t[0]
    demo_y = _layout(demo)
    rollout = learned.primitive.rollout(dt=float(np.median(np.diff(demo.t))), duration=demo.duration)
    from dmpctl.maths import make_sign_continuous

    reproduced = rollout.y.copy()
    reproduced[:, 3:7] = make_sign_continuous(reproduced[:, 3:7])
    if np.dot(reproduced[0, 3:7], demo_y[0, 3:7]) < 0:
        reproduced[:, 3:7] *= -1.0
    at_demo = _interpolate_columns(rollout.t, reproduced, t_demo)
    rmse = np.sqrt(np.mean((at_demo - demo_y) ** 2, axis=0))
    series = [_Series("demonstrated", t_demo, demo_y, DEMONSTRATED),
              _Series("reproduced", rollout.t - rollout.t[0], reproduced, REPRODUCED, "--")]
    for k, executed in enumerate(executions, start=1):
        y = _layout(executed)
        if np.dot(y[0, 3:7], demo_y[0, 3:7]) < 0:
            y[:, 3:7] *= -1.0
        series.append(_Series("executed" + ("" if k == 1 else f":{k}"), executed.t - executed.t[0], y, EXECUTED,
                              ("-", "-.", ":")[(k - 1) % 3]))

    fig = _new_figure(15.0, 11.0)
    fig.set_label(f"{arm}-{step}")
    axes = fig.subplots(4, 3, sharex=True).ravel()
    names = ["x", "y", "z", "qw", "qx", "qy", "qz"]
    for i, name in enumerate(names):
        ax = axes[i]
        for s in series:
            ax.plot(s.t, s.y[:, i], s.style, color=s.color, linewidth=1.0, label=s.label, gid=f"{s.label}:{name}")
        if i < 3:
            ax.set_title(f"{name} (m): fit RMSE {rmse[i] * 1e3:.2f} mm")
            ax.set_ylabel("m")
        else:
            ax.set_title(f"{name}: fit RMSE {rmse[i]:.2g} (orientation {learned.errors.orientation_rmse_deg:.2f}°)")
    joint_names = list(HAND_JOINTS)
    for f, finger in enumerate(FINGERS):
        ax = axes[7 + f]
        columns = [k for k, joint in enumerate(joint_names) if joint.startswith(f"{finger}_")]
        for s in series:
            for c, k in enumerate(columns):
                ax.plot(s.t, s.y[:, 7 + k], s.style, color=s.color, linewidth=1.0, alpha=1.0 - 0.25 * c,
                        gid=f"{s.label}:{joint_names[k]}")
        finger_rmse = np.degrees(np.sqrt(np.mean(rmse[7 + np.array(columns)] ** 2)))
        ax.set_title(f"{finger} j0, j1, j2 (rad): fit RMSE {finger_rmse:.2f}°")
        ax.set_ylabel("rad")
    for ax in axes[-3:]:
        ax.set_xlabel("time since the step's start (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    e = learned.errors
    executed_note = "" if executions else f"; no execution yet (`dmpctl run {task_file.path}` adds it)"
    fig.suptitle(
        f"{task_file.task.name}: {arm}.{step} — fit RMSE {e.position_rmse_mm:.2f} mm, {e.orientation_rmse_deg:.2f}°, "
        f"fingers {e.finger_rmse_deg:.2f}°; at the goal {e.goal_position_mm:.2f} mm, {e.goal_orientation_deg:.2f}°"
        f"{executed_note}"
    )
    return fig


def _resolve_arm(task_file: TaskFile, step: str, arm: str | None) -> str:
    arms = [side for side in SIDES if any(s.name == step for s in task_file.task.steps(side))]
    if arm is not None:
        if arm not in SIDES:
            raise DmpctlError(f"--arm {arm!r}: expected left or right")
        if arm not in arms:
            known = ", ".join(s.name for s in task_file.task.steps(arm)) or "none"
            raise DmpctlError(f"--step {step!r}: no such step of the {arm} arm in {task_file.path} (known: {known})")
        return arm
    if not arms:
        known = ", ".join(f"{side}.{s.name}" for side in SIDES for s in task_file.task.steps(side))
        raise DmpctlError(f"--step {step!r}: no such step in {task_file.path} (known: {known})")
    if len(arms) > 1:
        raise DmpctlError(f"--step {step!r}: both arms have a step of this name: give --arm left or --arm right")
    return arms[0]


def compare_figure(paths: Sequence[str | Path]) -> Figure:
    """Recordings against each other: their TCP paths on the XY plane (robot's view), x, y, z,
    the rotation angle from their own first sample and the mean finger flexion over time.

    Each line's ``gid`` is ``K:QUANTITY`` with K the recording's index in ``paths`` and QUANTITY
    xy, x, y, z, angle or fingers.
    """
    if not paths:
        raise DmpctlError("give at least one recording to plot")
    recordings = []
    for path in paths:
        path = Path(path)
        if not path.exists():
            raise DmpctlError(f"{path}: no such recording (`dmpctl record` makes demonstrations, `dmpctl run` executions)")
        recordings.append(load_recording(path))
    from dmpctl.maths import quat_angle

    fig = _new_figure(15.0, 9.0)
    grid = fig.add_gridspec(3, 3)
    xy = fig.add_subplot(grid[:, 0])
    quantity_axes = {name: fig.add_subplot(grid[r, c]) for name, (r, c) in
                     {"x": (0, 1), "y": (1, 1), "z": (2, 1), "angle": (0, 2), "fingers": (1, 2), "speed": (2, 2)}.items()}
    colors = [f"C{k % 10}" for k in range(len(recordings))]
    flexion = np.array(["_j0" not in joint for joint in HAND_JOINTS])
    for k, (path, rec) in enumerate(zip(paths, recordings)):
        label = f"{Path(path).name}: {rec.arm}.{rec.step}, {rec.source}, {rec.duration:.1f} s"
        t = rec.t - rec.t[0]
        xy.plot(rec.tcp_pos[:, 1], rec.tcp_pos[:, 0], color=colors[k], linewidth=1.0, label=label, gid=f"{k}:xy")
        xy.plot(rec.tcp_pos[0, 1], rec.tcp_pos[0, 0], "o", color=colors[k], markersize=4)
        for i, name in enumerate("xyz"):
            quantity_axes[name].plot(t, rec.tcp_pos[:, i], color=colors[k], linewidth=1.0, gid=f"{k}:{name}")
        angle = np.degrees(quat_angle(rec.tcp_quat, np.broadcast_to(rec.tcp_quat[0], rec.tcp_quat.shape)))
        quantity_axes["angle"].plot(t, angle, color=colors[k], linewidth=1.0, gid=f"{k}:angle")
        if "hand_q" not in rec.unknown:
            quantity_axes["fingers"].plot(t, rec.hand_q[:, flexion].mean(axis=1), color=colors[k], linewidth=1.0,
                                          gid=f"{k}:fingers")
        speed = np.linalg.norm(np.gradient(rec.tcp_pos, rec.t, axis=0), axis=1)
        quantity_axes["speed"].plot(t, speed, color=colors[k], linewidth=1.0, gid=f"{k}:speed")
    _robot_view(xy)
    xy.legend(loc="best", fontsize=8)
    xy.set_title("TCP on the XY plane (robot's perspective)")
    titles = {"x": "x (m)", "y": "y (m)", "z": "z (m)", "angle": "rotation from the first sample (deg)",
              "fingers": "mean finger flexion j1, j2 (rad)", "speed": "TCP speed (m/s)"}
    for name, ax in quantity_axes.items():
        ax.set_title(titles[name])
        ax.grid(True, alpha=0.3)
    for name in ("z", "speed"):
        quantity_axes[name].set_xlabel("time since the recording's start (s)")
    return fig


# --------------------------------------------------------------------------------------------
# Writing


def figure_format(path: str | Path) -> str:
    """matplotlib's format name for a figure file, by its suffix (refuses what is not PNG/SVG/PDF)."""
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise DmpctlError(f"{path}: unknown figure format {path.suffix or '(no suffix)'!r}: use .png, .svg or .pdf")
    return fmt


def save_figure(fig: Figure, path: str | Path, dpi: int = 150) -> Path:
    """Write a figure as PNG, SVG or PDF (by the suffix), atomically."""
    path = Path(path)
    fmt = figure_format(path)
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, dpi=dpi)
    try:
        with atomic_open(path, "wb") as handle:
            handle.write(buffer.getvalue())
    except OSError as error:
        raise DmpctlError(f"{path}: cannot write the figure: {error.strerror or error}") from None
    return path
