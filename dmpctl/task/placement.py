"""Where the objects are when a run starts: ``--place`` and ``--randomize`` (``dmpctl run``).

A placement puts an object's frame at a world x, y (and optionally z) and turns it about the
vertical by a yaw *relative to the pose the scene gives it*: ``eggplant=0.55,0.10,30deg`` puts
the eggplant's frame at x 0.55, y 0.10, turned 30° from how the scene lays it (0° is the
demonstrated orientation, so "turned by up to ±45°" is ``yaw_deg: [-45, 45]``). Without z the
object keeps its resting height on the table. ``--randomize --seed N`` draws x, y and yaw
uniformly within each object's ``randomize`` bounds of the task file (objects without bounds
stay), the same draw for the same seed (``numpy.random.default_rng``).

Before anything moves a placement is refused, with a message naming the object and why, when
- the object's frame leaves the task's ``scene.workspace``;
- its footprint on the table (the box its geoms span, seen from above) overlaps another object
  resting on the table, within :data:`CLEARANCE`;
- a step's goal (:func:`dmpctl.task.planning.step_goal` at the placed poses, offsets included)
  is out of the arm's reach: a damped-least-squares inverse kinematics of the arm in MuJoCo
  (seeded from home and from the previous step's solution, within the joint ranges) ends
  farther than :data:`REACH_TOLERANCE_M` / :data:`REACH_TOLERANCE_RAD` from it.

Moving an object moves every body welded to it (the eggplant's two halves) by the same rigid
transform of their free joints; a short settle then lets it rest on the table.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl.errors import PlacementRefused, UsageError
from dmpctl.maths import matrix_from_quat, quat_multiply, quat_normalize
from dmpctl.task.objects import simulated_poses
from dmpctl.task.frames import Pose, as_pose
from dmpctl.robot.contract import SIDES
from dmpctl.task.schema import Task

if TYPE_CHECKING:
    from dmpctl.sim import Simulation
    from dmpctl.task.learning import LearnedStep
    from dmpctl.task.loading import TaskFile

#: m between the footprints of two objects on the table.
CLEARANCE = 0.01
#: How close the inverse kinematics must get to a goal for it to count as reachable.
REACH_TOLERANCE_M = 0.005
REACH_TOLERANCE_RAD = math.radians(3.0)
#: Extra random starts of the inverse kinematics before a goal counts as unreachable.
RANDOM_SEEDS = 12
#: Seconds the scene settles after objects are moved (they rest on the table).
SETTLE_SECONDS = 0.1
#: An object whose lowest point is this close to the table top rests on it (the knife in the hand does not).
ON_TABLE = 0.02


@dataclass(frozen=True)
class ObjectPlacement:
    """One object's placement: world x, y (m), z (m, None: keep its height), yaw (deg, relative
    to the scene's pose of the object)."""

    name: str
    x: float
    y: float
    z: float | None = None
    yaw_deg: float = 0.0

    def __str__(self) -> str:
        z = "" if self.z is None else f", z {self.z:.3f}"
        return f"{self.name} at x {self.x:.3f}, y {self.y:.3f}{z}, turned {self.yaw_deg:+.1f}°"

    def to_json(self) -> dict[str, float | None]:
        return {"x": self.x, "y": self.y, "z": self.z, "yaw_deg": self.yaw_deg}


def parse_placement(text: str, known: Iterable[str]) -> ObjectPlacement:
    """``OBJ=x,y[,z][,YAWdeg]`` (the yaw carries ``deg``; a plain 3rd number is z)."""
    known = list(known)
    usage = f"--place {text!r}: expected OBJ=x,y[,z],YAWdeg, e.g. eggplant=0.55,0.10,30deg"
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or not values.strip():
        raise UsageError(usage)
    if name not in known:
        raise UsageError(f"--place {text!r}: unknown object {name!r} (known: {', '.join(known)})")
    parts = [p.strip() for p in values.split(",")]
    yaw = 0.0
    if parts and parts[-1].lower().endswith("deg"):
        try:
            yaw = float(parts.pop()[:-3])
        except ValueError:
            raise UsageError(usage) from None
    if len(parts) not in (2, 3):
        raise UsageError(usage)
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        raise UsageError(usage) from None
    if not all(map(math.isfinite, [*numbers, yaw])):
        raise UsageError(f"--place {text!r}: values must be finite numbers")
    return ObjectPlacement(name, numbers[0], numbers[1], numbers[2] if len(numbers) == 3 else None, yaw)


