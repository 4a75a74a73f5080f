"""The task file's cross-field rules: what a task may not say although every key is well formed.

Unknown objects, steps and hand shapes; frames of objects that are not tracked; finger values
outside the hand's ranges or offsets too large; a grip without an object held; waits that
deadlock; checks that name what does not exist. Each problem comes with the key path where it
is (pydantic ``loc`` style), so that :mod:`dmpctl.task.loading` names the file and line. The
shapes of the keys themselves are :mod:`dmpctl.task.schema`'s.
"""

from __future__ import annotations

import difflib
import math

from dmpctl.robot.contract import ARM_JOINT_LIMIT_DEG, ARM_JOINTS, FINGER_JOINT_RANGE, FINGER_JOINT_ROLE, SIDES
from dmpctl.task.schema import (
    FINGER_TARGET_MARGIN,
    MAX_FINGER_OFFSET,
    MAX_POSITION_OFFSET,
    WORLD,
    ArmPosture,
    ContactCheck,
    Task,
    TaskConsistencyError,
    _finger_match,
)

Problems = list[tuple[tuple[str | int, ...], str]]


def problems(task: Task) -> Problems:
    """Every cross-field problem of ``task``, each with its key path (empty: consistent)."""
    return _Rules(task).problems()


def check(task: Task) -> None:
    """Raise :class:`TaskConsistencyError` with every problem, or complete the task's defaults."""
    found = problems(task)
    if found:
        raise TaskConsistencyError(found)
    resolve_defaults(task)


