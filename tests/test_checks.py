"""The checks vocabulary on recordings made for the purpose: each kind passes a good run, fails
each way a run can fail, and each limit of the shipped task file holds at its boundary (a limit
loosened in the YAML, or in the code, fails a test here)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from dmpctl.task import checks as C
from dmpctl.task.loading import load_task
from dmpctl.task.recording import Recording
from dmpctl.task.runlog import ExecutionLog, RunStop
from dmpctl.task.schema import CheckEntry

REPO = Path(__file__).resolve().parents[1]
N = 200
NAMES = ("eggplant", "board", "knife")
YAW = np.array([np.sqrt(0.5), 0.0, 0.0, -np.sqrt(0.5)])  # the eggplant lies along -y
UP = np.array([1.0, 0.0, 0.0, 0.0])
BOARD = np.array([0.55, -0.05, 0.76, *UP])
TABLE = np.array([0.50, 0.20, 0.772])
ON_BOARD = np.array([0.56, 0.02, 0.792])


@pytest.fixture(scope="module")
def shipped() -> dict[str, CheckEntry]:
    """The shipped task's declared checks by name."""
    entries = load_task(REPO / "tasks" / "cut_eggplant.yaml").task.checks
    assert entries is not None
    return {entry.title: entry for entry in entries}


def test_the_shipped_task_declares_its_eight_checks_with_the_limits_of_its_design(shipped) -> None:
    assert list(shipped) == ["grasped and lifted", "placed on the board", "held still during the cut", "cut through",
                             "knife still in hand", "eggplant left on the board", "arms at the final posture"]
    assert shipped["grasped and lifted"].lifted.height == 0.03 and shipped["grasped and lifted"].lifted.slip == 0.03


class Final:
    """A stand-in for the final physics state."""

    def __init__(self, depth=0.040, through=True, parts=True, contact=1.0, box=((-0.1, -0.1, 0.0), (0.1, 0.1, 0.1))):
        self.depth, self.through, self.parts, self.force = depth, through, parts, contact
        self.box = (np.array(box[0]), np.array(box[1]))

    def contact_force(self, a: str, b: str) -> float:
        return self.force

    def bounding_box(self, name: str):
        return self.box

    def cut(self, pull: bool):
        return self.depth, self.through, self.parts if pull else None


def recording(arm: str, step: str, tcp: np.ndarray, eggplant: np.ndarray, knife: np.ndarray | None = None,
              start: float = 0.0) -> Recording:
    """A recording whose TCP and eggplant follow the given (N, 3) paths; board still, knife 5 cm under the TCP."""
    objects = np.zeros((N, 3, 7))
    objects[:, 0, :3], objects[:, 0, 3:] = eggplant, YAW
    objects[:, 1] = BOARD
    objects[:, 2, :3] = tcp - [0, 0, 0.05] if knife is None else knife
    objects[:, 2, 3:] = UP
    return Recording(task="cut_eggplant", step=step, arm=arm, t=np.arange(N) / 1000.0, arm_q=np.zeros((N, 7)),
                     hand_q=np.zeros((N, 15)), tcp_pos=tcp, tcp_quat=np.tile(UP, (N, 1)), objects=objects,
                     object_names=NAMES, rate_hz=1000.0, source="executed", extra={"sim_time_start": start})


def line(a, b) -> np.ndarray:
    return np.linspace(a, b, N)


