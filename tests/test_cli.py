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