class _Rules:
    def __init__(self, task: Task) -> None:
        self.task = task

    def problems(self) -> list[tuple[tuple[str | int, ...], str]]:
        problems: list[tuple[tuple[str | int, ...], str]] = []
        self._check_scene(problems)
        self._check_shapes(problems)
        self._check_posture(problems)
        for side in SIDES:
            self._check_arm(side, problems)
        self._check_checks(problems)
        if not self.task.arms.left and not self.task.arms.right:
            problems.append((("arms",), "no steps: give at least one step to the left or the right arm"))
        if not problems:
            self._check_deadlock(problems)
        return problems

    def _check_scene(self, problems: list) -> None:
        if WORLD in self.task.scene.objects:
            problems.append((("scene", "objects", WORLD), "'world' is reserved for the world frame: name the object otherwise"))
        bodies: dict[str, str] = {}
        for name, obj in self.task.scene.objects.items():
            if obj.body in bodies:
                problems.append(
                    (("scene", "objects", name, "body"), f"body {obj.body!r} is already tracked as {bodies[obj.body]!r}")
                )
            bodies.setdefault(obj.body, name)
            if obj.randomize is not None:
                for axis in ("x", "y"):
                    low, high = getattr(obj.randomize, axis)
                    w_low, w_high = getattr(self.task.scene.workspace, axis)
                    if low < w_low or high > w_high:
                        problems.append(
                            (
                                ("scene", "objects", name, "randomize", axis),
                                f"[{low:g}, {high:g}] leaves the workspace's {axis} range [{w_low:g}, {w_high:g}]",
                            )
                        )
                yaw_low, yaw_high = obj.randomize.yaw_deg
                if yaw_low < -180 or yaw_high > 180:
                    problems.append(
                        (("scene", "objects", name, "randomize", "yaw_deg"), "yaw bounds must lie within [-180, 180] deg")
                    )
        cutting = self.task.scene.cutting
        if cutting is not None:
            for key in ("object", "tool"):
                name = getattr(cutting, key)
                if name not in self.task.scene.objects:
                    problems.append((("scene", "cutting", key), f"unknown object {name!r} (known: {', '.join(self.task.scene.objects)})"))
            if cutting.tool == cutting.object:
                problems.append((("scene", "cutting", "tool"), f"{cutting.tool!r} is the object that is cut: the tool is another object"))

    def _known_frames(self) -> str:
        return ", ".join([WORLD, *self.task.scene.objects])

    def _check_frame(self, frame: str, loc: tuple, problems: list) -> None:
        if frame != WORLD and frame not in self.task.scene.objects:
            problems.append((loc, f"unknown object {frame!r} (known: {self._known_frames()})"))

    def _check_shape_name(self, name: str | None, loc: tuple, problems: list) -> None:
        if name is not None and name != "open" and name not in self.task.hand_shapes:
            known = ", ".join(["open", *(n for n in self.task.hand_shapes if n != "open")])
            problems.append((loc, f"unknown hand shape {name!r} (known: {known})"))

    def _check_fingers(self, fingers: dict, loc: tuple, side: str | None, absolute: bool, problems: list,
                       margin: float = 0.0) -> None:
        """Side prefixes must match the arm; shapes within the hand's ranges (widened by ``margin``
        for targets that may lie beyond them); offsets small."""
        for key, value in fingers.items():
            match = _finger_match(key)
            if match["side"] is not None and match["side"] != side:
                where = "hand shapes are shared by both hands" if side is None else f"this is a step of the {side} arm"
                problems.append((loc + (key,), f"{key!r} names a joint of the {match['side']} hand, but {where}: write {key.split('_', 1)[1]!r}"))
                continue
            if match["joint"] is not None:
                entries = [(int(match["joint"]), value, key)]
            elif isinstance(value, tuple):
                entries = [(k, v, f"{key}_j{k}") for k, v in enumerate(value)]
            else:
                entries = [(1, value, f"{key}_j1"), (2, value, f"{key}_j2")]
            for joint, number, label in entries:
                if absolute:
                    low, high = FINGER_JOINT_RANGE[joint]
                    if not low - margin - 1e-9 <= number <= high + margin + 1e-9:
                        beyond = f" by more than {margin:g} rad" if margin else ""
                        problems.append(
                            (
                                loc + (key,),
                                f"{label} = {number:g} rad is outside the {FINGER_JOINT_ROLE[joint]} range "
                                f"[{low:.3f}, {high:.3f}] rad ({math.degrees(low):.0f}..{math.degrees(high):.0f} deg){beyond}",
                            )
                        )
                        break
                elif abs(number) > MAX_FINGER_OFFSET:
                    problems.append(
                        (loc + (key,), f"offset {number:g} rad of {label} exceeds ±{MAX_FINGER_OFFSET} rad: teach that grasp instead")
                    )
                    break

    def _check_shapes(self, problems: list) -> None:
        for name, fingers in self.task.hand_shapes.items():
            self._check_fingers(fingers, ("hand_shapes", name), None, True, problems)

    def _check_posture(self, problems: list) -> None:
        held: dict[str, str] = {}
        for side in SIDES:
            posture: ArmPosture = getattr(self.task.initial_posture, side)
            self._check_shape_name(posture.hand, ("initial_posture", side, "hand"), problems)
            if posture.holding is not None and posture.holding not in self.task.scene.objects:
                problems.append(
                    (("initial_posture", side, "holding"), f"unknown object {posture.holding!r} (known: {', '.join(self.task.scene.objects)})")
                )
            elif posture.holding is not None:
                if posture.holding in held:
                    problems.append(
                        (("initial_posture", side, "holding"), f"{posture.holding!r} is already held by the {held[posture.holding]} hand")
                    )
                elif self.task.scene.objects[posture.holding].randomize is not None:
                    problems.append(
                        (
                            ("scene", "objects", posture.holding, "randomize"),
                            f"{posture.holding!r} starts in the {side} hand (initial_posture.{side}.holding): "
                            "a held object is not placed at random; remove its randomize bounds",
                        )
                    )
                held.setdefault(posture.holding, side)
            self._check_grip(side, posture, problems)
            for joint, value in posture.joints.items():
                short = joint.removeprefix(f"{side}_")
                if short not in ARM_JOINTS:
                    problems.append(
                        (("initial_posture", side, "joints", joint), f"unknown arm joint {joint!r} (expected a1 … a7 or {side}_a1 … {side}_a7)")
                    )
                elif abs(value) > math.radians(ARM_JOINT_LIMIT_DEG[ARM_JOINTS.index(short)]):
                    limit = ARM_JOINT_LIMIT_DEG[ARM_JOINTS.index(short)]
                    problems.append((("initial_posture", side, "joints", joint), f"{value:g} rad is beyond the LWR's ±{limit:g} deg of {short}"))

    def _check_grip(self, side: str, posture: ArmPosture, problems: list) -> None:
        grip, loc = posture.grip, ("initial_posture", side, "grip")
        if grip is None:
            return
        if posture.holding is None:
            problems.append((loc, "a grip needs an object to hold: give holding too"))
        for key in ("tcp", "in_hand"):
            pose = getattr(grip, key)
            if pose is not None and pose.rpy_deg is not None and pose.quat is not None:
                problems.append((loc + (key, "quat"), "give the orientation either as rpy_deg or as quat, not both"))
        if grip.tcp is not None and grip.tcp.position[2] < self.task.scene.table_height:
            problems.append((loc + ("tcp", "position"), f"z = {grip.tcp.position[2]:g} m is below the table top ({self.task.scene.table_height:g} m)"))
        if grip.in_hand is not None and any(abs(c) > 0.3 for c in grip.in_hand.position):
            problems.append((loc + ("in_hand", "position"), "more than 0.3 m from the TCP: the hand cannot close on it"))
        if grip.closing is not None:
            self._check_fingers(grip.closing, loc + ("closing",), side, True, problems, margin=FINGER_TARGET_MARGIN)
        if grip.squeeze is not None and not all(0.0 <= v <= FINGER_TARGET_MARGIN for v in grip.squeeze):
            problems.append((loc + ("squeeze",), f"each squeeze must lie within [0, {FINGER_TARGET_MARGIN:g}] rad"))

    def _check_arm(self, side: str, problems: list) -> None:
        steps = self.task.arms.of(side)
        other = SIDES[1 - SIDES.index(side)]
        other_names = [s.name for s in self.task.arms.of(other)]
        seen: dict[str, int] = {}
        for index, step in enumerate(steps):
            loc = ("arms", side, index)
            if step.name in seen:
                problems.append((loc + ("name",), f"duplicate step name {step.name!r} (also arms.{side}[{seen[step.name]}])"))
            seen.setdefault(step.name, index)
            self._check_frame(step.goal.frame, loc + ("goal", "frame"), problems)
            if step.tool is not None and step.tool not in self.task.scene.objects:
                problems.append((loc + ("tool",), f"unknown object {step.tool!r} (known: {', '.join(self.task.scene.objects)})"))
            elif step.tool is not None:
                held = getattr(self.task.initial_posture, side).holding
                taken = {s.goal.frame for s in steps[:index]}  # what an earlier step of this arm went to (a grasp)
                if step.tool != held and step.tool not in taken:
                    problems.append((loc + ("tool",), f"the {side} hand does not hold {step.tool!r} here: a tool is what the arm "
                                     f"holds from the start (initial_posture.{side}.holding) or took in an earlier step (its goal frame)"))
            if step.speed is not None and step.duration is not None:
                problems.append((loc + ("duration",), "give either speed or duration, not both"))
            for axis, value in zip("xyz", step.goal.offset.position):
                if abs(value) > MAX_POSITION_OFFSET:
                    problems.append(
                        (loc + ("goal", "offset", "position"), f"{axis} offset {value:g} m exceeds ±{MAX_POSITION_OFFSET} m: teach that goal instead")
                    )
            self._check_fingers(step.goal.offset.fingers, loc + ("goal", "offset", "fingers"), side, False, problems)
            if step.until is not None:
                titles = [entry.title for entry in self.task.checks or []]
                if step.until not in titles:
                    close = difflib.get_close_matches(step.until, titles, n=1)
                    problems.append((loc + ("repeat", "until"), f"no check named {step.until!r} "
                                     f"(the task's checks: {', '.join(titles) or 'none'})"
                                     + (f"; did you mean {close[0]!r}?" if close else "")))
            for k, awaited in enumerate(step.wait_for):
                if awaited not in other_names:
                    own = any(s.name == awaited for s in steps)
                    hint = f"; {awaited!r} is a step of this arm, whose steps run in order anyway" if own else ""
                    known = ", ".join(other_names) or "none"
                    problems.append((loc + ("wait_for", k), f"unknown step {awaited!r} of the {other} arm (known: {known}){hint}"))
            if step.teach is not None:
                for k, waypoint in enumerate(step.teach.waypoints):
                    wloc = loc + ("teach", "waypoints", k)
                    if waypoint.rpy_deg is not None and waypoint.quat is not None:
                        problems.append((wloc + ("quat",), "give the orientation either as rpy_deg or as quat, not both"))
                    if waypoint.frame is not None:
                        self._check_frame(waypoint.frame, wloc + ("frame",), problems)
                    self._check_shape_name(waypoint.hand, wloc + ("hand",), problems)
                    frame = waypoint.frame or step.goal.frame
                    if frame == WORLD and waypoint.position[2] < self.task.scene.table_height:
                        problems.append(
                            (wloc + ("position",), f"z = {waypoint.position[2]:g} m is below the table top ({self.task.scene.table_height:g} m)")
                        )
                    if frame != WORLD and any(abs(c) > 1.0 for c in waypoint.position):
                        problems.append((wloc + ("position",), "more than 1 m from its object: is the frame right?"))

    def _check_checks(self, problems: list) -> None:
        """Every object, frame and step a check names exists; names are unique."""
        steps = {f"{side}.{step.name}" for side in SIDES for step in self.task.arms.of(side)}
        hands = {f"{side}_hand" for side in SIDES}
        seen: dict[str, int] = {}
        for k, entry in enumerate(self.task.checks or []):
            loc = ("checks", k, entry.kind)
            if entry.title in seen or entry.title == "no safety stop":
                why = "is always checked" if entry.title == "no safety stop" else f"is also checks[{seen[entry.title]}]"
                problems.append((("checks", k, "name"), f"the check {entry.title!r} {why}: name it otherwise"))
            seen.setdefault(entry.title, k)
            spec = entry.spec
            for key in ("object", "support", "container"):
                name = getattr(spec, key, None)
                if name is not None and name not in self.task.scene.objects:
                    problems.append((loc + (key,), f"unknown object {name!r} (known: {', '.join(self.task.scene.objects)})"))
            frame = getattr(spec, "frame", None)
            if frame is not None:
                self._check_frame(frame, loc + ("frame",), problems)
            for key in ("during", "after", "resting_as_after", "steps"):
                value = getattr(spec, key, None)
                for i, ref in enumerate([value] if isinstance(value, str) else value or []):
                    if ref not in steps:
                        where = loc + (key,) + ((i,) if isinstance(value, list) else ())
                        problems.append((where, f"unknown step {ref!r} (known: {', '.join(sorted(steps))})"))
            if entry.kind == "contact":
                assert isinstance(spec, ContactCheck)  # the kind's model
                for i, name in enumerate(spec.between):
                    if name not in self.task.scene.objects and name not in hands:
                        problems.append((loc + ("between", i), f"unknown object or hand {name!r} "
                                         f"(known: {', '.join([*self.task.scene.objects, *sorted(hands)])})"))
            if entry.kind == "cut_through" and "cutting" in type(self.task.scene).model_fields and self.task.scene.cutting is None:
                problems.append((loc, "needs the cutting model: declare scene.cutting"))

    def _check_deadlock(self, problems: list) -> None:
        """A step starts after its predecessor in its arm and after the steps it waits for.

        These "finished before" relations must have no cycle, or both arms wait forever.
        """
        index = {(side, s.name): i for side in SIDES for i, s in enumerate(self.task.arms.of(side))}
        before: dict[tuple[str, str], list[tuple[str, str, int | None]]] = {}
        for side in SIDES:
            other = SIDES[1 - SIDES.index(side)]
            steps = self.task.arms.of(side)
            for i, step in enumerate(steps):
                needs: list[tuple[str, str, int | None]] = [(side, steps[i - 1].name, None)] if i else []
                needs += [(other, awaited, k) for k, awaited in enumerate(step.wait_for)]
                before[(side, step.name)] = needs
        state: dict[tuple[str, str], int] = {}  # 1 visiting, 2 done
        path: list[tuple[str, str, int | None]] = []

        def visit(node: tuple[str, str]) -> list | None:
            state[node] = 1
            for side, name, wait_index in before[node]:
                path.append((node[0], node[1], wait_index))
                target = (side, name)
                if state.get(target) == 1:
                    return path[next(i for i, p in enumerate(path) if (p[0], p[1]) == target) :]
                if state.get(target) is None:
                    cycle = visit(target)
                    if cycle:
                        return cycle
                path.pop()
            state[node] = 2
            return None

        for node in before:
            if state.get(node) is None and (cycle := visit(node)):
                first = next(i for i, c in enumerate(cycle) if c[2] is not None)
                cycle = cycle[first:] + cycle[:first]  # start at a wait: that is where the user acts
                side, name, wait_index = cycle[0]
                loc = ("arms", side, index[(side, name)], "wait_for", wait_index)
                problems.append((loc, f"deadlock: {_chain(cycle)}"))
                return


def resolve_defaults(task: Task) -> None:
    """Fill what steps leave out from ``defaults``: afterwards every step has dmp and speed."""
    for side in SIDES:
        for step in task.arms.of(side):
            given = {} if step.dmp is None else {k: getattr(step.dmp, k) for k in step.dmp.model_fields_set}
            step.dmp = task.defaults.dmp.model_copy(update=given)
            if step.speed is None and step.duration is None:
                step.speed = task.defaults.speed


def _chain(cycle: list[tuple[str, str, int | None]]) -> str:
    """Words for a cycle: 'left.a waits for right.b, which comes after right.c, which waits for left.a'."""
    text = f"{cycle[0][0]}.{cycle[0][1]}"
    for i, (_, _, wait_index) in enumerate(cycle):
        side, name, _ = cycle[(i + 1) % len(cycle)]
        text += f"{', which' if i else ''} {'waits for' if wait_index is not None else 'comes after'} {side}.{name}"
    return text
