"""Judging a run: the task file's ``checks:`` evaluated on what the run did.

Each check is a physical predicate with its tolerances in the task file
(:class:`dmpctl.task.schema.CheckEntry`); it reads the executed recordings (1 kHz samples of the
TCPs and of every tracked object), the demonstrations it compares with, and a few facts of the
final physics state (:class:`FinalState`: contacts, bounding boxes, the cut). So checks can be
judged on recordings alone (tests build recordings where an object is never lifted) and on a
stand-in for the final state.

Frames: a pose "in an object's frame" is in that object's gravity-aligned frame (origin at its
frame, z up, x along its heading), as goals are; angles between poses are the angle of the
relative rotation. Every run also gets ``no safety stop``. A task without ``checks:`` gets the
:func:`generic_checks` verdict, printed as such.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from dmpctl.maths import matrix_from_quat, quat_angle, quat_multiply
from dmpctl.task.frames import as_pose, gravity_aligned, to_frame
from dmpctl.task.recording import Recording
from dmpctl.task.runlog import ExecutionLog, RunStop
from dmpctl.task.schema import (
    WORLD,
    AtGoalCheck,
    CheckEntry,
    ContactCheck,
    CutThroughCheck,
    InHandCheck,
    InsideCheck,
    LiftedCheck,
    PlacedCheck,
    RestingOnCheck,
    StillCheck,
    Task,
)

#: A contact counts when its normal force exceeds this, N.
CONTACT_FORCE = 0.05
#: The generic verdict: goal tolerance (on top of a step's own position offset) and how far below
#: the table top an object may end before it counts as fallen.
GENERIC_GOAL_POSITION = 0.02
GENERIC_GOAL_ANGLE_DEG = 10.0
FALLEN_BELOW_TABLE = 0.05


@dataclass(frozen=True)
class Check:
    """One line of the outcome: what was checked, whether it held, in words and in numbers
    (``figures``: the measured values and their limits, for studies over many runs)."""

    name: str
    passed: bool
    detail: str
    figures: dict[str, float] = field(default_factory=dict)


@dataclass
class Outcome:
    checks: list[Check]
    generic: bool = False  # the task file declares no checks: the generic verdict

    @property
    def succeeded(self) -> bool:
        return all(c.passed for c in self.checks)

    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.passed]

    def to_json(self) -> dict[str, Any]:
        return {"succeeded": self.succeeded, "generic": self.generic,
                "checks": [{"name": c.name, "passed": c.passed, "detail": c.detail, "figures": c.figures} for c in self.checks]}

    def table(self) -> str:
        width = max(len(c.name) for c in self.checks)
        lines = ["generic verdict: the task file declares no checks"] if self.generic else []
        lines.append(f"{'check'.ljust(width)}  result  detail")
        lines += [f"{c.name.ljust(width)}  {'ok    ' if c.passed else 'FAILED'}  {c.detail}" for c in self.checks]
        lines.append(f"task {'succeeded' if self.succeeded else 'FAILED'}")
        return "\n".join(lines)


class FinalState(Protocol):
    """Facts of the physics state a run ended in that the recordings do not hold."""

    def contact_force(self, a: str, b: str) -> float:
        """Normal force (N) between two objects of the task (or ``left_hand`` / ``right_hand``)."""

    def bounding_box(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) corners of an object's geoms in the object's own frame, m."""

    def cut(self, pull: bool) -> tuple[float, bool, bool | None]:
        """(depth m, cut through, the halves part when pulled: None when not pulled or unknown)."""


@dataclass
class RunFacts:
    """What a run did: its executed recordings and executions in order, why it stopped, the
    demonstrations of the steps the checks compare with, and the final state (None: unknown,
    e.g. after a physics blow-up)."""

    recordings: Sequence[Recording]
    executions: Sequence[ExecutionLog]
    stop: RunStop | None
    demonstrations: Mapping[str, Recording]  # "arm.step" -> recording
    final: FinalState | None

    def of(self, ref: str) -> list[Recording]:
        arm, step = ref.split(".", 1)
        return [r for r in self.recordings if r.arm == arm and r.step == step]


def demonstrated_steps(entries: Sequence[CheckEntry]) -> list[str]:
    """The steps (``arm.step``) whose demonstrations the checks compare with."""
    refs = []
    for entry in entries:
        spec = entry.spec
        refs += [ref for ref in (getattr(spec, "after", None) if entry.kind == "placed" else None,
                                 getattr(spec, "resting_as_after", None)) if ref]
    return list(dict.fromkeys(refs))


