"""The command line answers fast and never imports the heavy libraries for --help."""

from __future__ import annotations

import subprocess
import sys
import time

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
        "heavy = [m for m in ('mujoco', 'pinocchio', 'rerun', 'matplotlib') if m in sys.modules]; "
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_help_is_fast() -> None:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "dmpctl.cli", "--help"], capture_output=True, check=True)
    # Generous bound for a noisy 2-core machine; typically ~0.15 s.
    assert time.perf_counter() - start < 1.5
