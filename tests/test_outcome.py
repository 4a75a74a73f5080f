"""The outcome detector on recordings made for the purpose: it passes a good run and fails each way a run can fail."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dmpctl.task.runlog import ExecutionLog, RunStop
from dmpctl.task.outcome import PhysicsAtEnd, evaluate
from dmpctl.task.recording import Recording

N = 200
NAMES = ("eggplant", "board", "knife")
YAW = np.array([np.sqrt(0.5), 0.0, 0.0, -np.sqrt(0.5)])  # the eggplant lies along -y
UP = np.array([1.0, 0.0, 0.0, 0.0])
BOARD = np.array([0.55, -0.05, 0.76, *UP])


def recording(arm: str, step: str, tcp: np.ndarray, eggplant: np.ndarray, knife: np.ndarray | None = None) -> Recording:
    """A recording whose TCP and eggplant follow the given (N, 3) paths; board still, knife 5 cm under the TCP."""
    objects = np.zeros((N, 3, 7))
    objects[:, 0, :3], objects[:, 0, 3:] = eggplant, YAW
    objects[:, 1] = BOARD
    objects[:, 2, :3] = tcp - [0, 0, 0.05] if knife is None else knife
    objects[:, 2, 3:] = UP
    return Recording(task="cut_eggplant", step=step, arm=arm, t=np.arange(N) / 1000.0, arm_q=np.zeros((N, 7)),
                     hand_q=np.zeros((N, 15)), tcp_pos=tcp, tcp_quat=np.tile(UP, (N, 1)), objects=objects,
                     object_names=NAMES, rate_hz=1000.0, source="executed")


def line(a, b) -> np.ndarray:
    return np.linspace(a, b, N)


def good_run() -> tuple[list[Recording], list[ExecutionLog], Recording]:
    table = [0.50, 0.20, 0.772]
    on_board = [0.56, 0.02, 0.792]
    lift = np.concatenate([line(table, [0.50, 0.20, 0.85])[: N // 2], line([0.50, 0.20, 0.85], on_board)[N // 2:]])
    place = recording("left", "place_on_board", lift + [0, 0, 0.03], lift)
    hold = line(on_board, on_board)
    cuts = [recording("right", "cut", line([0.5, -0.1, 0.85], [0.5, -0.1, 0.80]), hold) for _ in range(3)]
    finals = [recording("right", "final", line([0.5, -0.1, 0.85], [0.55, -0.25, 0.95]), hold),
              recording("left", "final", line([0.5, 0.1, 0.85], [0.55, 0.25, 0.95]), hold)]
    logs = [ExecutionLog(arm, "final", 1, 1, 0.0, 1.0, None, [0, 0, 0], [1, 0, 0, 0], 1.0, 0.5) for arm in ("right", "left")]
    demo = recording("left", "place_on_board", lift + [0, 0, 0.03], lift, )
    demo = dataclasses.replace(demo, source="simulated")
    return [place, *cuts, *finals], logs, demo


THROUGH = PhysicsAtEnd(cut_depth=0.040, cut_through=True, halves_part=True, tool_contact=True)


def check(outcome, name):
    return next(c for c in outcome.checks if c.name == name)


def test_a_good_run_succeeds() -> None:
    recordings, logs, demo = good_run()
    outcome = evaluate(recordings, logs, None, THROUGH, demo)
    assert outcome.succeeded, outcome.table()
    assert "task succeeded" in outcome.table()


def test_eggplant_not_lifted_fails() -> None:
    recordings, logs, demo = good_run()
    place = recordings[0]
    objects = place.objects.copy()
    objects[:, 0, :3] = [0.50, 0.20, 0.772]  # the hand goes up and over, the eggplant stays on the table
    recordings[0] = dataclasses.replace(place, objects=objects)
    outcome = evaluate(recordings, logs, None, THROUGH, demo)
    assert not outcome.succeeded
    assert not check(outcome, "grasped and lifted").passed
    assert "rose 0 mm" in check(outcome, "grasped and lifted").detail
    assert not check(outcome, "placed on the board").passed


def test_eggplant_slipping_in_the_hand_fails_the_grasp() -> None:
    recordings, logs, demo = good_run()
    place = recordings[0]
    objects = place.objects.copy()
    objects[:, 0, 2] = np.minimum(objects[:, 0, 2], 0.772 + 0.035)  # rises a little, then stays
    tcp = place.tcp_pos + np.linspace([0, 0, 0], [0, 0, 0.05], N)  # the hand rises on without it
    recordings[0] = dataclasses.replace(place, objects=objects, tcp_pos=tcp)
    grasp = check(evaluate(recordings, logs, None, THROUGH, demo), "grasped and lifted")
    assert not grasp.passed and "relative to the hand" in grasp.detail


def test_eggplant_moving_during_the_cut_fails() -> None:
    recordings, logs, demo = good_run()
    cut = recordings[2]
    objects = cut.objects.copy()
    objects[:, 0, 1] += np.linspace(0, 0.03, N)  # pushed 3 cm across the board by the knife
    recordings[2] = dataclasses.replace(cut, objects=objects)
    outcome = evaluate(recordings, logs, None, THROUGH, demo)
    held = check(outcome, "held still during the cut")
    assert not held.passed and "moved 30.0 mm" in held.detail
    assert check(outcome, "placed on the board").passed


def test_placed_off_target_fails() -> None:
    recordings, logs, demo = good_run()
    objects = demo.objects.copy()
    objects[-1, 0, 0] += 0.05
    outcome = evaluate(recordings, logs, None, THROUGH, dataclasses.replace(demo, objects=objects))
    assert not check(outcome, "placed on the board").passed


@pytest.mark.parametrize(
    "physics",
    [PhysicsAtEnd(0.02, False, False, True), PhysicsAtEnd(0.044, True, False, True)],
    ids=["not-through", "model-through-but-halves-stay"],
)
def test_not_cut_through_fails(physics) -> None:
    recordings, logs, demo = good_run()
    outcome = evaluate(recordings, logs, None, physics, demo)
    assert not check(outcome, "cut through").passed and not outcome.succeeded


def test_knife_lost_fails() -> None:
    recordings, logs, demo = good_run()
    last = recordings[-2]  # right.final
    objects = last.objects.copy()
    objects[-1, 2, :3] = [0.6, -0.3, 0.76]  # dropped on the table
    recordings[-2] = dataclasses.replace(last, objects=objects)
    assert not check(evaluate(recordings, logs, None, THROUGH, demo), "knife still in hand").passed
    no_contact = dataclasses.replace(THROUGH, tool_contact=False)
    recordings, logs, demo = good_run()
    assert not check(evaluate(recordings, logs, None, no_contact, demo), "knife still in hand").passed


def test_final_posture_missed_and_safety_stop_fail() -> None:
    recordings, logs, demo = good_run()
    logs[1].goal_error_mm = 45.0
    stop = RunStop("left", 12.3, "tracking error 120 mm beyond 100 mm")
    outcome = evaluate(recordings, logs, stop, THROUGH, demo)
    assert not check(outcome, "arms at the final posture").passed
    safety = check(outcome, "no safety stop")
    assert not safety.passed and safety.detail == "the left arm stopped at t = 12.300 s: tracking error 120 mm beyond 100 mm"
    outcome = evaluate(recordings, logs[:1], None, THROUGH, demo)
    assert "left arm did not reach its final step" in check(outcome, "arms at the final posture").detail


def test_missing_steps_fail() -> None:
    outcome = evaluate([], [], None, THROUGH, None)
    assert not outcome.succeeded
    assert sum(not c.passed for c in outcome.checks) == 5


def test_held_still_needs_the_eggplant_on_the_board() -> None:
    recordings, logs, demo = good_run()
    for k in (1, 2, 3):  # during the cut the eggplant lies still, but on the table
        objects = recordings[k].objects.copy()
        objects[:, 0, :3] = [0.50, 0.20, 0.772]
        recordings[k] = dataclasses.replace(recordings[k], objects=objects)
    held = check(evaluate(recordings, logs, None, THROUGH, demo), "held still during the cut")
    assert not held.passed and held.detail.startswith("the eggplant is not on the board")


def test_eggplant_turning_with_the_hand_is_no_slip() -> None:
    """The hand turns 45° about the vertical while it carries (back to the board's heading) and
    the eggplant turns with it: held, although its offset from the TCP turned in the world."""
    recordings, logs, demo = good_run()
    place = recordings[0]
    angle = np.linspace(0.0, np.radians(45.0), N)
    tcp_quat = np.stack([np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)], axis=1)
    grip = np.array([0.12, 0.0, -0.03])  # its frame 12 cm ahead of the TCP, 3 cm under it: 47 mm turned at the top
    turned = np.stack([np.cos(angle) * grip[0] - np.sin(angle) * grip[1],
                       np.sin(angle) * grip[0] + np.cos(angle) * grip[1], np.full(N, grip[2])], axis=1)
    objects = place.objects.copy()
    objects[:, 0, :3] = place.tcp_pos + turned
    recordings[0] = dataclasses.replace(place, objects=objects, tcp_quat=tcp_quat)
    grasp = check(evaluate(recordings, logs, None, THROUGH, demo), "grasped and lifted")
    assert grasp.passed, grasp.detail
    assert "moved 0 mm relative to the hand" in grasp.detail