# --------------------------------------------------------------------------------------------
# Frames


def in_frame(poses: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) and quaternions (n, 4) of 7-vector poses (n, 7) in the gravity-aligned
    frames (z up, x along the heading) of other poses: one 7-vector, or one per row."""
    frames = np.broadcast_to(frames, poses.shape)
    rotation = matrix_from_quat(frames[:, 3:])
    yaw = np.arctan2(rotation[:, 1, 0], rotation[:, 0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    d = poses[:, :3] - frames[:, :3]
    position = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)
    turn_back = np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), -np.sin(yaw / 2)], axis=1)
    return position, quat_multiply(turn_back, poses[:, 3:])


def _frame_poses(recording: Recording, frame: str) -> np.ndarray:
    """The frame's 7-vector poses over a recording (identity for the world)."""
    if frame == WORLD:
        return np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (recording.n_samples, 1))
    return recording.object_pose(frame)


def _yaw(quaternion: np.ndarray) -> float:
    aligned = gravity_aligned(as_pose((np.zeros(3), quaternion))).quaternion
    return float(math.atan2(aligned[3], aligned[0]) * 2.0)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


# --------------------------------------------------------------------------------------------
# The kinds


def lifted(name: str, spec: LiftedCheck, facts: RunFacts) -> Check:
    runs = facts.of(spec.during)
    if not runs:
        return Check(name, False, f"{spec.during} was not executed")
    rec = runs[0]
    item = rec.object_pose(spec.object)
    rise = item[:, 2] - item[0, 2]
    k = int(np.argmax(rec.tcp_pos[:, 2]))  # where the hand carries it highest
    # in the hand's frame: a hand that turns while it carries turns the object with it, which is no slip
    hand = matrix_from_quat(rec.tcp_quat[[0, k]])
    grip_start = hand[0].T @ (item[0, :3] - rec.tcp_pos[0])
    slip = float(np.linalg.norm(hand[1].T @ (item[k, :3] - rec.tcp_pos[k]) - grip_start))
    ok = rise[k] >= spec.height and slip <= spec.slip
    return Check(name, bool(ok), f"rose {rise[k] * 1e3:.0f} mm (needs {spec.height * 1e3:.0f}), moved {slip * 1e3:.0f} mm relative to the hand",
                 {"rise": float(rise[k]), "rise_min": spec.height, "slip": slip, "slip_max": spec.slip})


def placed(name: str, spec: PlacedCheck, facts: RunFacts) -> Check:
    runs, demo = facts.of(spec.after), facts.demonstrations.get(spec.after)
    if not runs or demo is None:
        return Check(name, False, f"{spec.after} was not executed" if not runs else f"no demonstration of {spec.after} to compare with")
    rec = runs[-1]
    p_run, q_run = in_frame(rec.object_pose(spec.object)[-1:], _frame_poses(rec, spec.frame)[-1])
    p_demo, q_demo = in_frame(demo.object_pose(spec.object)[-1:], _frame_poses(demo, spec.frame)[-1])
    horizontal = float(np.linalg.norm(p_run[0, :2] - p_demo[0, :2]))
    height = float(abs(p_run[0, 2] - p_demo[0, 2]))
    yaw = abs(_wrap(_yaw(q_run[0]) - _yaw(q_demo[0])))
    ok = horizontal <= spec.position and height <= spec.height and yaw <= math.radians(spec.yaw_deg)
    return Check(name, bool(ok), f"{horizontal * 1e3:.0f} mm and {math.degrees(yaw):.0f}° from the demonstrated place "
                                 f"(tolerance {spec.position * 1e3:.0f} mm, {spec.yaw_deg:.0f}°), height off by {height * 1e3:.0f} mm",
                 {"position": horizontal, "position_max": spec.position, "yaw_deg": math.degrees(yaw), "yaw_deg_max": spec.yaw_deg,
                  "height": height, "height_max": spec.height})


