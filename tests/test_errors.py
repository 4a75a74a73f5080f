"""Errors a caller can catch by kind, each a DmpctlError (the CLI's one-line message, exit 2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dmpctl import errors
from dmpctl.sim import SimulationDiverged as SimDiverged
from dmpctl.task.loading import load_task


def test_every_kind_is_a_dmpctl_error_and_the_kinds_are_distinct() -> None:
    kinds = [errors.TaskFileError, errors.DataFileError, errors.UsageError, errors.OutputError,
             errors.PlacementRefused, errors.SafetyStop, errors.SimulationDiverged]
    assert all(issubclass(kind, errors.DmpctlError) for kind in kinds)
    assert not any(issubclass(a, b) for a in kinds for b in kinds if a is not b)
    assert SimDiverged is errors.SimulationDiverged  # the simulation raises the one kind


def test_a_task_file_mistake_is_a_task_file_error(tmp_path: Path) -> None:
    path = tmp_path / "task.yaml"
    path.write_text("version: 1\nname: x\n")
    with pytest.raises(errors.TaskFileError, match="task.yaml:1: .*missing required key 'scene'"):
        load_task(path)


def test_a_bad_data_file_is_a_data_file_error(tmp_path: Path) -> None:
    from dmpctl.fileio import read_bytes

    with pytest.raises(errors.DataFileError, match="is a directory"):
        read_bytes(tmp_path, "recording", 2**20)


def test_an_unreachable_placement_and_a_bad_option_are_told_apart(task_copy: Path) -> None:
    from dmpctl.task.execution import run_task

    task_file = load_task(task_copy)
    with pytest.raises(errors.PlacementRefused, match="out of the left arm's reach"):
        run_task(task_file, place=["board=0.80,-0.35,0deg"])
    with pytest.raises(errors.UsageError, match="unknown object 'egg'"):
        run_task(task_file, place=["egg=0.5,0.2"])


def test_a_blow_up_is_a_simulation_diverged_error() -> None:
    from dmpctl.sim import Simulation

    sim = Simulation.load()
    sim.data.qvel[0] = np.nan
    with pytest.raises(errors.SimulationDiverged, match="diverged"):
        sim.step()