def parse_placements(texts: Iterable[str], task: Task) -> dict[str, ObjectPlacement]:
    """Every ``--place`` option, by object; an object placed twice is refused."""
    placements: dict[str, ObjectPlacement] = {}
    held = task.held_at_start()
    for text in texts:
        placement = parse_placement(text, task.scene.objects)
        if placement.name in held:
            side = held[placement.name]
            raise UsageError(f"--place {text!r}: {placement.name} starts in the {side} hand "
                             f"(initial_posture.{side}.holding): a held object cannot be placed")
        if placement.name in placements:
            raise UsageError(f"--place {placement.name}: given twice")
        placements[placement.name] = placement
    return placements


def random_placements(task: Task, seed: int, fixed: Mapping[str, ObjectPlacement] | None = None,
                      footprints: Mapping[str, Footprint] | None = None, scene_poses: Mapping[str, Pose] | None = None,
                      attempts: int = 200) -> dict[str, ObjectPlacement]:
    """A seeded uniform draw of every object that has ``randomize`` bounds (and is not in
    ``fixed``); with ``footprints`` and ``scene_poses`` a draw whose objects overlap is drawn again."""
    rng = np.random.default_rng(seed)
    fixed = dict(fixed or {})
    names = [n for n, obj in task.scene.objects.items() if obj.randomize is not None and n not in fixed]
    held = task.held_at_start()
    for name in names:
        if name in held:  # the task file's validation refuses this; a Task built otherwise may not
            raise UsageError(f"--randomize: {name} starts in the {held[name]} hand "
                             f"(initial_posture.{held[name]}.holding): a held object cannot be placed at random")
    if not names:
        raise UsageError(f"--randomize: no object of task {task.name} has randomize bounds")
    for _ in range(attempts):
        draw = dict(fixed)
        for name in names:
            bounds = task.scene.objects[name].randomize
            draw[name] = ObjectPlacement(name, float(rng.uniform(*bounds.x)), float(rng.uniform(*bounds.y)), None,
                                         float(rng.uniform(*bounds.yaw_deg)))
        if footprints is None or scene_poses is None or not overlaps(draw, footprints, scene_poses):
            return draw
    raise UsageError(f"--randomize --seed {seed}: no draw without overlapping objects in {attempts} attempts")


# --------------------------------------------------------------------------------------------
# Poses


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def placed_pose(placement: ObjectPlacement, scene_pose: Any) -> Pose:
    """The object's world pose for a placement: turned about the world vertical from its scene pose."""
    scene_pose = as_pose(scene_pose)
    z = scene_pose.position[2] if placement.z is None else placement.z
    quaternion = quat_normalize(quat_multiply(_yaw_quat(math.radians(placement.yaw_deg)), scene_pose.quaternion))
    return Pose(np.array([placement.x, placement.y, z]), quaternion)


def check_workspace(task: Task, placements: Mapping[str, ObjectPlacement]) -> None:
    """Refuse a placement whose frame lies outside ``scene.workspace``."""
    ws = task.scene.workspace
    for p in placements.values():
        if not (ws.x[0] <= p.x <= ws.x[1] and ws.y[0] <= p.y <= ws.y[1]):
            raise PlacementRefused(
                f"placement refused: {p}: outside the task's workspace (x {ws.x[0]:g}..{ws.x[1]:g}, y {ws.y[0]:g}..{ws.y[1]:g} m)"
            )


# --------------------------------------------------------------------------------------------
# Footprints and overlap


@dataclass(frozen=True)
class Footprint:
    """The rectangle an object covers on the table, in its gravity-aligned frame: x and y bounds (m)."""

    low: np.ndarray  # (2,)
    high: np.ndarray  # (2,)

    def corners(self, pose: Pose) -> np.ndarray:
        """(4, 2) world xy corners when the object is at ``pose``."""
        from dmpctl.task.frames import gravity_aligned

        frame = gravity_aligned(pose)
        rotation = matrix_from_quat(frame.quaternion)[:2, :2]
        (x0, y0), (x1, y1) = self.low, self.high
        local = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        return frame.position[:2] + local @ rotation.T


