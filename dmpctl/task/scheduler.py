"""Which step each arm executes next: the order of both arms' steps, their repeats and waits.

Each arm runs its own steps in order, each ``repeat`` times in a row, or until a check holds
(``repeat: {until, max}``: the run reports after each complete execution whether the check holds,
and the step's remaining repeats are dropped once it does). A step with ``wait_for``
starts only once every named step of the other arm has finished all its repeats (complete
executions only: an interrupted one finishes nothing). No simulation here: the run loop asks
:meth:`StepScheduler.start` at each boundary and reports each end with :meth:`finish`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from dmpctl.robot.contract import SIDES

if TYPE_CHECKING:
    from dmpctl.task.schema import Task


@dataclass(frozen=True)
class PlannedExecution:
    """One execution of a step: the k-th of its ``repeats``; ``waited_from`` is when its arm
    began waiting for the other arm (None: it did not wait)."""

    arm: str
    step: str
    repeat: int  # 1-based
    repeats: int
    waited_from: float | None = None


@dataclass(frozen=True)
class StepOrder:
    """A step as the scheduler sees it: its name, how often it runs, which steps it waits for."""

    name: str
    repeat: int = 1  # at most, with ``until``
    wait_for: tuple[str, ...] = ()
    until: str | None = None  # the check that ends the repeats


class StepScheduler:
    """Both arms' queues of executions (``steps``: arm -> its steps in order)."""

    def __init__(self, steps: Mapping[str, Iterable[StepOrder]]) -> None:
        if len(steps) != 2:
            raise ValueError(f"two arms, got {list(steps)}")
        self.arms = tuple(steps)
        self._queue = {arm: [(s.name, k, s.repeat, tuple(s.wait_for)) for s in order for k in range(1, s.repeat + 1)]
                       for arm, order in steps.items()}
        self._running: dict[str, PlannedExecution | None] = dict.fromkeys(self.arms)
        self.finished: dict[str, set[str]] = {arm: set() for arm in self.arms}
        self._waiting_since: dict[str, float | None] = dict.fromkeys(self.arms)

    def other(self, arm: str) -> str:
        return self.arms[1 - self.arms.index(arm)]

    def running(self, arm: str) -> PlannedExecution | None:
        return self._running[arm]

    def start(self, arm: str, now: float) -> PlannedExecution | None:
        """The execution ``arm`` starts at ``now``, or None: it runs one already, has no step
        left, or its next step waits for the other arm (then ``now`` is when it began waiting)."""
        if self._running[arm] is not None or not self._queue[arm]:
            return None
        name, k, repeats, waits = self._queue[arm][0]
        if not all(w in self.finished[self.other(arm)] for w in waits):
            if self._waiting_since[arm] is None:
                self._waiting_since[arm] = now
            return None
        self._queue[arm].pop(0)
        execution = PlannedExecution(arm, name, k, repeats, self._waiting_since[arm])
        self._waiting_since[arm] = None
        self._running[arm] = execution
        return execution

    def finish(self, arm: str, complete: bool, satisfied: bool = False) -> PlannedExecution:
        """The running execution of ``arm`` ended (``complete``: it ran to its last sample;
        ``satisfied``: the check its step repeats until holds now, so its other repeats go)."""
        execution = self._running[arm]
        if execution is None:
            raise ValueError(f"the {arm} arm runs no execution")
        self._running[arm] = None
        if complete and satisfied:
            queue = self._queue[arm]
            while queue and queue[0][0] == execution.step and queue[0][1] > execution.repeat:
                queue.pop(0)
        if complete and (satisfied or execution.repeat == execution.repeats):
            self.finished[arm].add(execution.step)
        return execution

    def arm_done(self, arm: str) -> bool:
        return self._running[arm] is None and not self._queue[arm]

    @property
    def done(self) -> bool:
        """Every arm has executed its last step."""
        return all(self.arm_done(arm) for arm in self.arms)

    @property
    def stuck(self) -> bool:
        """No arm runs anything, steps are left, and none can start: they wait forever."""
        return (all(self._running[a] is None for a in self.arms) and not self.done
                and all(not self._queue[a] or not all(w in self.finished[self.other(a)] for w in self._queue[a][0][3])
                        for a in self.arms))


def step_orders(task: Task) -> dict[str, list[StepOrder]]:
    """Each arm's steps as the scheduler runs them."""
    return {side: [StepOrder(step.name, step.repeats, tuple(step.wait_for), step.until) for step in task.steps(side)]
            for side in SIDES}


def completion_order(steps: Mapping[str, Sequence[StepOrder]]) -> list[tuple[str, str]]:
    """Every (arm, step) once, in the order they complete when one step runs at a time: each
    after its arm's previous step and after the steps it waits for; the arm that ran last goes
    on while its next step may start (the first arm first), else the other arm. This is the
    teaching order (the knife is lifted out of the cut before the left hand lets go of the
    eggplant) and the order of the paper's step letters. Waits that deadlock are a ValueError
    (task files refuse them)."""
    arms = tuple(steps)
    other = {arms[0]: arms[1], arms[1]: arms[0]}
    done: set[tuple[str, str]] = set()
    order: list[tuple[str, str]] = []
    position = dict.fromkeys(arms, 0)
    current = arms[0]
    while any(position[a] < len(steps[a]) for a in arms):
        for side in (current, other[current]):
            if position[side] < len(steps[side]):
                step = steps[side][position[side]]
                if all((other[side], w) in done for w in step.wait_for):
                    order.append((side, step.name))
                    done.add((side, step.name))
                    position[side] += 1
                    current = side
                    break
        else:
            raise ValueError("the steps' waits cannot be satisfied")
    return order
