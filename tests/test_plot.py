"""dmpctl.viz.figures and `dmpctl plot`: the plotted lines are the recordings' data (read back from
the matplotlib objects), a missing recording or primitive is a clear error naming the command that
makes it, and figures are written as PNG/SVG/PDF by suffix."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT, shipped_task_here
from typer.testing import CliRunner

from dmpctl.cli import app
from dmpctl.errors import DmpctlError
from dmpctl.maths import quat_exp
from dmpctl.task import learning, primitives_file
from dmpctl.task.loading import TaskFile, load_task
from dmpctl.task.recording import Recording, save, stored
from dmpctl.viz import figures

EXAMPLE = REPO_ROOT / "tasks" / "cut_eggplant.yaml"
RATE = 1000.0


def synthetic(task_file: TaskFile, arm: str, step: str, *, duration: float = 2.0, source: str = "simulated",
              shift: float = 0.0) -> Recording:
    """A smooth made-up motion of a step (each step of an arm a little further forward)."""
    n = int(round(duration * RATE)) + 1
    t = np.arange(n) / RATE
    s = t / duration
    s = (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]
    sign = 1.0 if arm == "left" else -1.0
    k = [spec.name for spec in task_file.task.steps(arm)].index(step)
    start = np.array([0.40 + 0.05 * k, 0.30 * sign, 1.0])
    goal = start + np.array([0.05, -0.05 * sign, -0.05 + shift])
    names = tuple(task_file.task.scene.objects)
    objects = np.broadcast_to(np.array([0.5, 0.2, 0.78, 1.0, 0.0, 0.0, 0.0]), (n, len(names), 7)).copy()
    return Recording(
        task=task_file.task.name, step=step, arm=arm, t=t, arm_q=np.zeros((n, 7)),
        hand_q=s * np.linspace(0.1, 0.5, 15), tcp_pos=start + s * (goal - start) + np.sin(np.pi * s) * [0, 0.02, 0],
        tcp_quat=quat_exp(s * np.array([0.0, 0.3, 0.1 * sign])), objects=objects, object_names=names,
        rate_hz=RATE, source=source, created_by="tests/test_plot.py",
    )


def copy_task(directory: Path) -> TaskFile:
    return load_task(shipped_task_here(directory))


def every_step(task_file: TaskFile) -> list[tuple[str, str]]:
    return [(arm, spec.name) for arm in ("left", "right") for spec in task_file.task.steps(arm)]


def mark_run(folder: Path) -> None:
    """A run.json as ``dmpctl run`` writes it, listing the folder's executions (plot reads only
    folders that a run wrote)."""
    executions = [{"path": p.name} for p in sorted(folder.glob("*.npz"))]
    (folder / "run.json").write_text(json.dumps({"format": "dmpctl-run", "version": 1, "executions": executions}))


def record_all(task_file: TaskFile, executed: bool) -> None:
    for arm, step in every_step(task_file):
        save(synthetic(task_file, arm, step), task_file.recording_path(arm, step), compress=False)
        if executed:
            save(synthetic(task_file, arm, step, duration=1.0, source="executed", shift=0.01),
                 figures.execution_path(task_file, arm, step), compress=False)
    if executed:
        mark_run(figures.runs_directory(task_file))


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> TaskFile:
    task_file = copy_task(tmp_path_factory.mktemp("plot"))
    record_all(task_file, executed=True)
    learning.learn(task_file, arm="right", step="cut")
    return task_file


def lines_by_gid(fig) -> dict[str, object]:
    return {line.get_gid(): line for ax in fig.axes for line in ax.get_lines() if line.get_gid()}


def texts(fig) -> list[str]:
    return [text.get_text() for ax in fig.axes for text in ax.texts]


def test_execution_path_is_next_to_the_recordings(taught: TaskFile) -> None:
    assert figures.execution_path(taught, "right", "cut") == taught.directory / "runs" / "latest" / "right-cut.npz"
    assert figures.execution_path(taught, "right", "cut", repeat=3).name == "right-cut-3.npz"
    with pytest.raises(ValueError):
        figures.execution_path(taught, "right", "cut", repeat=0)


def test_step_letters_follow_the_paper() -> None:
    letters = figures.step_letters(load_task(EXAMPLE))
    assert letters == {
        ("left", "grasp_eggplant"): "a", ("left", "place_on_board"): "b", ("right", "position_knife"): "c",
        ("right", "cut"): "d", ("left", "release"): "e", ("left", "final"): "f", ("right", "final"): "f",
    }


def test_task_figure_plots_the_recordings_on_the_robots_xy_plane(taught: TaskFile) -> None:
    fig = figures.task_figure(taught)
    lines = lines_by_gid(fig)
    for arm, step in every_step(taught):
        for kind, path in (("demonstrated", taught.recording_path(arm, step)),
                           ("executed", figures.execution_path(taught, arm, step))):
            from dmpctl.task.recording import load

            recording = load(path)
            line = lines[f"{kind}:{arm}:{step}"]
            # horizontal: y (the robot's left to the left), vertical: x (forward up the page)
            np.testing.assert_array_equal(line.get_xdata(), recording.tcp_pos[:, 1])
            np.testing.assert_array_equal(line.get_ydata(), recording.tcp_pos[:, 0])
            assert line.get_color() == (figures.DEMONSTRATED if kind == "demonstrated" else figures.EXECUTED)
    ax = fig.axes[0]
    assert ax.xaxis_inverted() and not ax.yaxis_inverted()
    assert "behind the robot" in ax.get_xlabel() and ax.get_ylabel().startswith("x")
    shown = texts(fig)
    for letter in "abcdef":
        assert f"({letter})" in shown and f"({letter}')" in shown
    # the (d) label sits at the end of the demonstrated cut
    end = load_end(taught.recording_path("right", "cut"))
    marks = [line for ax in fig.axes for line in ax.get_lines() if line.get_gid() == "mark:(d)"]
    assert [(m.get_xdata()[0], m.get_ydata()[0]) for m in marks] == [(end[1], end[0])]


def load_end(path: Path) -> np.ndarray:
    from dmpctl.task.recording import load

    return load(path).tcp_pos[-1]


def test_task_figure_without_a_run_shows_the_demonstration_only(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    record_all(task_file, executed=False)
    fig = figures.task_figure(task_file)
    gids = set(lines_by_gid(fig))
    assert {g for g in gids if g.startswith("demonstrated:")} == {f"demonstrated:{a}:{s}" for a, s in every_step(task_file)}
    assert not any(g.startswith("executed") for g in gids)
    assert not any("'" in text for text in texts(fig))
    assert "dmpctl run" in fig.axes[0].get_title()


def test_repeated_executions_are_all_plotted(taught: TaskFile, tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    record_all(task_file, executed=True)
    second = synthetic(task_file, "right", "cut", duration=1.0, source="executed", shift=0.02)
    save(second, figures.execution_path(task_file, "right", "cut", repeat=2), compress=False)
    mark_run(figures.runs_directory(task_file))
    line = lines_by_gid(figures.task_figure(task_file))["executed:right:cut:2"]
    np.testing.assert_array_equal(line.get_ydata(), stored(second).tcp_pos[:, 0])


def test_missing_recording_names_it_and_the_command(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    record_all(task_file, executed=False)
    missing = task_file.recording_path("right", "cut")
    missing.unlink()
    with pytest.raises(DmpctlError, match="dmpctl record") as error:
        figures.task_figure(task_file)
    assert str(missing) in str(error.value) and "right.cut" in str(error.value)
    with pytest.raises(DmpctlError, match="dmpctl record"):
        figures.step_figure(task_file, "cut")


def test_missing_primitive_names_the_command(taught: TaskFile) -> None:
    with pytest.raises(DmpctlError, match=r"dmpctl learn .*first") as error:
        figures.step_figure(taught, "position_knife")
    assert str(primitives_file.primitives_path(taught, "right", "position_knife")) in str(error.value)


def test_step_figure_plots_demo_reproduction_and_execution(taught: TaskFile) -> None:
    from dmpctl.task.recording import load

    fig = figures.step_figure(taught, "cut")
    lines = lines_by_gid(fig)
    demo = load(taught.recording_path("right", "cut"))
    executed = load(figures.execution_path(taught, "right", "cut"))
    learned = primitives_file.load(primitives_file.primitives_path(taught, "right", "cut"))
    rollout = learned.primitive.rollout(dt=1.0 / RATE, duration=demo.duration)
    columns = {"x": 0, "y": 1, "z": 2, "qw": 3, "qx": 4, "qy": 5, "qz": 6, "index_j1": 7 + 4, "little_j2": 7 + 14}
    demo_y = np.concatenate((demo.tcp_pos, demo.tcp_quat, demo.hand_q), axis=1)
    executed_y = np.concatenate((executed.tcp_pos, executed.tcp_quat, executed.hand_q), axis=1)
    for name, k in columns.items():
        np.testing.assert_array_equal(lines[f"demonstrated:{name}"].get_xdata(), demo.t - demo.t[0])
        np.testing.assert_array_equal(lines[f"demonstrated:{name}"].get_ydata(), demo_y[:, k])
        np.testing.assert_allclose(lines[f"reproduced:{name}"].get_ydata(), rollout.y[:, k], atol=1e-12)
        np.testing.assert_array_equal(lines[f"executed:{name}"].get_ydata(), executed_y[:, k])
    assert len(lines) == 3 * 22
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0].startswith("x (m): fit RMSE") and "mm" in titles[0]
    assert "fit RMSE" in fig.get_suptitle() and "right.cut" in fig.get_suptitle()


def test_step_figure_refuses_unknown_or_ambiguous_steps(taught: TaskFile) -> None:
    with pytest.raises(DmpctlError, match="no such step"):
        figures.step_figure(taught, "cutt")
    with pytest.raises(DmpctlError, match="both arms.*--arm"):
        figures.step_figure(taught, "final")
    with pytest.raises(DmpctlError, match="no such step of the left arm"):
        figures.step_figure(taught, "cut", arm="left")


def test_compare_figure_plots_each_recording(taught: TaskFile) -> None:
    from dmpctl.task.recording import load

    paths = [taught.recording_path("left", "release"), figures.execution_path(taught, "left", "release")]
    lines = lines_by_gid(figures.compare_figure(paths))
    for k, path in enumerate(paths):
        rec = load(path)
        np.testing.assert_array_equal(lines[f"{k}:xy"].get_xdata(), rec.tcp_pos[:, 1])
        np.testing.assert_array_equal(lines[f"{k}:z"].get_ydata(), rec.tcp_pos[:, 2])
        np.testing.assert_array_equal(lines[f"{k}:z"].get_xdata(), rec.t - rec.t[0])
    with pytest.raises(DmpctlError, match="no such recording"):
        figures.compare_figure([taught.directory / "nope.npz"])


@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG"), (".svg", b"<?xml"), (".pdf", b"%PDF")])
def test_figures_are_written_by_suffix_atomically(taught: TaskFile, tmp_path: Path, suffix: str, magic: bytes) -> None:
    fig = figures.compare_figure([taught.recording_path("left", "final")])
    path = figures.save_figure(fig, tmp_path / "sub" / f"figure{suffix}")
    assert path.read_bytes().startswith(magic)
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary file left


def test_unknown_figure_format_is_refused(tmp_path: Path) -> None:
    with pytest.raises(DmpctlError, match=r"\.png, \.svg or \.pdf"):
        figures.figure_format(tmp_path / "figure.jpg")


def test_cli_plot(taught: TaskFile, tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["plot", str(taught.path), "-o", str(tmp_path / "fig6.png")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "fig6.png").read_bytes().startswith(b"\x89PNG")
    result = runner.invoke(app, ["plot", str(taught.path), "--step", "cut"])
    assert result.exit_code == 0, result.output
    assert (taught.directory / "figures" / "right-cut.png").exists()
    recordings = [str(taught.recording_path("left", "final")), str(figures.execution_path(taught, "left", "final"))]
    result = runner.invoke(app, ["plot", *recordings, "-o", str(tmp_path / "both.svg")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "both.svg").exists()


def test_cli_plot_reports_what_is_missing(tmp_path: Path) -> None:
    task_file = copy_task(tmp_path)
    result = CliRunner().invoke(app, ["plot", str(task_file.path), "-o", str(tmp_path / "f.png")])
    assert result.exit_code == 2
    assert "dmpctl record" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "f.png").exists()
    result = CliRunner().invoke(app, ["plot", str(task_file.path), "-o", str(tmp_path / "f.gif")])
    assert result.exit_code == 2 and ".png, .svg or .pdf" in result.output
    result = CliRunner().invoke(app, ["plot", str(task_file.path), str(tmp_path / "x.npz")])
    assert result.exit_code == 2 and "not both" in result.output


def test_executions_of_another_run_directory(taught: TaskFile, tmp_path: Path) -> None:
    other = tmp_path / "elsewhere"
    moved = synthetic(taught, "left", "release", duration=1.0, source="executed", shift=0.05)
    save(moved, other / "left-release.npz", compress=False)
    with pytest.raises(DmpctlError, match="is not the folder of a dmpctl run"):
        figures.task_figure(taught, run=str(other))
    mark_run(other)
    assert figures.execution_path(taught, "left", "release", run=other) == other / "left-release.npz"
    assert figures.runs_directory(taught, "seed3") == taught.directory / "runs" / "seed3"
    lines = lines_by_gid(figures.task_figure(taught, run=str(other)))
    np.testing.assert_array_equal(lines["executed:left:release"].get_ydata(), stored(moved).tcp_pos[:, 0])
    assert "executed:left:final" not in lines  # that run has no other executions
    result = CliRunner().invoke(app, ["plot", str(taught.path), "--run", str(other), "-o", str(tmp_path / "f.svg")])
    assert result.exit_code == 0, result.output
