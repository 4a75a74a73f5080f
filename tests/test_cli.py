"""The command line never imports the heavy libraries for --help."""

from __future__ import annotations

import subprocess
import sys

from typer.testing import CliRunner

from dmpctl.cli import app


def test_help_lists_commands() -> None:
    result = CliRunner().invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "version" in result.output


def test_help_does_not_import_heavy_libraries() -> None:
    code = (
        "import sys; from typer.testing import CliRunner; from dmpctl.cli import app; "
        "CliRunner().invoke(app, ['--help']); "
        "heavy = [m for m in ('mujoco', 'pinocchio', 'rerun', 'matplotlib', 'numba') if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_help_runs_as_a_module() -> None:
    # No timing assertion (a loaded CI machine makes them flaky); the heavy-import test above is
    # what keeps --help fast.
    out = subprocess.run([sys.executable, "-m", "dmpctl.cli", "--help"], capture_output=True, text=True, check=True)
    assert "validate" in out.stdout and "import" in out.stdout


def test_commands_run_openblas_single_threaded_unless_the_user_says_otherwise(monkeypatch):
    import os

    from dmpctl.cli import single_threaded_blas

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    single_threaded_blas()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "4")
    single_threaded_blas()
    assert os.environ["OPENBLAS_NUM_THREADS"] == "4"


def test_run_helps_example_placement_is_accepted(task_copy) -> None:
    """The placement `dmpctl run --help` shows is one the task runs from (not refused)."""
    import re

    from dmpctl.task.execution import run_directory
    from dmpctl.task.loading import load_task
    from dmpctl.task.placement import parse_placements, prepare
    from dmpctl.task.staleness import load_learned
    from dmpctl.task.teaching import initial_simulation

    result = CliRunner().invoke(app, ["run", "--help"])
    text = " ".join(re.sub(r"[│╭╮╰╯─]", " ", result.output).split())  # the help's table borders out
    example = re.search(r"e\.g\.\s+(\S+=\S+)", text).group(1)
    task_file = load_task(task_copy)
    learned, _ = load_learned(task_file)
    sim, _ = initial_simulation(task_file)
    prepare(task_file, learned, sim, parse_placements([example], task_file.task))  # raises when refused
    assert run_directory(task_file).name == "latest"
