"""The task's scene in the simulator: its physics features and its initial posture.

A scene is the Darias plus whatever the task's author put in it. What the task file turns on by
naming its parts becomes the simulator's specs here: ``scene.cutting`` a
:class:`~dmpctl.sim.cutting.CuttingSpec` (objects' names resolved to their MuJoCo bodies),
``initial_posture.SIDE.holding`` (with its ``grip``) a :class:`~dmpctl.sim.held_start.Grip`;
motion capture follows the task's objects. ``record`` and ``run`` load every simulation of a
task through :func:`load_simulation`, and start from :func:`initial_simulation`.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from dmpctl.errors import DmpctlError, SafetyStop
from dmpctl.robot.contract import SIDES
from dmpctl.task.loading import TaskFile
from dmpctl.task.schema import Task, finger_vector

if TYPE_CHECKING:  # MuJoCo is imported by the functions that simulate
    from dmpctl.sim import CuttingSpec, Grip, Simulation


def cutting_spec(task: Task) -> CuttingSpec | None:
    """The cutting model's parts of ``scene.cutting`` by MuJoCo name (None: nothing is cut)."""
    from dmpctl.sim.cutting import CuttingParameters, CuttingSpec

    cutting = task.scene.cutting
    if cutting is None:
        return None
    given = {key: getattr(cutting, key) for key in ("rate", "force_threshold", "skin") if getattr(cutting, key) is not None}
    objects = task.scene.objects
    return CuttingSpec(
        kept_body=objects[cutting.object].body, end_body=cutting.end_piece, weld=cutting.weld, kerf_geom=cutting.kerf,
        sensor=cutting.sensor, tool_body=objects[cutting.tool].body, edge_site=cutting.edge, radius_geom=cutting.section,
        parameters=CuttingParameters(**given),
    )


def shifted(grip: Grip, shift: tuple[float, float, float, float]) -> Grip:
    """The grip with its object moved in the hand by ``(dx, dy, dz, angle)``: metres in the TCP's
    frame and radians about the object's own x axis (its long axis: a knife's blade, a handle)."""
    from dmpctl.maths.rotations import quat_multiply

    dx, dy, dz, angle = shift
    half = 0.5 * angle
    turn = np.array([np.cos(half), np.sin(half), 0.0, 0.0])  # about the object's x
    return dataclasses.replace(grip, in_hand_position=tuple(np.asarray(grip.in_hand_position) + (dx, dy, dz)),
                               in_hand_quaternion=tuple(quat_multiply(np.asarray(grip.in_hand_quaternion, float), turn)))


def grips(task: Task, shift_held: dict[str, tuple[float, float, float, float]] | None = None) -> list[Grip]:
    """The grips of the objects held from the start (``initial_posture.SIDE.holding``), in the
    order of ``SIDES``; what a ``grip`` leaves out is the generic default grip's (mirrored for
    the left hand). ``shift_held``: per side, the held object moved in the hand (:func:`shifted`)."""
    from dmpctl.sim.held_start import Grip

    out = []
    for side in SIDES:
        posture = getattr(task.initial_posture, side)
        if posture.holding is None:
            continue
        grip = Grip.default(side, task.scene.objects[posture.holding].body)
        given = posture.grip
        if given is not None:
            changes: dict = {}
            if given.tcp is not None:
                changes.update(tcp_position=given.tcp.position, tcp_quaternion=given.tcp.quaternion())
            if given.in_hand is not None:
                changes.update(in_hand_position=given.in_hand.position, in_hand_quaternion=given.in_hand.quaternion())
            if given.closing is not None:
                changes["closing"] = finger_vector(given.closing)
            if given.squeeze is not None:
                changes["squeeze"] = given.squeeze
            if given.thumb_last is not None:
                changes["thumb_last"] = given.thumb_last
            grip = dataclasses.replace(grip, **changes)
        if shift_held and side in shift_held:
            grip = shifted(grip, shift_held[side])
        out.append(grip)
    return out


def load_simulation(task_file: TaskFile, keyframe: str | None = "home", dynamics: str = "mujoco") -> Simulation:
    """The task's scene (``scene.model`` or the shipped one) with its physics features on and
    motion capture of its objects, from ``keyframe`` (None: as compiled); ``dynamics``: where
    the controller's come from (``Simulation``)."""
    from dmpctl.sim import SCENE_PATH, Simulation

    task = task_file.task
    tracked = tuple(dict.fromkeys(obj.body for obj in task.scene.objects.values()))
    return Simulation.load(task_file.scene_model_path() or SCENE_PATH, keyframe=keyframe,
                           cutting=cutting_spec(task), tracked=tracked, dynamics=dynamics)


def initial_simulation(task_file: TaskFile, dynamics: str = "mujoco",
                       shift_held: dict[str, tuple[float, float, float, float]] | None = None) -> tuple[Simulation, dict[str, np.ndarray]]:
    """The task's scene in its initial posture: the keyframe, with the objects a hand holds
    from the start already held through friction (section 5.2; :mod:`dmpctl.sim.held_start`);
    then the arm joint overrides and the hand shapes of the hands that hold nothing.

    Returns the simulation and the finger targets of both hands (a holding hand keeps the
    simulator's grip targets, which squeeze beyond the joint range).
    """
    from dmpctl.sim import GoToPosture, SetFingers
    from dmpctl.sim.held_start import free_joint, start_holding

    task = task_file.task
    posture = task.initial_posture
    try:
        sim = load_simulation(task_file, keyframe=posture.keyframe, dynamics=dynamics)
    except KeyError:
        raise DmpctlError(f"{task_file.where(('initial_posture', 'keyframe'))}: the scene has no keyframe {posture.keyframe!r}") from None
    _check_tracked(task_file, sim)
    held = grips(task, shift_held)
    unheld = sorted(set(shift_held or {}) - {grip.side for grip in held})
    if unheld:
        raise DmpctlError(f"--shift-held {unheld[0]}=...: the {unheld[0]} hand holds nothing at the start of {task.name}")
    for grip in held:
        try:
            free_joint(sim.model, grip.body)
        except ValueError as error:  # validate says so first
            raise DmpctlError(f"{task_file.where(('initial_posture', grip.side, 'holding'))}: {error}") from None
    if held:
        start_holding(sim, held, keyframe=posture.keyframe)
    targets: dict[str, np.ndarray] = {}
    moved = False
    for side in SIDES:
        arm_posture = getattr(posture, side)
        arm = sim.index.side_index(side)
        if arm_posture.joints:
            q = sim.controller.q[arm].copy()
            for joint, value in arm_posture.joints.items():
                q[int(joint.removeprefix(f"{side}_")[1:]) - 1] = value
            sim.submit(GoToPosture(side, q, duration=2.0))
            moved = True
        if arm_posture.holding is not None or arm_posture.hand is None:
            targets[side] = sim.controller.finger_target[arm].copy()
        else:
            targets[side] = task.hand_shape(arm_posture.hand)
            sim.submit(SetFingers(side, targets[side], 0.5))
            moved = True
    if moved:
        sim.run(2.5 if any(getattr(posture, s).joints for s in SIDES) else 1.0)
    if sim.events:
        raise SafetyStop(f"{task_file.path}: the initial posture does not hold: {sim.events[0]}")
    return sim, targets


def _check_tracked(task_file: TaskFile, sim: Simulation) -> None:
    import mujoco

    for name, obj in task_file.task.scene.objects.items():
        if mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, obj.body) < 0:
            raise DmpctlError(f"{task_file.where(('scene', 'objects', name, 'body'))}: the scene has no body {obj.body!r}")
