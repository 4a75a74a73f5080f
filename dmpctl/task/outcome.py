"""The task's outcome, judged from the physics of a run (``dmpctl run`` prints it).

For the cutting task (``tasks/cut_eggplant.yaml``) a run succeeds when every check holds:

- ``grasped and lifted``: during the place step the eggplant rises at least
  :attr:`Tolerances.lift` above where it lay, and stays with the hand while it does;
- ``placed on the board``: at the end of the place step the eggplant's pose in the board's frame
  is within :attr:`Tolerances.place_position` / ``place_yaw`` of where the demonstration left it,
  and it rests on the board (its height over the board as demonstrated);
- ``held still during the cut``: while the right arm cuts, the eggplant moves on the board by
  less than :attr:`Tolerances.hold_position` / ``hold_angle``;
- ``cut through``: the cutting model's state (the weld between the halves is off), and
  physically: pulled apart on a copy of the final state, the end piece leaves the rest;
- ``knife still in hand``: the knife's pose relative to the right TCP drifts less than
  :attr:`Tolerances.knife_position` / ``knife_angle`` over the run and the hand still touches it;
- ``arms at the final posture``: each arm's last step ends within :attr:`Tolerances.final_position` /
  ``final_angle`` of its goal;
- ``no safety stop``: the run was not ended by a safety stop or a physics blow-up.

The checks read the executed recordings (1 kHz samples of the objects and the TCPs) and a few
facts of the final physics state (:func:`physics_at_end`), so they can be judged on recordings
alone (tests make recordings where the eggplant is never lifted). Which steps play which role
is :class:`TaskRoles` (the shipped task's names by default).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl.maths import matrix_from_quat, quat_angle, quat_multiply
from dmpctl.task.frames import as_pose, gravity_aligned, to_frame
from dmpctl.task.recording import Recording
from dmpctl.task.runlog import ExecutionLog, RunStop

if TYPE_CHECKING:
    from dmpctl.sim import Simulation
    from dmpctl.task.loading import TaskFile


@dataclass(frozen=True)
class Tolerances:
    lift: float = 0.03  # m the eggplant rises above where it lay
    follow: float = 0.03  # m the eggplant may move relative to the hand while carried
    place_position: float = 0.03  # m, eggplant in the board frame vs the demonstration
    place_yaw: float = math.radians(20.0)
    place_height: float = 0.01  # m
    hold_position: float = 0.01  # m the eggplant may move on the board during the cut
    hold_angle: float = math.radians(10.0)
    knife_position: float = 0.02  # m, knife in the hand, start vs end
    knife_angle: float = math.radians(15.0)
    final_position: float = 0.02  # m
    final_angle: float = math.radians(10.0)


@dataclass(frozen=True)
class TaskRoles:
    """Which objects and steps the checks look at."""

    item: str = "eggplant"
    board: str = "board"
    tool: str = "knife"
    holder: str = "left"  # the arm that grasps, places and holds
    cutter: str = "right"  # the arm with the tool
    place_step: str = "place_on_board"
    cut_step: str = "cut"
    final_step: str = "final"


@dataclass(frozen=True)
class Check:
    name: str
    passed: bool
    detail: str


@dataclass
class Outcome:
    checks: list[Check]

    @property
    def succeeded(self) -> bool:
        return all(c.passed for c in self.checks)

    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.passed]

    def to_json(self) -> dict[str, Any]:
        return {"succeeded": self.succeeded, "checks": [{"name": c.name, "passed": c.passed, "detail": c.detail} for c in self.checks]}

    def table(self) -> str:
        width = max(len(c.name) for c in self.checks)
        lines = [f"{'check'.ljust(width)}  result  detail"]
        lines += [f"{c.name.ljust(width)}  {'ok    ' if c.passed else 'FAILED'}  {c.detail}" for c in self.checks]
        lines.append(f"task {'succeeded' if self.succeeded else 'FAILED'}")
        return "\n".join(lines)


@dataclass(frozen=True)
class PhysicsAtEnd:
    """Facts of the final state the recordings do not hold."""

    cut_depth: float  # m
    cut_through: bool  # the cutting model's weld is off
    halves_part: bool | None  # pulled apart on a copy of the state, the end piece left (None: not checked)
    tool_contact: bool  # the cutter's hand touches the tool


def physics_at_end(sim: Simulation, roles: TaskRoles = TaskRoles(), tool_body: str = "knife",
                   end_piece: str = "eggplant_end", kept_piece: str = "eggplant") -> PhysicsAtEnd:
    """Read the cut and the knife's contact from ``sim`` now; pull the end piece on a copy of
    the state (sim itself is not advanced) to see whether the halves really part."""
    import mujoco

    m, d = sim.model, sim.data
    halves_part: bool | None = None
    try:
        end_id, kept_id = m.body(end_piece).id, m.body(kept_piece).id
    except KeyError:
        end_id = kept_id = -1
    if end_id >= 0:
        copy = mujoco.MjData(m)
        mujoco.mj_setState(m, copy, sim.get_state(), mujoco.mjtState.mjSTATE_INTEGRATION)
        copy.ctrl[:] = d.ctrl
        mujoco.mj_forward(m, copy)
        before = copy.xpos[end_id] - copy.xpos[kept_id]
        weight = m.body_mass[end_id] * -m.opt.gravity[2]
        pull = 4.0 * weight * np.array([0.0, 0.0, 1.0])
        for _ in range(150):
            copy.xfrc_applied[end_id, :3] = pull
            mujoco.mj_step(m, copy)
        after = copy.xpos[end_id] - copy.xpos[kept_id]
        halves_part = bool(np.linalg.norm(after - before) > 0.01) if np.all(np.isfinite(after)) else None
    hand = f"{roles.cutter}_hand"
    try:
        force = sim.contact_force(tool_body, hand)
        contact = bool(np.linalg.norm(force) > 0.05)
    except KeyError:
        contact = False
    return PhysicsAtEnd(sim.cutting.depth, sim.cutting.cut_through, halves_part, contact)


# --------------------------------------------------------------------------------------------
# The checks


def _in_frame(poses: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def _yaw(quaternion: np.ndarray) -> float:
    return float(math.atan2(gravity_aligned(as_pose((np.zeros(3), quaternion))).quaternion[3],
                            gravity_aligned(as_pose((np.zeros(3), quaternion))).quaternion[0]) * 2.0)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _of(recordings: Sequence[Recording], arm: str, step: str) -> list[Recording]:
    return [r for r in recordings if r.arm == arm and r.step == step]


def evaluate(
    recordings: Sequence[Recording],
    executions: Sequence[ExecutionLog],
    stop: RunStop | None,
    physics: PhysicsAtEnd | None,
    demo_place: Recording | None,
    roles: TaskRoles = TaskRoles(),
    tolerances: Tolerances = Tolerances(),
) -> Outcome:
    """Judge a run (see the module docstring). ``demo_place`` is the demonstration of the place
    step (where the eggplant should end up on the board)."""
    tol, r = tolerances, roles
    checks: list[Check] = []
    place = _of(recordings, r.holder, r.place_step)
    cuts = _of(recordings, r.cutter, r.cut_step)

    # Grasped and lifted: rises above where it lay, and stays with the hand while it rises.
    if place:
        rec = place[0]
        item = rec.object_pose(r.item)
        rise = item[:, 2] - item[0, 2]
        k = int(np.argmax(rec.tcp_pos[:, 2]))  # where the hand carries it highest
        # in the hand's frame: a hand that turns while it carries (back to the board's heading)
        # turns the eggplant with it, which is no slip
        hand = matrix_from_quat(rec.tcp_quat[[0, k]])
        grip_start = hand[0].T @ (item[0, :3] - rec.tcp_pos[0])
        slip = float(np.linalg.norm(hand[1].T @ (item[k, :3] - rec.tcp_pos[k]) - grip_start))
        lifted = rise[k] >= tol.lift and slip <= tol.follow
        checks.append(Check("grasped and lifted", bool(lifted),
                            f"rose {rise[k] * 1e3:.0f} mm (needs {tol.lift * 1e3:.0f}), moved {slip * 1e3:.0f} mm relative to the hand"))
    else:
        checks.append(Check("grasped and lifted", False, f"{r.holder}.{r.place_step} was not executed"))

    # Placed on the board: the eggplant's pose in the board frame vs the demonstration's end.
    if place and demo_place is not None:
        rec = place[-1]
        p_run, q_run = _in_frame(rec.object_pose(r.item)[-1:], rec.object_pose(r.board)[-1])
        p_demo, q_demo = _in_frame(demo_place.object_pose(r.item)[-1:], demo_place.object_pose(r.board)[-1])
        horizontal = float(np.linalg.norm(p_run[0, :2] - p_demo[0, :2]))
        height = float(abs(p_run[0, 2] - p_demo[0, 2]))
        yaw = abs(_wrap(_yaw(q_run[0]) - _yaw(q_demo[0])))
        ok = horizontal <= tol.place_position and height <= tol.place_height and yaw <= tol.place_yaw
        checks.append(Check("placed on the board", bool(ok),
                            f"{horizontal * 1e3:.0f} mm and {math.degrees(yaw):.0f}° from the demonstrated place "
                            f"(tolerance {tol.place_position * 1e3:.0f} mm, {math.degrees(tol.place_yaw):.0f}°), "
                            f"height off by {height * 1e3:.0f} mm"))
    else:
        checks.append(Check("placed on the board", False, "the place step did not run" if not place else "no demonstration to compare with"))

    # Held still during the cut: the eggplant on the board while the cutter cuts.
    if cuts:
        item = np.concatenate([c.object_pose(r.item) for c in cuts])
        board = np.concatenate([c.object_pose(r.board) for c in cuts])
        p, q = _in_frame(item, board)
        moved = float(np.linalg.norm(p - p[0], axis=1).max())
        turned = float(quat_angle(q, np.broadcast_to(q[0], q.shape)).max())
        on_board = True
        if demo_place is not None:  # resting on the board as demonstrated, not lying somewhere else
            p_demo, _ = _in_frame(demo_place.object_pose(r.item)[-1:], demo_place.object_pose(r.board)[-1])
            on_board = bool(abs(p[0, 2] - p_demo[0, 2]) <= 2 * tol.place_height
                            and np.linalg.norm(p[0, :2] - p_demo[0, :2]) <= 0.1)
        ok = on_board and moved <= tol.hold_position and turned <= tol.hold_angle
        checks.append(Check("held still during the cut", bool(ok),
                            ("" if on_board else "the eggplant is not on the board; ")
                            + f"moved {moved * 1e3:.1f} mm, turned {math.degrees(turned):.1f}° on the board over "
                            f"{len(cuts)} stroke(s) (tolerance {tol.hold_position * 1e3:.0f} mm, {math.degrees(tol.hold_angle):.0f}°)"))
    else:
        checks.append(Check("held still during the cut", False, f"{r.cutter}.{r.cut_step} was not executed"))

    # Cut through: the model's state and the physical pull.
    if physics is None:
        checks.append(Check("cut through", False, "the final physics state is unknown"))
    else:
        parts = "not checked" if physics.halves_part is None else ("the halves part when pulled" if physics.halves_part
                                                                   else "the halves stay together when pulled")
        ok = physics.cut_through and physics.halves_part is not False
        checks.append(Check("cut through", bool(ok), f"cut depth {physics.cut_depth * 1e3:.1f} mm, "
                                                     f"{'through' if physics.cut_through else 'not through'}; {parts}"))

    # Knife still in hand: the knife in the cutter's TCP frame, first vs last sample of the run.
    cutter = [rec for rec in recordings if rec.arm == r.cutter]
    if cutter:
        first, last = cutter[0], cutter[-1]

        def in_hand(rec: Recording, k: int):
            tcp = as_pose((rec.tcp_pos[k], rec.tcp_quat[k]))
            return to_frame(as_pose(rec.object_pose(r.tool)[k]), tcp)

        a, b = in_hand(first, 0), in_hand(last, -1)
        drift = float(np.linalg.norm(a.position - b.position))
        angle = float(quat_angle(a.quaternion, b.quaternion))
        contact = True if physics is None else physics.tool_contact
        ok = drift <= tol.knife_position and angle <= tol.knife_angle and contact
        checks.append(Check("knife still in hand", bool(ok),
                            f"drifted {drift * 1e3:.1f} mm, {math.degrees(angle):.1f}° in the hand"
                            + ("" if contact else "; the hand no longer touches it")))
    else:
        checks.append(Check("knife still in hand", False, f"the {r.cutter} arm did nothing"))

    # Arms at the final posture.
    finals = [e for e in executions if e.step == r.final_step]
    missing = {r.holder, r.cutter} - {e.arm for e in finals}
    if missing:
        checks.append(Check("arms at the final posture", False, f"{', '.join(sorted(missing))} arm did not reach its {r.final_step} step"))
    else:
        worst = max(finals, key=lambda e: e.goal_error_mm)
        ok = all(e.goal_error_mm <= tol.final_position * 1e3 and e.goal_error_deg <= math.degrees(tol.final_angle) for e in finals)
        checks.append(Check("arms at the final posture", bool(ok),
                            "; ".join(f"{e.arm} {e.goal_error_mm:.1f} mm, {e.goal_error_deg:.1f}° from the goal" for e in finals)
                            + ("" if ok else f" (worst: {worst.arm})")))

    checks.append(Check("no safety stop", stop is None, "none" if stop is None else str(stop)))
    return Outcome(checks)


def evaluate_run(task_file: TaskFile, recordings: Sequence[Recording], executions: Sequence[ExecutionLog],
                 stop: RunStop | None, sim: Simulation | None, roles: TaskRoles = TaskRoles()) -> Outcome:
    """:func:`evaluate` for a run of ``task_file`` that left ``sim`` in its final state (no
    physics is judged after a blow-up: nothing in it is valid)."""
    from dmpctl.task.recording import load

    demo_path = task_file.recording_path(roles.holder, roles.place_step)
    demo = load(demo_path) if demo_path.exists() else None
    physics = None if sim is None or (stop is not None and stop.kind == "diverged") else physics_at_end(sim, roles)
    return evaluate(recordings, executions, stop, physics, demo, roles)
