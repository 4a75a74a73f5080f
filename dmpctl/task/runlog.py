"""What a run did, step by step: the facts that the outcome judges and the commands print."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

StopKind = Literal["safety", "diverged", "deadline"]


@dataclass
class ExecutionLog:
    """One execution of a step: when it ran (simulated s) and how close it ended to its goal."""

    arm: str
    step: str
    repeat: int  # 1-based
    repeats: int
    start: float
    end: float
    waited_from: float | None  # when the arm began waiting for the other arm (None: no wait)
    goal_position: list[float]
    goal_quaternion: list[float]
    goal_error_mm: float = float("nan")
    goal_error_deg: float = float("nan")
    path: str | None = None
    #: for a step repeated until a check holds: the check's name, whether it held after this
    #: execution and what it measured (None: a fixed count)
    until: dict | None = None
    #: the step repeats until a check holds (labelled so even when an execution is interrupted
    #: before its check is judged)
    repeats_until: bool = False
    #: how often the rest of the execution was replanned while it ran (a goal that follows its
    #: object, a tool that moved in the hand), and the largest moves it replanned for
    replans: int = 0
    largest_moves: dict | None = None  # object_mm, object_deg (a following goal); tool_mm, tool_deg (a tool step)
    #: how hard the hand ended pressing (N, its contact force held at the end, as ``learn``'s
    #: ``press N``; None: not measured): a step that presses ends short of its goal
    press_n: float | None = None
    #: when the goal stopped following its object, and which (the hand touched it; None: it never did)
    follow_ended: dict | None = None  # time (simulated s), object (the goal's frame)

    def replanning(self) -> str:
        """The replannings and the end of following, in words ('' when there were none)."""
        parts = []
        if self.replans:
            moves = self.largest_moves or {}
            what = [f"{label} by up to {moves[mm]:.1f} mm / {moves[deg]:.1f}°"
                    for label, mm, deg in (("its goal's object had moved", "object_mm", "object_deg"),
                                           ("the tool had moved in the hand", "tool_mm", "tool_deg"))
                    if moves.get(mm, 0.0) or moves.get(deg, 0.0)]
            parts.append(f"replanned {self.replans}x, each time {' and '.join(what)}")
        if self.follow_ended is not None:
            ended = self.follow_ended
            parts.append(f"its goal follows the {ended['object']} no more from {ended['time']:.3f} s (the hand touches it)")
        return "; ".join(parts)

    @property
    def label(self) -> str:
        if self.repeats_until or self.until is not None:
            return f"{self.arm}.{self.step} [{self.repeat}, at most {self.repeats}]"
        return f"{self.arm}.{self.step}" + (f" [{self.repeat}/{self.repeats}]" if self.repeats > 1 else "")


@dataclass
class RunStop:
    """Why a run ended early: a safety stop of an arm, a physics blow-up, or the deadline."""

    arm: str | None
    time: float
    reason: str
    kind: StopKind = "safety"

    def __str__(self) -> str:
        who = f"the {self.arm} arm" if self.arm else "the simulation"
        return f"{who} stopped at t = {self.time:.3f} s: {self.reason}"


def format_executions(executions: Sequence[ExecutionLog]) -> str:
    """What happened, step by step: start and end (simulated s), waits, goal error at the end."""
    lines = [f"{'step':<26} {'start s':>8} {'end s':>8} {'waited s':>9} {'goal mm':>8} {'goal deg':>8}"]
    for e in executions:
        waited = "" if e.waited_from is None else f"{e.start - e.waited_from:.3f}"
        lines.append(f"{e.label:<26} {e.start:8.3f} {e.end:8.3f} {waited:>9} {e.goal_error_mm:8.1f} {e.goal_error_deg:8.1f}")
    lines += [f"{name}: {text}" for name, text in repeated_until(executions).items()]
    return "\n".join(lines)


def repeated_until(executions: Sequence[ExecutionLog]) -> dict[str, str]:
    """Per step repeated until a check holds: how many executions it took, in words."""
    last: dict[str, ExecutionLog] = {}
    for e in executions:
        if e.until is not None:
            last[f"{e.arm}.{e.step}"] = e
    return {name: (f"{e.repeat} execution(s) until '{e.until['check']}' held" if e.until["held"]  # type: ignore[index]
                   else f"'{e.until['check']}' did not hold after {e.repeat} execution(s) (at most {e.repeats})")  # type: ignore[index]
            for name, e in last.items()}