def _separated(a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
    """Separating-axis test of two convex polygons (corner arrays), grown by ``clearance``."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for edge in edges:
            axis = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
            pa, pb = a @ axis, b @ axis
            if pa.max() + clearance <= pb.min() or pb.max() + clearance <= pa.min():
                return True
    return False


def overlaps(placements: Mapping[str, ObjectPlacement], footprints: Mapping[str, Footprint],
             scene_poses: Mapping[str, Pose], clearance: float = CLEARANCE) -> tuple[str, str] | None:
    """The first pair of table objects whose footprints come closer than ``clearance``, else None."""
    poses = {name: placed_pose(placements[name], pose) if name in placements else as_pose(pose)
             for name, pose in scene_poses.items() if name in footprints}
    names = list(poses)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if not _separated(footprints[a].corners(poses[a]), footprints[b].corners(poses[b]), clearance):
                return a, b
    return None


# --------------------------------------------------------------------------------------------
# The simulation


def object_bodies(sim: Simulation, body: str) -> list[int]:
    """The body and every body welded to it (an active weld equality): they move together."""
    import mujoco

    m, d = sim.model, sim.data
    group = {m.body(body).id}
    changed = True
    while changed:
        changed = False
        for e in range(m.neq):
            if m.eq_type[e] != mujoco.mjtEq.mjEQ_WELD or not d.eq_active[e] or m.eq_objtype[e] != mujoco.mjtObj.mjOBJ_BODY:
                continue
            a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
            if (a in group) != (b in group):
                group |= {a, b}
                changed = True
    return sorted(group)


def footprints(task: Task, sim: Simulation) -> dict[str, Footprint]:
    """The table footprint of every object that rests on the table now (the held knife does not)."""
    from dmpctl.task.frames import gravity_aligned, to_frame

    m, d = sim.model, sim.data
    unit_box = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    result = {}
    for name, obj in task.scene.objects.items():
        corners = []
        for body in object_bodies(sim, obj.body):
            for g in range(m.body_geomadr[body], m.body_geomadr[body] + m.body_geomnum[body]):
                if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                    continue  # visual only
                centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
                local = centre + unit_box * half
                corners.append(d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T)
        if not corners:
            continue
        world = np.concatenate(corners)
        if world[:, 2].min() > task.scene.table_height + ON_TABLE:
            continue
        frame = gravity_aligned((d.xpos[m.body(obj.body).id], d.xquat[m.body(obj.body).id]))
        local = to_frame((world, np.tile([1.0, 0, 0, 0], (len(world), 1))), frame).position
        result[name] = Footprint(local[:, :2].min(axis=0), local[:, :2].max(axis=0))
    return result


def apply_placements(task: Task, sim: Simulation, placements: Mapping[str, ObjectPlacement],
                     settle: float = SETTLE_SECONDS) -> None:
    """Move the objects' free joints (with every body welded to them), then let them settle."""
    import mujoco

    if not placements:
        return
    m, d = sim.model, sim.data
    for placement in placements.values():
        body = task.scene.objects[placement.name].body
        old = Pose(d.xpos[m.body(body).id].copy(), d.xquat[m.body(body).id].copy())
        new = placed_pose(placement, old)
        rotation = matrix_from_quat(new.quaternion) @ matrix_from_quat(old.quaternion).T
        turn = quat_normalize(quat_multiply(new.quaternion, np.array([1.0, -1, -1, -1]) * old.quaternion))
        for b in object_bodies(sim, body):
            joint = m.body_jntadr[b]
            if m.body_jntnum[b] != 1 or m.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
                raise UsageError(f"--place {placement.name}: body {m.body(b).name!r} has no free joint: it cannot be moved")
            q, v = m.jnt_qposadr[joint], m.jnt_dofadr[joint]
            d.qpos[q:q + 3] = new.position + rotation @ (d.qpos[q:q + 3] - old.position)
            d.qpos[q + 3:q + 7] = quat_normalize(quat_multiply(turn, d.qpos[q + 3:q + 7]))
            d.qvel[v:v + 6] = 0.0
    state = sim.get_state()
    sim.set_state(state, finger_targets=sim.controller.finger_target.copy())  # the arms hold, grips keep squeezing
    sim.run(settle)
    sim.mocap.reset()
    sim.mocap.capture()


# --------------------------------------------------------------------------------------------
# Reach


@dataclass
class ReachResult:
    reachable: bool
    position_error: float  # m
    orientation_error: float  # rad
    q: np.ndarray


class ArmReach:
    """Damped-least-squares inverse kinematics of one arm's TCP site on a private copy of the
    model's data (the simulation is not touched); joint ranges respected by clipping."""

    def __init__(self, sim: Simulation, side: str, damping: float = 0.05, iterations: int = 300) -> None:
        import mujoco

        self.model = sim.model
        self.data = mujoco.MjData(sim.model)
        self.data.qpos[:] = sim.data.qpos
        arm = sim.index.side_index(side)
        self.qpos = sim.index.arm_qpos[arm]
        self.dof = sim.index.arm_dof[arm]
        self.site = int(sim.index.tcp_site[arm])
        self.low, self.high = sim.index.arm_range[arm].T
        self.damping, self.iterations = damping, iterations
        self._jp, self._jr = np.zeros((3, sim.model.nv)), np.zeros((3, sim.model.nv))

    def random_seeds(self, count: int, seed: int = 0) -> list[np.ndarray]:
        """Postures drawn uniformly within the joint ranges (the same ones every time): a local
        solver stuck at a joint limit gets other starts before a goal is called unreachable."""
        rng = np.random.default_rng(seed)
        return [rng.uniform(self.low, self.high) for _ in range(count)]

    def solve(self, goal: Pose, seeds: Iterable[np.ndarray]) -> ReachResult:
        """The best of the seeds' solutions (the first that converges)."""
        best = None
        for seed in seeds:
            result = self._solve_from(goal, np.asarray(seed, float))
            if best is None or (result.position_error + 0.05 * result.orientation_error
                                < best.position_error + 0.05 * best.orientation_error):
                best = result
            if best.reachable:
                break
        return best

    def _solve_from(self, goal: Pose, q: np.ndarray) -> ReachResult:
        import mujoco

        m, d = self.model, self.data
        q = np.clip(q.copy(), self.low, self.high)
        lam2 = self.damping**2
        error = np.zeros(6)
        for _ in range(self.iterations):
            d.qpos[self.qpos] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            error[:3] = goal.position - d.site_xpos[self.site]
            current = d.site_xquat[self.site]
            q_err = quat_multiply(goal.quaternion, np.array([1.0, -1, -1, -1]) * current)
            error[3:] = 2.0 * np.copysign(1.0, q_err[0]) * q_err[1:]
            if np.linalg.norm(error[:3]) < 0.2 * REACH_TOLERANCE_M and np.linalg.norm(error[3:]) < 0.2 * REACH_TOLERANCE_RAD:
                break
            mujoco.mj_jacSite(m, d, self._jp, self._jr, self.site)
            J = np.vstack([self._jp[:, self.dof], self._jr[:, self.dof]])
            step = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), error)
            norm = np.linalg.norm(step)
            if norm > 0.2:
                step *= 0.2 / norm
            q = np.clip(q + step, self.low, self.high)
        position_error = float(np.linalg.norm(error[:3]))
        angle = float(2.0 * math.asin(min(1.0, np.linalg.norm(error[3:]) / 2.0)))
        return ReachResult(position_error <= REACH_TOLERANCE_M and angle <= REACH_TOLERANCE_RAD, position_error, angle, q)


