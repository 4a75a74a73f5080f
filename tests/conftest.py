"""Shared test fixtures: where the read-only ../shared material lives (tests skip without it)."""

from __future__ import annotations

import os
from pathlib import Path

import shutil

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


@pytest.fixture(scope="module")
def task_copy(tmp_path_factory) -> Path:
    """The shipped task, its recordings and primitives in a scratch folder (runs go there)."""
    task = REPO_ROOT / "tasks" / "cut_eggplant.yaml"
    recordings = REPO_ROOT / "tasks" / "cut_eggplant" / "recordings"
    if not recordings.is_dir():
        pytest.skip("no shipped recordings")
    root = tmp_path_factory.mktemp("task")
    shutil.copy(task, root / task.name)
    shutil.copytree(recordings, root / "cut_eggplant" / "recordings")
    primitives = REPO_ROOT / "tasks" / "cut_eggplant" / "primitives"
    if primitives.is_dir():
        shutil.copytree(primitives, root / "cut_eggplant" / "primitives")  # stale ones are learned again
    return root / task.name