def still(name: str, spec: StillCheck, facts: RunFacts) -> Check:
    runs = [rec for ref in spec.during for rec in facts.of(ref)]
    runs.sort(key=lambda rec: rec.extra.get("sim_time_start", 0.0))
    during = ", ".join(spec.during)
    if not runs:
        return Check(name, False, f"{during} was not executed")
    item = np.concatenate([r.object_pose(spec.object) for r in runs])
    frame = np.concatenate([_frame_poses(r, spec.frame) for r in runs])
    p, q = in_frame(item, frame)
    moved = float(np.linalg.norm(p - p[0], axis=1).max())
    turned = float(quat_angle(q, np.broadcast_to(q[0], q.shape)).max())
    resting, where = True, ""
    if spec.resting_as_after is not None:  # lying where the demonstration left it, not somewhere else
        demo = facts.demonstrations.get(spec.resting_as_after)
        if demo is None:
            resting, where = False, f"no demonstration of {spec.resting_as_after} to compare with; "
        else:
            p_demo, _ = in_frame(demo.object_pose(spec.object)[-1:], _frame_poses(demo, spec.frame)[-1])
            resting = bool(abs(p[0, 2] - p_demo[0, 2]) <= spec.rest_height and np.linalg.norm(p[0, :2] - p_demo[0, :2]) <= spec.rest_distance)
            where = "" if resting else f"the {spec.object} is not where {spec.resting_as_after} left it; "
    ok = resting and moved <= spec.position and turned <= math.radians(spec.angle_deg)
    return Check(name, bool(ok), f"{where}moved {moved * 1e3:.1f} mm, turned {math.degrees(turned):.1f}° relative to the {spec.frame} "
                                 f"over {len(runs)} execution(s) (tolerance {spec.position * 1e3:.0f} mm, {spec.angle_deg:.0f}°)",
                 {"position": moved, "position_max": spec.position, "angle_deg": math.degrees(turned), "angle_deg_max": spec.angle_deg})


def cut_through(name: str, spec: CutThroughCheck, facts: RunFacts) -> Check:
    if facts.final is None:
        return Check(name, False, "the final physics state is unknown")
    depth, through, parts = facts.final.cut(spec.pull)
    words = "not checked" if parts is None else ("the halves part when pulled" if parts else "the halves stay together when pulled")
    ok = through and (parts is not False)
    return Check(name, bool(ok), f"cut depth {depth * 1e3:.1f} mm, {'through' if through else 'not through'}; {words}",
                 {"depth": depth})


def in_hand(name: str, spec: InHandCheck, facts: RunFacts) -> Check:
    runs = [rec for rec in facts.recordings if rec.arm == spec.arm]
    if not runs:
        return Check(name, False, f"the {spec.arm} arm did nothing")
    first, last = runs[0], runs[-1]

    def pose_in_hand(rec: Recording, k: int):
        tcp = as_pose((rec.tcp_pos[k], rec.tcp_quat[k]))
        return to_frame(as_pose(rec.object_pose(spec.object)[k]), tcp)

    a, b = pose_in_hand(first, 0), pose_in_hand(last, -1)
    drift = float(np.linalg.norm(a.position - b.position))
    angle = float(quat_angle(a.quaternion, b.quaternion))
    contact = True
    if spec.contact and facts.final is not None:
        contact = facts.final.contact_force(spec.object, f"{spec.arm}_hand") > CONTACT_FORCE
    ok = drift <= spec.position and angle <= math.radians(spec.angle_deg) and contact
    return Check(name, bool(ok), f"drifted {drift * 1e3:.1f} mm, {math.degrees(angle):.1f}° in the hand"
                                 + ("" if contact else "; the hand no longer touches it"),
                 {"position": drift, "position_max": spec.position, "angle_deg": math.degrees(angle), "angle_deg_max": spec.angle_deg})


def at_goal(name: str, spec: AtGoalCheck, facts: RunFacts) -> Check:
    wanted = set(spec.steps)
    last: dict[str, ExecutionLog] = {}
    for e in facts.executions:
        if f"{e.arm}.{e.step}" in wanted:
            last[f"{e.arm}.{e.step}"] = e
    missing = [ref for ref in spec.steps if ref not in last]
    if missing:
        return Check(name, False, f"{', '.join(missing)} did not run to its end")
    ends = sorted(last.values(), key=lambda e: (e.end, e.arm))
    errors_ok = [e.goal_error_mm <= spec.position * 1e3 and e.goal_error_deg <= spec.angle_deg for e in ends]
    worst = max(ends, key=lambda e: e.goal_error_mm)
    ok = all(errors_ok)
    return Check(name, bool(ok), "; ".join(f"{e.arm} {e.goal_error_mm:.1f} mm, {e.goal_error_deg:.1f}° from the goal" for e in ends)
                 + ("" if ok else f" (worst: {worst.arm}.{worst.step})"),
                 {"position": worst.goal_error_mm / 1e3, "position_max": spec.position})