#: m an object must move during a demonstration to count as carried by it.
CARRIED = 0.03


def poses_at_steps(task_file: TaskFile, learned: Mapping[tuple[str, str], LearnedStep],
                   poses: Mapping[str, Pose]) -> dict[tuple[str, str], dict[str, Pose]]:
    """The objects' poses expected when each step starts, for objects placed at ``poses``.

    A step whose demonstration carried an object (it moved more than :data:`CARRIED`) leaves it
    where the demonstration did relative to the step's goal frame (the place step puts the
    eggplant on the board): so a later step whose goal is relative to that object (the cut) is
    checked where the object will lie then, not where it lies now. Steps in teaching order;
    a step without a recording carries nothing.
    """
    from dmpctl.task.frames import compose, frame_pose, inverse
    from dmpctl.task.recording import load_object_poses
    from dmpctl.task.teaching import teaching_order

    current = {name: as_pose(pose) for name, pose in poses.items()}
    result: dict[tuple[str, str], dict[str, Pose]] = {}
    for side, name in teaching_order(task_file.task):
        result[(side, name)] = dict(current)
        frame = learned[(side, name)].goal_frame
        path = task_file.recording_path(side, name)
        if frame == "world" or not path.exists():
            continue
        names, objects = load_object_poses(path)
        for k, obj in enumerate(names):
            start, end = objects[0, k], objects[-1, k]
            if obj == frame or obj not in current or np.linalg.norm(end[:3] - start[:3]) < CARRIED:
                continue
            frame_at_end = frame_pose(frame, {frame: objects[-1, names.index(frame)]})
            relative = compose(inverse(frame_at_end), as_pose(end))
            current[obj] = compose(frame_pose(frame, current), relative)
    return result


