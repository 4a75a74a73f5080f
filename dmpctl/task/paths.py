"""Where a task's files live: the one place that knows the layout.

Next to a task file ``DIR/NAME.yaml`` its working data live in ``DIR/NAME/``:
``primitives/ARM-STEP.npz`` (learned steps), ``runs/RUN/`` (a run's executed recordings
``ARM-STEP[-k].npz`` and ``run.json``; ``latest`` by default) and ``figures/``. The
demonstrations, ``ARM-STEP.npz``, live where the task file's ``recordings:`` says (the shipped
tasks: ``recordings/NAME/`` at the project's top, beside ``tasks/``), else in
``DIR/NAME/recordings/`` (the version-1 layout).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

LATEST_RUN = "latest"


def execution_file(directory: Path, arm: str, step: str, repeat: int = 1) -> Path:
    """``ARM-STEP[-k].npz`` inside a run's ``directory`` (``repeat`` counts from 1)."""
    if repeat < 1:
        raise ValueError(f"repeat counts from 1, got {repeat}")
    suffix = "" if repeat == 1 else f"-{repeat}"
    return directory / f"{arm}-{step}{suffix}.npz"


@dataclass(frozen=True)
class TaskPaths:
    """The files of the task named ``name`` whose task file is ``task_path``."""

    task_path: Path
    name: str
    recordings_folder: str | None = None  # the task file's ``recordings:``, relative to it

    @property
    def data(self) -> Path:
        """``<task dir>/<task name>/``: everything below is the task's."""
        return self.task_path.parent / self.name

    @property
    def recordings(self) -> Path:
        if self.recordings_folder is not None:
            return self.task_path.parent / self.recordings_folder
        return self.data / "recordings"

    @property
    def primitives(self) -> Path:
        return self.data / "primitives"

    @property
    def figures(self) -> Path:
        return self.data / "figures"

    def recording(self, arm: str, step: str) -> Path:
        return self.recordings / f"{arm}-{step}.npz"

    def primitive(self, arm: str, step: str) -> Path:
        return self.primitives / f"{arm}-{step}.npz"

    def run(self, run: str | Path = LATEST_RUN) -> Path:
        """The folder of one run: ``runs/<run>/``, or ``run`` itself when it is a path (a ``Path``,
        or a string with a ``/``: ``run --out DIR``)."""
        if isinstance(run, Path) or "/" in run or os.sep in run:
            return Path(run)
        return self.data / "runs" / run

    def execution(self, arm: str, step: str, repeat: int = 1, run: str | Path = LATEST_RUN) -> Path:
        """Where ``dmpctl run`` saves the executed recording of a step (``repeat`` counts from 1)."""
        return execution_file(self.run(run), arm, step, repeat)