def lift_path(rise: float) -> np.ndarray:
    top = TABLE + [0, 0, rise]  # above the board too, so the top is where the hand is highest
    return np.concatenate([np.linspace(TABLE, top, N // 2), np.linspace(top, ON_BOARD, N - N // 2)])


def good_run(rise: float = 0.078) -> C.RunFacts:
    lift = lift_path(rise)
    place = recording("left", "place_on_board", lift + [0, 0, 0.03], lift)
    hold = line(ON_BOARD, ON_BOARD)
    cuts = [recording("right", "cut", line([0.5, -0.1, 0.85], [0.5, -0.1, 0.80]), hold, start=1.0 + k) for k in range(3)]
    finals = [recording("right", "final", line([0.5, -0.1, 0.85], [0.55, -0.25, 0.95]), hold, start=5.0),
              recording("left", "final", line([0.5, 0.1, 0.85], [0.55, 0.25, 0.95]), hold, start=6.0)]
    logs = [ExecutionLog(arm, "final", 1, 1, 0.0, end, None, [0, 0, 0], [1, 0, 0, 0], 1.0, 0.5)
            for arm, end in (("right", 6.0), ("left", 7.0))]
    demo = dataclasses.replace(recording("left", "place_on_board", lift + [0, 0, 0.03], lift), source="simulated")
    return C.RunFacts([place, *cuts, *finals], logs, None, {"left.place_on_board": demo}, Final())


def judge(shipped, facts: C.RunFacts) -> C.Outcome:
    return C.evaluate(list(shipped.values()), facts)


def result(outcome: C.Outcome, name: str) -> C.Check:
    return next(c for c in outcome.checks if c.name == name)


def with_objects(rec: Recording, change) -> Recording:
    objects = rec.objects.copy()
    change(objects)
    return dataclasses.replace(rec, objects=objects)


def test_a_good_run_succeeds(shipped) -> None:
    outcome = judge(shipped, good_run())
    assert outcome.succeeded, outcome.table()
    assert outcome.table().splitlines()[-1] == "task succeeded" and [c.name for c in outcome.checks][-1] == "no safety stop"


@pytest.mark.parametrize("rise_mm, passes", [(29.0, False), (31.0, True)])
def test_lift_at_its_30_mm_boundary(shipped, rise_mm: float, passes: bool) -> None:
    grasp = result(judge(shipped, good_run(rise=rise_mm / 1e3)), "grasped and lifted")
    assert grasp.passed is passes, grasp.detail


@pytest.mark.parametrize("slip_mm, passes", [(29.0, True), (31.0, False)])
def test_slip_in_the_hand_at_its_30_mm_boundary(shipped, slip_mm: float, passes: bool) -> None:
    facts = good_run()
    place = facts.recordings[0]
    k = int(np.argmax(place.tcp_pos[:, 2]))
    tcp = place.tcp_pos.copy()
    tcp[k:, 2] += slip_mm / 1e3  # the hand rises on without the eggplant from its highest point
    facts.recordings[0] = dataclasses.replace(place, tcp_pos=tcp)
    grasp = result(judge(shipped, facts), "grasped and lifted")
    assert grasp.passed is passes, grasp.detail
    assert "relative to the hand" in grasp.detail


def test_an_object_turning_with_the_hand_is_no_slip(shipped) -> None:
    """The hand turns 45° about the vertical while it carries and the eggplant turns with it:
    held, although its offset from the TCP turned in the world."""
    facts = good_run()
    place = facts.recordings[0]
    angle = np.linspace(0.0, np.radians(45.0), N)
    tcp_quat = np.stack([np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)], axis=1)
    grip = np.array([0.12, 0.0, -0.03])
    turned = np.stack([np.cos(angle) * grip[0] - np.sin(angle) * grip[1],
                       np.sin(angle) * grip[0] + np.cos(angle) * grip[1], np.full(N, grip[2])], axis=1)
    facts.recordings[0] = dataclasses.replace(with_objects(place, lambda o: o.__setitem__((slice(None), 0, slice(0, 3)), place.tcp_pos + turned)),
                                              tcp_quat=tcp_quat)
    grasp = result(judge(shipped, facts), "grasped and lifted")
    assert grasp.passed and "moved 0 mm relative to the hand" in grasp.detail


@pytest.mark.parametrize("offset_mm, axis, passes", [(29.0, 0, True), (31.0, 0, False), (9.0, 2, True), (11.0, 2, False)])
def test_place_at_its_30_mm_and_10_mm_height_boundaries(shipped, offset_mm: float, axis: int, passes: bool) -> None:
    facts = good_run()
    demo = facts.demonstrations["left.place_on_board"]
    facts.demonstrations["left.place_on_board"] = with_objects(demo, lambda o: o.__setitem__((-1, 0, axis), o[-1, 0, axis] + offset_mm / 1e3))
    assert result(judge(shipped, facts), "placed on the board").passed is passes


@pytest.mark.parametrize("yaw_deg, passes", [(19.0, True), (21.0, False)])
def test_place_at_its_20_degree_boundary(shipped, yaw_deg: float, passes: bool) -> None:
    facts = good_run()
    place = facts.recordings[0]
    turn = np.array([math.cos(math.radians(yaw_deg) / 2), 0, 0, math.sin(math.radians(yaw_deg) / 2)])
    from dmpctl.maths import quat_multiply

    facts.recordings[0] = with_objects(place, lambda o: o.__setitem__((-1, 0, slice(3, 7)), quat_multiply(turn, o[-1, 0, 3:])))
    assert result(judge(shipped, facts), "placed on the board").passed is passes


@pytest.mark.parametrize("moved_mm, passes", [(9.0, True), (11.0, False)])
def test_hold_during_the_cut_at_its_10_mm_boundary(shipped, moved_mm: float, passes: bool) -> None:
    facts = good_run()
    cut = facts.recordings[2]  # the second stroke pushes the eggplant across the board
    facts.recordings[2] = with_objects(cut, lambda o: o.__setitem__((slice(None), 0, 1), o[:, 0, 1] + np.linspace(0, moved_mm / 1e3, N)))
    held = result(judge(shipped, facts), "held still during the cut")
    assert held.passed is passes, held.detail
    assert "over 3 execution(s)" in held.detail


@pytest.mark.parametrize("turned_deg, passes", [(9.0, True), (11.0, False)])
def test_hold_during_the_cut_at_its_10_degree_boundary(shipped, turned_deg: float, passes: bool) -> None:
    facts = good_run()
    angle = np.radians(np.linspace(0.0, turned_deg, N))
    turn = np.stack([np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)], axis=1)
    from dmpctl.maths import quat_multiply

    cut = facts.recordings[3]
    facts.recordings[3] = with_objects(cut, lambda o: o.__setitem__((slice(None), 0, slice(3, 7)), quat_multiply(turn, o[:, 0, 3:])))
    assert result(judge(shipped, facts), "held still during the cut").passed is passes


@pytest.mark.parametrize("height_mm, passes", [(19.0, True), (21.0, False)])
def test_held_still_needs_the_object_where_the_place_left_it(shipped, height_mm: float, passes: bool) -> None:
    facts = good_run()
    for k in (1, 2, 3):  # during the cut the eggplant lies still, but higher than placed
        facts.recordings[k] = with_objects(facts.recordings[k], lambda o: o.__setitem__((slice(None), 0, 2), o[:, 0, 2] + height_mm / 1e3))
    held = result(judge(shipped, facts), "held still during the cut")
    assert held.passed is passes
    if not passes:
        assert held.detail.startswith("the eggplant is not where left.place_on_board left it")


@pytest.mark.parametrize("final, passes", [(Final(), True), (Final(through=False, parts=False), False),
                                           (Final(through=True, parts=False), False), (Final(through=True, parts=None), True)],
                         ids=["through", "not-through", "model-through-but-halves-stay", "pull-unknown"])
def test_cut_through(shipped, final: Final, passes: bool) -> None:
    facts = good_run()
    facts.final = final
    assert result(judge(shipped, facts), "cut through").passed is passes


@pytest.mark.parametrize("drift_mm, passes", [(19.0, True), (21.0, False)])
def test_knife_in_hand_at_its_20_mm_boundary(shipped, drift_mm: float, passes: bool) -> None:
    facts = good_run()
    last = facts.recordings[-2]  # right.final: the knife slid along the hand's x
    facts.recordings[-2] = with_objects(last, lambda o: o.__setitem__((-1, 2, 0), o[-1, 2, 0] + drift_mm / 1e3))
    assert result(judge(shipped, facts), "knife still in hand").passed is passes


@pytest.mark.parametrize("angle_deg, passes", [(14.0, True), (16.0, False)])
def test_knife_in_hand_at_its_15_degree_boundary(shipped, angle_deg: float, passes: bool) -> None:
    facts = good_run()
    last = facts.recordings[-2]
    turn = [math.cos(math.radians(angle_deg) / 2), math.sin(math.radians(angle_deg) / 2), 0, 0]
    facts.recordings[-2] = with_objects(last, lambda o: o.__setitem__((-1, 2, slice(3, 7)), turn))
    assert result(judge(shipped, facts), "knife still in hand").passed is passes


def test_knife_not_touched_by_the_hand_fails(shipped) -> None:
    facts = good_run()
    facts.final = Final(contact=0.0)
    knife = result(judge(shipped, facts), "knife still in hand")
    assert not knife.passed and "no longer touches it" in knife.detail


@pytest.mark.parametrize("error_mm, error_deg, passes", [(19.0, 1.0, True), (21.0, 1.0, False), (1.0, 9.0, True), (1.0, 11.0, False)])
def test_final_posture_at_its_20_mm_and_10_degree_boundaries(shipped, error_mm, error_deg, passes) -> None:
    facts = good_run()
    facts.executions[1].goal_error_mm, facts.executions[1].goal_error_deg = error_mm, error_deg
    assert result(judge(shipped, facts), "arms at the final posture").passed is passes


def test_a_missing_final_step_and_a_safety_stop_fail(shipped) -> None:
    facts = good_run()
    facts.executions = facts.executions[:1]
    facts.stop = RunStop("left", 12.3, "tracking error 120 mm beyond 100 mm")
    outcome = judge(shipped, facts)
    assert "left.final did not run to its end" in result(outcome, "arms at the final posture").detail
    safety = result(outcome, "no safety stop")
    assert not safety.passed and safety.detail == "the left arm stopped at t = 12.300 s: tracking error 120 mm beyond 100 mm"


def test_nothing_executed_fails_every_check(shipped) -> None:
    outcome = judge(shipped, C.RunFacts([], [], None, {}, None))
    assert [c.passed for c in outcome.checks] == [False] * 7 + [True]


# -- the kinds the shipped task does not use -------------------------------------------------


def entry(**kind) -> CheckEntry:
    return CheckEntry.model_validate(kind)


def test_resting_on_needs_contact_and_to_lie_above() -> None:
    facts = good_run()
    check = entry(resting_on={"object": "eggplant", "support": "board"})
    assert C.evaluate([check], facts).checks[0].passed
    facts.final = Final(contact=0.0)
    assert not C.evaluate([check], facts).checks[0].passed


@pytest.mark.parametrize("margin, passes", [(0.0, True), (0.015, True), (0.025, False)])
def test_inside_a_container_with_its_margin(margin: float, passes: bool) -> None:
    facts = good_run()  # the eggplant ends 1 cm from the board's frame along x, 7 cm along y; the box is ±10 cm
    facts.final = Final(box=((-0.09, -0.09, -0.1), (0.10, 0.09, 0.1)))
    check = entry(inside={"object": "eggplant", "container": "board", "margin": margin})
    assert C.evaluate([check], facts).checks[0].passed is passes


@pytest.mark.parametrize("force, touching, passes", [(1.0, True, True), (0.0, True, False), (0.0, False, True), (1.0, False, False)])
def test_contact_or_none(force: float, touching: bool, passes: bool) -> None:
    facts = good_run()
    facts.final = Final(contact=force)
    check = entry(contact={"between": ["knife", "right_hand"], "touching": touching})
    assert C.evaluate([check], facts).checks[0].passed is passes


def test_the_generic_verdict_of_a_task_without_checks(task_copy: Path) -> None:
    task = load_task(task_copy).task.model_copy(update={"checks": None})
    facts = good_run()
    facts.executions = [ExecutionLog(side, step.name, 1, 1, 0.0, 1.0, None, [0, 0, 0], [1, 0, 0, 0], 5.0, 1.0)
                        for side in ("left", "right") for step in task.steps(side)]
    outcome = C.generic_checks(task, facts)
    assert outcome.succeeded and outcome.generic
    assert outcome.table().startswith("generic verdict: the task file declares no checks")
    assert [c.name for c in outcome.checks] == ["every step at its goal", "no object off the table", "no safety stop"]
    facts.executions[0].goal_error_mm = 21.0 + 1e3 * float(np.linalg.norm(task.steps("left")[0].goal.offset.position))
    assert not C.generic_checks(task, facts).checks[0].passed  # beyond 2 cm past the step's own offset
    facts.executions[0].goal_error_mm -= 2.0
    assert C.generic_checks(task, facts).checks[0].passed
    fallen = with_objects(facts.recordings[-1], lambda o: o.__setitem__((-1, 0, 2), task.scene.table_height - 0.06))
    facts.recordings[-1] = fallen
    off = C.generic_checks(task, facts).checks[1]
    assert not off.passed and off.detail.startswith("eggplant")


def test_a_check_names_exactly_one_kind_and_what_exists(tmp_path: Path) -> None:
    from dmpctl.errors import TaskFileError

    text = (REPO / "tasks" / "cut_eggplant.yaml").read_text()
    cases = [
        ("  - name: grasped and lifted\n", "  - name: grasped and lifted\n    placed: {object: eggplant, frame: board, after: left.final}\n",
         "exactly one kind"),
        ("lifted: {object: eggplant", "lifted: {object: eggplnt", "unknown object 'eggplnt'"),
        ("during: left.place_on_board", "during: left.place_on_bord", "unknown step 'left.place_on_bord'"),
        ("height: 0.03", "height: true", "expected a number"),
    ]
    for old, new, message in cases:
        assert old in text, old
        path = tmp_path / "cut_eggplant.yaml"
        path.write_text(text.replace(old, new, 1))
        with pytest.raises(TaskFileError, match=message) as caught:
            load_task(path)
        assert str(caught.value).startswith(f"{path}:") and "checks[0]" in str(caught.value)