def resting_on(name: str, spec: RestingOnCheck, facts: RunFacts) -> Check:
    if facts.final is None or not facts.recordings:
        return Check(name, False, "the final physics state is unknown")
    end = facts.recordings[-1]
    height = float(end.object_pose(spec.object)[-1, 2] - end.object_pose(spec.support)[-1, 2])
    force = facts.final.contact_force(spec.object, spec.support)
    ok = force > CONTACT_FORCE and height > 0.0
    return Check(name, bool(ok), f"{'touches' if force > CONTACT_FORCE else 'does not touch'} the {spec.support} ({force:.2f} N), "
                                 f"{height * 1e3:.0f} mm above its frame", {"force": force, "height": height})


def inside(name: str, spec: InsideCheck, facts: RunFacts) -> Check:
    if facts.final is None or not facts.recordings:
        return Check(name, False, "the final physics state is unknown")
    end = facts.recordings[-1]
    low, high = facts.final.bounding_box(spec.container)
    point = to_frame(as_pose(end.object_pose(spec.object)[-1]), as_pose(end.object_pose(spec.container)[-1])).position
    outside = np.maximum(np.maximum(low + spec.margin - point, point - (high - spec.margin)), 0.0)
    distance = float(np.linalg.norm(outside))
    ok = distance == 0.0
    return Check(name, bool(ok), f"inside the {spec.container}" if ok else f"{distance * 1e3:.0f} mm outside the {spec.container}",
                 {"outside": distance})


def contact(name: str, spec: ContactCheck, facts: RunFacts) -> Check:
    if facts.final is None:
        return Check(name, False, "the final physics state is unknown")
    a, b = spec.between
    force = facts.final.contact_force(a, b)
    touching = force > CONTACT_FORCE
    ok = touching == spec.touching
    return Check(name, bool(ok), f"{a} and {b} {'touch' if touching else 'do not touch'} ({force:.2f} N)", {"force": force})


#: Each kind's check; the spec is the entry's model of that kind (``CheckEntry.spec``).
KINDS: dict[str, Callable[[str, Any, RunFacts], Check]] = {
    "lifted": lifted, "placed": placed, "still": still, "cut_through": cut_through, "in_hand": in_hand,
    "at_goal": at_goal, "resting_on": resting_on, "inside": inside, "contact": contact}


def no_safety_stop(facts: RunFacts) -> Check:
    return Check("no safety stop", facts.stop is None, "none" if facts.stop is None else str(facts.stop))


# --------------------------------------------------------------------------------------------
# A run's verdict


def evaluate(entries: Sequence[CheckEntry], facts: RunFacts) -> Outcome:
    """Every declared check, in order, then ``no safety stop``."""
    checks = [KINDS[entry.kind](entry.title, entry.spec, facts) for entry in entries]
    return Outcome([*checks, no_safety_stop(facts)])


def generic_checks(task: Task, facts: RunFacts) -> Outcome:
    """The verdict of a task that declares no checks: every step's last execution ended at its
    goal (within :data:`GENERIC_GOAL_POSITION` plus the step's own position offset, which
    presses past the goal on purpose, and :data:`GENERIC_GOAL_ANGLE_DEG`), no tracked object
    ended more than :data:`FALLEN_BELOW_TABLE` below the table top, and no safety stop."""
    last: dict[tuple[str, str], ExecutionLog] = {}
    for execution in facts.executions:
        last[(execution.arm, execution.step)] = execution
    checks = []
    expected = [(side, step) for side in ("left", "right") for step in task.steps(side)]
    far = []
    for side, step in expected:
        e = last.get((side, step.name))
        limit = GENERIC_GOAL_POSITION + float(np.linalg.norm(step.goal.offset.position))
        if e is None or not (e.goal_error_mm <= limit * 1e3 and e.goal_error_deg <= GENERIC_GOAL_ANGLE_DEG):
            far.append(f"{side}.{step.name}" + ("" if e is None else f" ({e.goal_error_mm:.1f} mm, {e.goal_error_deg:.1f}°)"))
    checks.append(Check("every step at its goal", not far,
                        "all within tolerance" if not far else "not at the goal: " + ", ".join(far)))
    fallen = []
    if facts.recordings:
        end = facts.recordings[-1]
        for name in end.object_names:
            z = float(end.object_pose(name)[-1, 2])
            if z < task.scene.table_height - FALLEN_BELOW_TABLE:
                fallen.append(f"{name} (z = {z:.3f} m)")
    checks.append(Check("no object off the table", not fallen, "none" if not fallen else ", ".join(fallen)))
    checks.append(no_safety_stop(facts))
    return Outcome(checks, generic=True)
