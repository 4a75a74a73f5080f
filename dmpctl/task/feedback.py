"""What a demonstration did, told to the teacher right after it is recorded (``dmpctl record``).

A demonstration that never lifted the box looks like a good one in its numbers alone: so after
each step, say which tracked objects moved, how far each rose, and where each ended in the step's
goal frame, and judge the task's checks that can be judged on this one demonstration (a check
``during`` this step: lifted, still; an object ``in_hand`` of this arm), warning when it fails.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from dmpctl.task.checks import Check, RunFacts, in_hand, lifted, still
from dmpctl.task.frames import WORLD, as_pose, gravity_aligned, to_frame
from dmpctl.task.loading import TaskFile
from dmpctl.task.recording import Recording
from dmpctl.task.schema import InHandCheck, LiftedCheck, StillCheck, Task

#: An object whose frame moved less than this over the demonstration is reported as still, m.
MOVED = 0.005


@dataclass(frozen=True)
class ObjectEffect:
    """One tracked object over a demonstration: how far its frame moved (start to end), how
    high it rose above its start at most, and where it ended in the step's goal frame."""

    name: str
    moved: float
    rose: float
    end_in_goal_frame: np.ndarray | None  # None: the object is the goal frame itself
    goal_frame: str = WORLD

    def __str__(self) -> str:
        if self.moved < MOVED and self.rose < MOVED:
            return f"{self.name}: still"
        text = f"{self.name}: moved {self.moved * 1e3:.0f} mm, rose {self.rose * 1e3:.0f} mm at most"
        if self.end_in_goal_frame is not None:
            x, y, z = self.end_in_goal_frame * 1e3
            text += f", ended at ({x:.0f}, {y:.0f}, {z:.0f}) mm in the {self.goal_frame} frame"
        return text


def object_effects(task: Task, recording: Recording) -> list[ObjectEffect]:
    """Every tracked object's :class:`ObjectEffect` (the goal frame as it was at the end)."""
    frame = task.step(recording.arm, recording.step).goal.frame
    effects = []
    for name in recording.object_names:
        poses = recording.object_pose(name)
        moved = float(np.linalg.norm(poses[-1, :3] - poses[0, :3]))
        rose = float(max(poses[:, 2].max() - poses[0, 2], 0.0))
        if frame == WORLD:
            end: np.ndarray | None = poses[-1, :3].copy()
        elif frame == name:
            end = None
        else:
            end = to_frame(as_pose(poses[-1]), gravity_aligned(as_pose(recording.object_pose(frame)[-1]))).position
        effects.append(ObjectEffect(name, moved, rose, end, frame))
    return effects


def demonstration_checks(task: Task, recording: Recording, demonstrations: Mapping[str, Recording] | None = None) -> list[Check]:
    """The task's checks that this demonstration alone can be judged by, judged on it:
    ``lifted`` and ``still`` during this step, ``in_hand`` of this arm (over this step)."""
    ref = f"{recording.arm}.{recording.step}"
    facts = RunFacts([recording], [], None, dict(demonstrations or {}), None)
    results = []
    for entry in task.checks or []:
        spec = entry.spec
        if isinstance(spec, LiftedCheck) and spec.during == ref:
            results.append(lifted(entry.title, spec, facts))
        elif isinstance(spec, StillCheck) and spec.during == [ref]:
            results.append(still(entry.title, spec, facts))
        elif isinstance(spec, InHandCheck) and spec.arm == recording.arm:
            results.append(in_hand(entry.title, spec.model_copy(update={"contact": False}), facts))
    return results


def report(task: Task, recording: Recording, demonstrations: Mapping[str, Recording] | None = None) -> list[str]:
    """The lines ``record`` prints after a step: the objects, then each applicable check
    (``warning:`` where the demonstration fails it)."""
    lines = [f"  {effect}" for effect in object_effects(task, recording)]
    for check in demonstration_checks(task, recording, demonstrations):
        prefix = "  check" if check.passed else "  warning: the demonstration fails"
        lines.append(f"{prefix} {check.name!r}: {check.detail}")
    return lines


def report_recorded(task_file: TaskFile, recording: Recording) -> list[str]:
    """:func:`report` with the demonstrations the checks compare with read from the task's
    recordings (those that exist)."""
    from dmpctl.task.checks import demonstrated_steps
    from dmpctl.task.recording import load

    demonstrations = {}
    for ref in demonstrated_steps(task_file.task.checks or []):
        path = task_file.recording_path(*ref.split(".", 1))
        if path.is_file():
            demonstrations[ref] = load(path)
    return report(task_file.task, recording, demonstrations)
