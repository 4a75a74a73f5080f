"""dmpctl learn: the fit table, one-line errors with exit 2, selection, Ctrl-C safety."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from test_learning import copy_task, record_all, synthetic_recording
from typer.testing import CliRunner

from dmpctl.cli import app
from dmpctl.task import primitives_file
from dmpctl.task.primitives_file import load, primitives_path
from dmpctl.task.recording import save


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture
def taught(tmp_path: Path):
    task_file = copy_task(tmp_path)
    record_all(task_file)
    return task_file


def test_learn_prints_the_fit_table_and_writes_every_step(taught) -> None:
    result = run("learn", taught.path)
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].split() == ["step", "frame", "demo", "s", "pos", "mm", "rot", "deg", "finger", "deg", "goal", "mm", "goal", "deg", "press", "N", "fit", "ms"]
    rows = {line.split()[0]: line.split() for line in lines[1:8]}
    assert set(rows) == {"left.grasp_eggplant", "left.place_on_board", "left.release", "left.final", "right.position_knife", "right.cut", "right.final"}
    assert rows["right.cut"][1] == "eggplant" and rows["right.position_knife"][1] == "board" and rows["left.final"][1] == "world"
    assert float(rows["left.grasp_eggplant"][3]) < 0.5  # position RMSE, mm
    assert "wrote 7 primitives file(s)" in lines[-1]
    for arm in ("left", "right"):
        for step in taught.task.steps(arm):
            load(primitives_path(taught, arm, step.name))


def test_learn_selects_an_arm_and_a_step(taught) -> None:
    result = run("learn", taught.path, "--arm", "right", "--step", "final")
    assert result.exit_code == 0, result.output
    rows = lambda out: [line.split()[0] for line in out.splitlines()[1:-1] if not line.startswith("? ")]  # noqa: E731  # not the footnote
    assert "? the recording holds no hand_wrench" in result.stdout  # the synthetic demonstrations: no forces to learn
    assert rows(result.stdout) == ["right.final"]
    assert primitives_path(taught, "right", "final").exists()
    assert not primitives_path(taught, "left", "final").exists()
    both = run("learn", taught.path, "--step", "final")
    assert rows(both.stdout) == ["left.final", "right.final"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--step", "cutt"), "--step 'cutt': no such step"),
        (("--arm", "middle"), "--arm 'middle': expected left or right"),
    ],
)
def test_bad_selection_is_one_line_and_exit_2(taught, args, message) -> None:
    result = run("learn", taught.path, *args)
    assert result.exit_code == 2
    assert result.stderr.count("\n") == 1 and result.stderr.startswith(f"error: {message}")
    assert "Traceback" not in result.output


def test_bad_recordings_are_named_one_line_each_and_nothing_is_written(taught) -> None:
    truncated = taught.recording_path("left", "release")
    truncated.write_bytes(truncated.read_bytes()[:5000])
    wrong = synthetic_recording(taught, "right", "cut")
    wrong.step = "position_knife"
    save(wrong, taught.recording_path("right", "cut"), compress=False)
    result = run("learn", taught.path)
    assert result.exit_code == 2
    lines = result.stderr.splitlines()
    assert len(lines) == 2
    assert lines[0].startswith(f"error: {truncated}: ") and ("truncated" in lines[0] or "corrupt" in lines[0])
    assert str(taught.recording_path("right", "cut")) in lines[1] and "expected step 'cut'" in lines[1]
    assert not (taught.directory / "primitives").exists()


def test_missing_task_file_is_one_line(tmp_path: Path) -> None:
    result = run("learn", tmp_path / "absent.yaml")
    assert result.exit_code == 2 and "no such task file" in result.stderr


def test_ctrl_c_leaves_no_half_written_file_and_the_next_learn_works(taught, monkeypatch: pytest.MonkeyPatch) -> None:
    assert run("learn", taught.path, "--step", "final").exit_code == 0
    path = primitives_path(taught, "left", "final")
    before = path.read_bytes()
    calls = []
    real_savez = primitives_file.np.savez

    def interrupted_midway(handle, **arrays):
        calls.append(1)
        if len(calls) == 3:  # the third file: interrupted while it is being written
            handle.write(b"PK\x03\x04 half a file")
            raise KeyboardInterrupt
        real_savez(handle, **arrays)

    monkeypatch.setattr(primitives_file.np, "savez", interrupted_midway)
    result = run("learn", taught.path)
    assert result.exit_code == 130 and "interrupted" in result.stderr
    monkeypatch.undo()
    folder = path.parent
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]  # no temporary left behind
    for file in folder.iterdir():
        load(file)  # every file there is complete
    assert path.read_bytes() == before  # left.final was not reached: untouched
    assert run("learn", taught.path).exit_code == 0
    assert len(list(folder.iterdir())) == 7


def test_learn_imports_no_simulator(taught) -> None:
    code = (
        "import sys; from typer.testing import CliRunner; from dmpctl.cli import app; "
        f"r = CliRunner().invoke(app, ['learn', {str(taught.path)!r}, '--step', 'final']); assert r.exit_code == 0, r.output; "
        "print(','.join(m for m in ('mujoco', 'pinocchio', 'rerun', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