def check_reach(task_file: TaskFile, learned: Mapping[tuple[str, str], LearnedStep], sim: Simulation,
                poses: Mapping[str, Pose], placements: Mapping[str, ObjectPlacement], speed: float | None = None) -> None:
    """Refuse (naming the object, the step and why) when a step's goal at the placed poses is
    out of its arm's reach. Each arm's steps are solved in order, each seeded from the previous
    solution and from home."""
    from dmpctl.task.planning import ExecutionSettings, step_goal

    task = task_file.task
    home_key = sim.model.key("home").id if "home" in [sim.model.key(k).name for k in range(sim.model.nkey)] else None
    expected = poses_at_steps(task_file, learned, poses)
    for side in SIDES:
        reach = ArmReach(sim, side)
        home = sim.model.key_qpos[home_key][reach.qpos] if home_key is not None else sim.data.qpos[reach.qpos]
        previous = sim.data.qpos[reach.qpos].copy()
        for step in task.steps(side):
            learned_step = learned[(side, step.name)]
            goal, _ = step_goal(learned_step, expected[(side, step.name)], ExecutionSettings.of_step(task, side, step.name, speed))
            result = reach.solve(goal, [previous, home, *reach.random_seeds(RANDOM_SEEDS)])
            if not result.reachable:
                frame = learned_step.goal_frame
                what = f"{placements[frame]}" if frame in placements else (
                    f"{frame} where it lies" if frame != "world" else "the world frame")
                raise PlacementRefused(
                    f"placement refused: {what}: the goal of {side}.{step.name} at "
                    f"({goal.position[0]:.3f}, {goal.position[1]:.3f}, {goal.position[2]:.3f}) m is out of the {side} arm's reach "
                    f"(inverse kinematics within the joint ranges gets no closer than {result.position_error * 1e3:.0f} mm, "
                    f"{math.degrees(result.orientation_error):.0f}°)"
                )
            previous = result.q


def prepare(task_file: TaskFile, learned: Mapping[tuple[str, str], LearnedStep], sim: Simulation,
            placements: Mapping[str, ObjectPlacement], speed: float | None = None) -> dict[str, Pose]:
    """Check the placements (workspace, overlap, reach) and only then move the objects; returns
    the objects' poses after settling."""
    task = task_file.task
    check_workspace(task, placements)
    now = simulated_poses(task, sim)
    prints = footprints(task, sim)
    clash = overlaps(placements, prints, now)
    if clash is not None:
        a, b = clash
        moved = [placements[n] for n in clash if n in placements]
        names = "; ".join(str(p) for p in moved) or f"{a} and {b} where they lie"
        raise PlacementRefused(f"placement refused: {names}: {a} and {b} would overlap on the table "
                          f"(less than {CLEARANCE * 100:.0f} cm apart)")
    for p in placements.values():
        if p.z is not None and p.z < now[p.name].position[2] - 0.005:
            raise PlacementRefused(f"placement refused: {p}: z is {now[p.name].position[2] - p.z:.3f} m below where "
                              f"{p.name} rests on the table ({now[p.name].position[2]:.3f} m): it would sink into it")
    target = {name: placed_pose(placements[name], pose) if name in placements else pose for name, pose in now.items()}
    check_reach(task_file, learned, sim, target, placements, speed)
    apply_placements(task, sim, placements)
    return simulated_poses(task, sim)
