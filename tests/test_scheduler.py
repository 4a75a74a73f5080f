"""The step scheduler without a simulation: order, repeats, waits, interrupted executions."""

from __future__ import annotations

import pytest

from dmpctl.task.scheduler import StepOrder, StepScheduler


def shipped_like() -> StepScheduler:
    """The cutting task's shape: the cut waits for the place, the knife's last step for the release."""
    return StepScheduler({
        "left": [StepOrder("grasp"), StepOrder("place"), StepOrder("release", wait_for=("cut",)), StepOrder("final")],
        "right": [StepOrder("position"), StepOrder("cut", repeat=3, wait_for=("place",)), StepOrder("final")],
    })


def drive(scheduler: StepScheduler, ends: dict[str, list[float]]) -> list[tuple[float, str, str, int, float | None]]:
    """Run the scheduler as the run loop does, each execution of an arm lasting the next of its
    ``ends`` durations: (start, arm, step, repeat, waited_from) in the order executions start."""
    now, started, finishing = 0.0, [], {}
    durations = {arm: list(values) for arm, values in ends.items()}
    while not scheduler.done:
        for arm in scheduler.arms:
            execution = scheduler.start(arm, now)
            if execution is not None:
                started.append((now, arm, execution.step, execution.repeat, execution.waited_from))
                finishing[arm] = now + durations[arm].pop(0)
        assert finishing, "stuck: " + str(scheduler.finished)
        arm, now = min(finishing.items(), key=lambda item: (item[1], item[0]))
        del finishing[arm]
        scheduler.finish(arm, complete=True)
    return started


def test_each_arm_runs_its_steps_in_order_and_waits_for_the_other() -> None:
    started = drive(shipped_like(), {"left": [2.0, 3.0, 1.0, 1.0], "right": [1.0, 0.5, 0.5, 0.5, 1.0]})
    assert started == [
        (0.0, "left", "grasp", 1, None),
        (0.0, "right", "position", 1, None),
        (2.0, "left", "place", 1, None),
        (5.0, "right", "cut", 1, 1.0),  # waited from the end of position (1 s) to the end of place (5 s)
        (5.5, "right", "cut", 2, None),
        (6.0, "right", "cut", 3, None),
        (6.5, "left", "release", 1, 5.0),  # the cut is finished only after its third stroke
        (6.5, "right", "final", 1, None),
        (7.5, "left", "final", 1, None),
    ]


def test_a_step_waits_until_every_repeat_of_the_awaited_step_is_done() -> None:
    scheduler = StepScheduler({"left": [StepOrder("a", repeat=2)], "right": [StepOrder("b", wait_for=("a",))]})
    assert scheduler.start("left", 0.0).repeat == 1
    assert scheduler.start("right", 0.0) is None
    scheduler.finish("left", complete=True)
    assert scheduler.start("right", 1.0) is None  # one of two repeats done
    assert scheduler.start("left", 1.0).repeat == 2
    scheduler.finish("left", complete=True)
    b = scheduler.start("right", 2.0)
    assert (b.step, b.waited_from) == ("b", 0.0)


def test_an_interrupted_execution_finishes_nothing() -> None:
    scheduler = StepScheduler({"left": [StepOrder("a")], "right": [StepOrder("b", wait_for=("a",))]})
    scheduler.start("left", 0.0)
    scheduler.finish("left", complete=False)
    assert "a" not in scheduler.finished["left"]
    assert scheduler.start("right", 1.0) is None and scheduler.stuck


def test_repeats_report_their_count_and_only_the_first_its_wait() -> None:
    scheduler = StepScheduler({"left": [StepOrder("x")], "right": [StepOrder("y", repeat=3, wait_for=("x",))]})
    scheduler.start("left", 0.0)
    assert scheduler.start("right", 0.0) is None
    scheduler.finish("left", complete=True)
    seen = []
    for now in (1.0, 2.0, 3.0):
        execution = scheduler.start("right", now)
        seen.append((execution.repeat, execution.repeats, execution.waited_from))
        assert scheduler.start("right", now) is None  # one execution at a time
        scheduler.finish("right", complete=True)
    assert seen == [(1, 3, 0.0), (2, 3, None), (3, 3, None)]
    assert scheduler.done and not scheduler.stuck


def test_an_arm_without_steps_is_done_from_the_start() -> None:
    scheduler = StepScheduler({"left": [], "right": [StepOrder("only")]})
    assert scheduler.arm_done("left") and not scheduler.done
    assert scheduler.start("left", 0.0) is None
    scheduler.start("right", 0.0)
    scheduler.finish("right", complete=True)
    assert scheduler.done


def test_finishing_an_arm_that_runs_nothing_is_a_mistake() -> None:
    with pytest.raises(ValueError, match="runs no execution"):
        shipped_like().finish("left", complete=True)
