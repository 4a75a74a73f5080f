"""Shared test fixtures: where the read-only ../shared material lives (tests skip without it), copies of
the shipped task as the project lays it out, and the one whole run of it the tests share."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

# MuJoCo reads MUJOCO_GL once, when it is first imported; the CLI chooses it before importing
# MuJoCo, but in-process CLI tests run after other tests imported it: choose headless EGL up front.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")


def shared_dir() -> Path | None:
    """The project's read-only ``shared/`` folder (``$DMPCTL_SHARED`` or ``../shared``), if present."""
    candidate = Path(os.environ.get("DMPCTL_SHARED", REPO_ROOT.parent / "shared"))
    return candidate if candidate.is_dir() else None


@pytest.fixture
def shared() -> Path:
    """The shared folder; the test is skipped cleanly where it is absent."""
    path = shared_dir()
    if path is None:
        pytest.skip("../shared is not present on this machine")
    return path


SHIPPED_TASK = REPO_ROOT / "tasks" / "cut_eggplant.yaml"
SHIPPED_RECORDINGS = REPO_ROOT / "recordings" / "cut_eggplant"
SHIPPED_PRIMITIVES = REPO_ROOT / "tasks" / "cut_eggplant" / "primitives"


def shipped_task_here(directory: Path) -> Path:
    """The shipped task file alone in ``directory``, with its data beside it (the version-1
    layout: ``directory/cut_eggplant/recordings``), for tests that write their own recordings."""
    text = SHIPPED_TASK.read_text()
    line = next(line for line in text.splitlines(keepends=True) if line.startswith("recordings:"))
    path = directory / SHIPPED_TASK.name
    path.write_text(text.replace(line, "", 1))
    return path


def copy_shipped_task(root: Path, recordings: bool = True, primitives: bool = True) -> Path:
    """The shipped task laid out as in the project (``root/tasks/cut_eggplant.yaml``, its
    demonstrations in ``root/recordings/cut_eggplant/``, its primitives in
    ``root/tasks/cut_eggplant/primitives/``); returns the task file's path."""
    tasks = root / "tasks"
    tasks.mkdir(parents=True, exist_ok=True)
    shutil.copy(SHIPPED_TASK, tasks / SHIPPED_TASK.name)
    (root / "recordings").mkdir(exist_ok=True)
    if recordings:
        shutil.copytree(SHIPPED_RECORDINGS, root / "recordings" / "cut_eggplant")
    else:
        (root / "recordings" / "cut_eggplant").mkdir()
    if primitives and SHIPPED_PRIMITIVES.is_dir():
        shutil.copytree(SHIPPED_PRIMITIVES, tasks / "cut_eggplant" / "primitives")
    return tasks / SHIPPED_TASK.name


@pytest.fixture(scope="module")
def task_copy(tmp_path_factory) -> Path:
    """The shipped task, its recordings and primitives in a scratch folder (runs go there)."""
    if not SHIPPED_RECORDINGS.is_dir():
        pytest.skip("no shipped recordings")
    return copy_shipped_task(tmp_path_factory.mktemp("task"))


@dataclass
class ShippedRun:
    """The one whole run of the shipped task that every test reading a run shares."""

    task: Path
    completed: subprocess.CompletedProcess
    directory: Path  # the run folder (runs/latest)
    summary: dict  # its run.json
    rrd: Path
    snapshots: Path

    @property
    def output(self) -> str:
        return self.completed.stdout + self.completed.stderr


@pytest.fixture(scope="session")
def shipped_run(tmp_path_factory) -> ShippedRun:
    """`dmpctl run` of the shipped task at its speed (2x) with --rrd and --snapshots, through the
    CLI in a child process, in a copy of the task: run once for the whole session."""
    if not SHIPPED_RECORDINGS.is_dir():
        pytest.skip("no shipped recordings")
    pytest.importorskip("rerun")
    pytest.importorskip("imageio")
    task = copy_shipped_task(tmp_path_factory.mktemp("shipped_run"))
    root = task.parent
    rrd, snapshots = root / "run.rrd", root / "pictures"
    completed = subprocess.run(
        [sys.executable, "-m", "dmpctl.cli", "run", str(task), "--rrd", str(rrd), "--snapshots", str(snapshots)],
        capture_output=True, text=True, cwd=REPO_ROOT, timeout=900,
    )
    directory = root / "cut_eggplant" / "runs" / "latest"
    assert (directory / "run.json").exists(), completed.stdout + completed.stderr
    return ShippedRun(task, completed, directory, json.loads((directory / "run.json").read_text()), rrd, snapshots)


# --------------------------------------------------------------------------------------------
# Parallel runs (pytest-xdist, ``-n auto``): the tests that read the one shared run stay on one
# worker, so that run is made once, and so do a module's tests that share a module-scoped fixture
# (a recorded task, a rendered scene); the fuzzing table is rebuilt from the tests' reports, which
# reach the controlling process whatever worker ran them.

FUZZ_PROPERTY = "dmpctl-fuzz"
_FUZZ_OUTCOMES: list[dict] = []


def pytest_collection_modifyitems(config, items):
    for item in items:
        names = getattr(item, "fixturenames", ())
        if "shipped_run" in names:
            item.add_marker(pytest.mark.xdist_group("shipped_run"))
            continue
        definitions = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
        if any(defs and defs[-1].scope == "module" for defs in definitions.values()):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
    if getattr(config.option, "numprocesses", None):
        # whole task runs first, so no long test starts last on one worker while the other idles
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def pytest_runtest_logreport(report):
    if report.when != "call":
        return
    _FUZZ_OUTCOMES.extend(value for name, value in report.user_properties if name == FUZZ_PROPERTY)


def pytest_terminal_summary(terminalreporter):
    if not _FUZZ_OUTCOMES:
        return
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import fuzzing

    terminalreporter.section("dmpctl fuzzing")
    for line in fuzzing.Report.from_properties(_FUZZ_OUTCOMES).summary_lines():
        terminalreporter.write_line(line)
