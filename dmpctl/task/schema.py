"""The task file: what a user writes in ``tasks/*.yaml``, as pydantic models.

A task is two ordered lists of steps, one per arm. Each step is taught once (by a person in the
viewer, by the scripted teacher along ``teach.waypoints``, or imported from a CSV), learned as
its own set of DMPs, and executed from wherever the arm is, to a goal defined relative to a
tracked object (the world or an object of ``scene.objects``) plus offsets. The arms run their
sequences independently; ``wait_for`` makes a step start only after a step of the other arm has
finished (the cut waits for the eggplant to be placed).

This module is the shape of the file: each key's type and range, checked by the models. The
rules that relate keys to each other (unknown objects, unknown steps, waits that deadlock, finger
ranges that depend on the joint) are :mod:`dmpctl.task.consistency`'s; :func:`dmpctl.task.loading.load_task`
applies both and names the file and line of every problem.

Conventions (as everywhere in dmpctl): SI units, angles in rad except the keys ending in
``_deg``; quaternions (w, x, y, z); ``rpy_deg`` are fixed-axis roll, pitch, yaw about the
frame's x, y, z (R = Rz(yaw) Ry(pitch) Rx(roll)).
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    StrictBool,
    StrictFloat,
    StrictInt,
    StringConstraints,
    Tag,
    WithJsonSchema,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from dmpctl.robot.contract import FINGERS, HAND_JOINTS, SIDES
from dmpctl.robot.darias import FINGER_TARGET_MARGIN

TASK_FORMAT_VERSION = 1
WORLD = "world"
MAX_FINGER_OFFSET = 0.5  # rad: larger "offsets" are a different grasp: teach it instead
MAX_POSITION_OFFSET = 0.10  # m per axis, same reason
TEACH_DURATION_RANGE = (10.0, 18.0)  # s, a demonstration's length in the paper (section 5.3)

_FINGER_KEY = re.compile(r"^(?:(?P<side>left|right)_)?(?P<finger>thumb|index|middle|ring|little)(?:_j(?P<joint>\d+))?$")


class TaskConsistencyError(Exception):
    """Cross-field problems of a task, each with the key path (pydantic ``loc`` style) it is at.

    Not a ValueError on purpose: pydantic lets it through untouched, with its locations.
    """

    def __init__(self, problems: list[tuple[tuple[str | int, ...], str]]):
        self.problems = problems
        super().__init__("; ".join(f"{'.'.join(map(str, loc))}: {msg}" for loc, msg in problems))


class StrictModel(BaseModel):
    """Unknown keys are mistakes (a typo must not be silently ignored); no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)


Name = Annotated[
    str,
    StringConstraints(pattern=r"^[a-z][a-z0-9_]*$", max_length=48),
    Field(description="lower-case name: letters, digits and _, starting with a letter"),
]
BodyName = Annotated[str, StringConstraints(pattern=r"^[A-Za-z_][A-Za-z0-9_.\-]*$", max_length=100)]
# Numbers are strict about type: a boolean (YAML's yes/no/on/off/true/false) is not a number,
# whatever Python says (True == 1); an int is fine where a float is expected, a float is not a
# whole number. Text that looks like a number is text (quoted in YAML): refused too.
Number = StrictFloat
Whole = StrictInt
Vec3 = tuple[Number, Number, Number]
Quat = Annotated[
    tuple[Number, Number, Number, Number],
    Field(description="unit quaternion (w, x, y, z); normalized when its norm is within 1 % of 1"),
]


def _unit_quaternion(quat: tuple[float, float, float, float] | None) -> tuple[float, float, float, float] | None:
    """A quaternion normalized when its norm is within 1 % of 1, else a ValueError."""
    if quat is None:
        return None
    norm = math.sqrt(sum(c * c for c in quat))
    if abs(norm - 1.0) > 0.01:
        raise ValueError(f"{list(quat)} is not a unit quaternion (norm {norm:.3f})")
    return tuple(c / norm for c in quat)  # type: ignore[return-value]


def _ordered(bounds: tuple[float, float]) -> tuple[float, float]:
    if bounds[0] > bounds[1]:
        raise ValueError(f"lower bound {bounds[0]:g} is above upper bound {bounds[1]:g}")
    return bounds


Interval = Annotated[tuple[Number, Number], AfterValidator(_ordered), Field(description="[low, high]")]


def _finger_value(value: Any) -> float | tuple[float, float, float]:
    """A finger entry is one number (rad) or, for a whole finger, three: [j0, j1, j2]."""
    if isinstance(value, bool):
        raise ValueError(f"expected a number (rad) or [j0, j1, j2], got {value!r}")
    if isinstance(value, (int, float)):
        number = _finite_float(value)
        if number is None:
            raise ValueError("must be a finite number")
        return number
    if isinstance(value, (list, tuple)) and len(value) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        numbers = tuple(_finite_float(v) for v in value)
        if None in numbers:
            raise ValueError("must be finite numbers")
        return numbers  # type: ignore[return-value]
    raise ValueError(f"expected a number (rad) or three numbers [j0, j1, j2], got {value!r}")


def _finite_float(value: int | float) -> float | None:
    """``float(value)``, or None when it is not finite (an int too large for a float included)."""
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _format_version(value: Any) -> Any:
    """``version: 1`` exactly: pydantic's ``Literal[1]`` takes True (True == 1) and 1.0."""
    if type(value) is not int:
        raise PydanticCustomError("literal_error", "Input should be {expected}", {"expected": str(TASK_FORMAT_VERSION)})
    return value


def _finger_key(key: str) -> str:
    match = _FINGER_KEY.match(key)
    if match is None or (match["joint"] is not None and match["joint"] not in ("0", "1", "2", "3")):
        raise ValueError(
            f"unknown finger joint {key!r} (expected a finger: {', '.join(FINGERS)}; "
            "or a joint like index_j1: j0 abduction, j1 proximal, j2 medial flexion)"
        )
    if match["joint"] == "3":
        raise ValueError(f"{key!r} is the distal joint, coupled 1:1 to j2: set {key[:-1]}2 instead")
    return key


def _finger_match(key: str) -> re.Match[str]:
    """The parts of a finger key that :func:`_finger_key` accepted."""
    match = _FINGER_KEY.match(key)
    assert match is not None, key
    return match


FingerKey = Annotated[str, AfterValidator(_finger_key)]
FingerValue = Annotated[
    Any,
    BeforeValidator(_finger_value),
    WithJsonSchema(
        {"anyOf": [{"type": "number"}, {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}]}
    ),
]
FingerMap = Annotated[
    dict[FingerKey, FingerValue],
    Field(
        description=(
            "finger joints in rad: a finger name sets both flexions (j1, j2) to one value or all "
            "three joints from [j0, j1, j2]; a joint name (index_j1, or left_index_j1 in a step "
            "of the left arm) sets one joint and wins over its finger's entry; others stay 0"
        )
    ),
]


def finger_vector(fingers: dict[str, Any]) -> np.ndarray:
    """The 15 actuated finger joints (contract order) that a finger map describes; unset ones are 0."""
    vector = np.zeros(len(HAND_JOINTS))
    for key, value in sorted(fingers.items(), key=lambda item: _finger_match(item[0])["joint"] is not None):
        match = _finger_match(key)
        base = FINGERS.index(match["finger"]) * 3
        if match["joint"] is not None:
            vector[base + int(match["joint"])] = value
        elif isinstance(value, tuple):
            vector[base : base + 3] = value
        else:
            vector[base + 1 : base + 3] = value
    return vector


def rpy_to_quat(rpy_deg: Vec3) -> np.ndarray:
    """Quaternion (w, x, y, z) of fixed-axis roll, pitch, yaw in degrees: R = Rz Ry Rx."""
    half = np.radians(np.asarray(rpy_deg, dtype=float)) / 2
    (cr, cp, cy), (sr, sp, sy) = np.cos(half), np.sin(half)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


# --------------------------------------------------------------------------------------------
# Scene


class Placement(StrictModel):
    """Where ``--randomize`` may put an object: world x, y (m) and yaw (deg) drawn uniformly."""

    x: Interval
    y: Interval
    yaw_deg: Interval = (0.0, 0.0)


class Workspace(StrictModel):
    """The table area (world, m) that every placement, given or random, must stay inside."""

    x: Interval = (0.30, 0.80)
    y: Interval = (-0.35, 0.35)


class TrackedObject(StrictModel):
    """An object whose pose is tracked (motion capture in the paper): goals can be relative to it."""

    body: BodyName = Field(description="the MuJoCo body whose pose is the object's frame")
    description: str = ""
    randomize: Placement | None = Field(None, description="bounds for --randomize; absent: never moved at random")


class Cutting(StrictModel):
    """The cutting model (``dmpctl.sim.cutting``) turned on: the parts of the scene it reads and
    moves. ``object`` and ``tool`` are names of ``scene.objects``; the others MuJoCo names.
    ``validate`` looks each one up in the compiled scene. Absent: nothing is cut."""

    object: Name = Field(description="the object that is cut (of scene.objects): its body is the part kept, cut across its x axis")
    end_piece: BodyName = Field(description="MuJoCo body of the piece cut off, welded to the object until the cut is through")
    weld: BodyName = Field(description="MuJoCo weld (an equality) joining the object's body and the end piece; off at full depth")
    kerf: BodyName = Field(
        description="MuJoCo geom (a box) of the uncut flesh the tool presses on, in a body of its own whose parent is the "
        "object's body (at the cut's x); the model shrinks it and moves that body"
    )
    sensor: BodyName = Field(description='MuJoCo contact sensor between the blade and the kerf, data="found force"')
    tool: Name = Field(description="the object that cuts (of scene.objects)")
    edge: BodyName = Field(description="MuJoCo site on the tool's edge, in its body: its sliding along the kerf cuts")
    section: BodyName = Field(description="MuJoCo geom whose radius is the object's at the cut: full depth = its diameter - skin")
    rate: Number | None = Field(None, gt=0.0, le=10.0, description="depth per newton above the threshold per metre slid (1/N); absent: 0.025")
    force_threshold: Number | None = Field(None, ge=0.0, le=100.0, description="normal force below which the blade only rubs (N); absent: 2")
    skin: Number | None = Field(None, ge=0.0, le=0.05, description="the cut is through this close to the object's bottom (m); absent: 0.004")


class Scene(StrictModel):
    model: str | None = Field(
        None, description="MuJoCo scene file, relative to the task file; absent: the Darias scene dmpctl ships"
    )
    table_height: Number = Field(0.75, ge=0.0, le=2.0, description="world z of the table top (m)")
    workspace: Workspace = Workspace()
    objects: dict[Name, TrackedObject] = Field(min_length=1)
    cutting: Cutting | None = Field(None, description="the cutting model's parts; absent: nothing is cut")


# --------------------------------------------------------------------------------------------
# Postures


class GripPose(StrictModel):
    """A pose: ``position`` (m) and an orientation, ``rpy_deg`` or ``quat`` (neither: the frame's own)."""

    position: Vec3
    rpy_deg: Vec3 | None = Field(None, description="fixed-axis roll, pitch, yaw (deg)")
    quat: Quat | None = None

    @field_validator("quat")
    @classmethod
    def _unit(cls, quat: tuple[float, float, float, float] | None) -> tuple[float, float, float, float] | None:
        return _unit_quaternion(quat)

    def quaternion(self) -> np.ndarray:
        """The orientation as (w, x, y, z)."""
        if self.quat is not None:
            return np.array(self.quat)
        return np.array([1.0, 0.0, 0.0, 0.0]) if self.rpy_deg is None else rpy_to_quat(self.rpy_deg)


class HeldGrip(StrictModel):
    """How the hand takes the object it holds at the start (``holding``); the simulator builds
    that state (``dmpctl.sim.held_start``). A key left out takes the generic default grip's value
    (the right hand's; the left hand's mirrors it in y)."""

    tcp: GripPose | None = Field(None, description="where the TCP goes, hand open (world)")
    in_hand: GripPose | None = Field(
        None, description="the object's frame in the TCP frame (position where the TCP came to rest; orientation from tcp's)"
    )
    closing: FingerMap | None = Field(
        None, description=f"finger targets the hand closes toward (rad, absolute; up to {FINGER_TARGET_MARGIN} beyond the range: "
        "the object stops the fingers)"
    )
    thumb_last: StrictBool | None = Field(None, description="the four fingers close first, then the thumb (default true)")
    squeeze: tuple[Number, Number] | None = Field(
        None, description="rad beyond where the object stopped each finger's proximal and medial joint, to hold it (default [0.35, 0.19])"
    )


class ArmPosture(StrictModel):
    """Overrides of the keyframe for one side: some arm joints (rad) and a hand shape."""

    joints: dict[str, Number] = Field(default_factory=dict, description="a1 … a7 (or left_a1 …) in rad")
    hand: Name | None = Field(None, description="a name of hand_shapes (or 'open')")
    holding: Name | None = Field(
        None, description="an object of scene.objects that starts in this hand (e.g. a knife), held by friction only"
    )
    grip: HeldGrip | None = Field(None, description="how the hand takes what it holds; absent: the generic default grip")


class InitialPosture(StrictModel):
    keyframe: str = Field("home", description="keyframe of the scene the robot starts in")
    left: ArmPosture = ArmPosture()
    right: ArmPosture = ArmPosture()


# --------------------------------------------------------------------------------------------
# Steps


class DmpSettings(StrictModel):
    """How a step's demonstration becomes DMPs (keys left out inherit from ``defaults.dmp``)."""

    n_basis: Whole = Field(30, ge=3, le=300, description="Gaussian kernels per DMP")
    kernel_width: Number = Field(1.0, ge=0.25, le=4.0, description="the kernels' width relative to the default (neighbours crossing at "
                                 "exp(-1/4) of their peak): wider kernels, a smoother primitive")
    orientation: Literal["so3", "components"] = Field(
        "so3",
        description="so3: one orientation DMP on the rotation group (Ude 2014); components: 4 DMPs "
        "on the quaternion's components, renormalized (the paper)",
    )
    forcing_scaling: Literal["goal_distance", "none"] = Field(
        "goal_distance",
        description="goal_distance: forcing term scaled by (g - y0) as in Ijspeert 2013; none: the "
        "demonstrated shape is kept whatever the start and goal (needed for repeated strokes, "
        "whose start is close to their goal)",
    )
    forces: Literal["path", "goal", "none"] = Field(
        "path",
        description="what the teacher pressed with (the recording's hand_wrench) becomes the pose the impedance "
        "controller aims at, x + F/K: path: along the whole demonstration (the force profile); goal: only at its end "
        "(a learned goal offset); none: the recorded path alone (a press then needs a goal offset)",
    )


class GoalOffset(StrictModel):
    """Added to the learned goal (section 5.4): a position offset presses, a finger offset squeezes."""

    position: Vec3 = Field((0.0, 0.0, 0.0), description="m, along the goal frame's axes")
    fingers: FingerMap = Field(default_factory=dict)


class Goal(StrictModel):
    frame: str = Field(description="'world' or a tracked object: the goal moves with that object")
    rotate_with_frame: StrictBool = Field(
        True, description="the goal orientation turns with the frame (false: only its position follows)"
    )
    path: Literal["world", "frame"] = Field(
        "world",
        description="world: the demonstrated path keeps its world directions, only its goal follows the "
        "frame (the paper); frame: the whole path turns with the frame's yaw, as if taught where the "
        "object is now (a sawing stroke stays along the blade however the eggplant lies)",
    )
    offset: GoalOffset = GoalOffset()
    follow: StrictBool = Field(
        False, description="the goal follows its object while the step runs (replanned when the object moves, "
        "smoothly: the DMP's goal change); false: planned once, at the step's start")


class Waypoint(StrictModel):
    """A pose the scripted teacher drags the hand to, then holds for ``dwell`` seconds.

    A waypoint relative to an object is placed from the object's pose when the demonstration
    starts (a grasped object moves with the hand afterwards). A waypoint without an orientation
    or a hand shape keeps the previous waypoint's (for the first: the arm's at the start).
    """

    frame: str | None = Field(None, description="'world' or a tracked object; absent: the step's goal frame")
    position: Vec3 = Field(description="m, in the waypoint's frame")
    rpy_deg: Vec3 | None = Field(None, description="orientation, fixed-axis roll, pitch, yaw (deg)")
    quat: Quat | None = None
    hand: Name | None = Field(None, description="hand shape to close to on the way; absent: unchanged")
    duration: Number = Field(gt=0.0, le=18.0, description="s to get here from the previous pose")
    dwell: Number = Field(0.0, ge=0.0, le=10.0, description="s to stay here")

    @field_validator("quat")
    @classmethod
    def _unit(cls, quat: tuple[float, float, float, float] | None) -> tuple[float, float, float, float] | None:
        return _unit_quaternion(quat)

    def quaternion(self) -> np.ndarray | None:
        """The waypoint's orientation as (w, x, y, z), or None when it keeps the current one."""
        if self.quat is not None:
            return np.array(self.quat)
        if self.rpy_deg is not None:
            return rpy_to_quat(self.rpy_deg)
        return None


class TeachingScript(StrictModel):
    """What the scripted teacher needs; the demonstration lasts the sum of durations and dwells."""

    waypoints: list[Waypoint] = Field(min_length=1)

    @property
    def duration(self) -> float:
        return sum(w.duration + w.dwell for w in self.waypoints)

    @model_validator(mode="after")
    def _human_duration(self) -> TeachingScript:
        low, high = TEACH_DURATION_RANGE
        if not low <= self.duration <= high:
            raise ValueError(
                f"the demonstration would last {self.duration:g} s (durations + dwells); "
                f"a taught step takes {low:g}-{high:g} s"
            )
        return self


class RepeatUntil(StrictModel):
    """Repeat a step until a check of the task holds (evaluated after each complete execution)."""

    until: str = Field(description="the name of one of the task's checks (e.g. 'cut through')")
    max: Whole = Field(8, ge=1, le=20, description="at most this many executions; the step ends there even if the check fails")


class Step(StrictModel):
    name: Name
    description: str = ""
    goal: Goal
    dmp: DmpSettings | None = Field(None, description="overrides of defaults.dmp")
    speed: Number | None = Field(
        None, gt=0.05, le=5.0, description="execution speed relative to the demonstration (2: twice as fast)"
    )
    duration: Number | None = Field(None, gt=0.2, le=120.0, description="execution time in s, instead of speed")
    repeat: Annotated[
        Annotated[Annotated[Whole, Field(ge=1, le=20)], Tag("[count]")] | Annotated[RepeatUntil, Tag("[until]")],
        Discriminator(lambda v: "[until]" if isinstance(v, (dict, RepeatUntil)) else "[count]"),
    ] = Field(1, description="how many times the step is executed in a row, or {until: CHECK, max: N}: until the check holds")
    wait_for: list[Name] = Field(
        default_factory=list, description="steps of the other arm that must have finished before this step starts"
    )
    teach: TeachingScript | None = Field(None, description="waypoints for the scripted teacher; absent: teach it in the viewer")
    tool: Name | None = Field(
        None, description="a tracked object the arm holds (the knife): the step learns and follows its pose, not the TCP's, so "
        "the tool follows the demonstrated path wherever it sits in the hand; absent: the TCP's")

    @property
    def repeats(self) -> int:
        """How many executions at most (``repeat``, or its ``max``)."""
        return self.repeat.max if isinstance(self.repeat, RepeatUntil) else self.repeat

    @property
    def until(self) -> str | None:
        """The check that ends the repeats when it holds (None: a fixed count)."""
        return self.repeat.until if isinstance(self.repeat, RepeatUntil) else None


class Arms(StrictModel):
    left: list[Step] = Field(default_factory=list)
    right: list[Step] = Field(default_factory=list)

    def of(self, side: str) -> list[Step]:
        return getattr(self, side)


class Defaults(StrictModel):
    dmp: DmpSettings = DmpSettings()
    speed: Number = Field(2.0, gt=0.05, le=5.0, description="the paper ran about 2x faster than taught")


class TeacherSettings(StrictModel):
    """How human the scripted teacher is (shared/guides/simulation.md has the recipe)."""

    seed: Whole = Field(0, ge=0)
    timing_jitter: Number = Field(0.12, ge=0.0, le=0.3, description="random relative change of each duration")
    tremor: Number = Field(0.0005, ge=0.0, le=0.005, description="m, amplitude of an 8-10 Hz tremor")
    drift: Number = Field(0.003, ge=0.0, le=0.02, description="m, slow drift of the hand")


# --------------------------------------------------------------------------------------------
# Checks: what success means (evaluated by dmpctl.task.checks)

StepRef = Annotated[
    str,
    StringConstraints(pattern=r"^(left|right)\.[a-z][a-z0-9_]*$", max_length=60),
    Field(description="a step as ARM.STEP, e.g. left.place_on_board"),
]
Length = Annotated[Number, Field(ge=0.0, le=1.0, description="m")]
AngleDeg = Annotated[Number, Field(ge=0.0, le=180.0, description="deg")]


class LiftedCheck(StrictModel):
    """During a step the object rises at least ``height`` above where it lay (measured where the
    step's hand carries it highest) and moves less than ``slip`` relative to that hand."""

    object: Name
    during: StepRef
    height: Length = 0.03
    slip: Length = 0.03


class PlacedCheck(StrictModel):
    """At the end of a step the object's pose in ``frame`` (an object's gravity-aligned frame, or
    world) is within tolerance of where the step's demonstration left it."""

    object: Name
    frame: str
    after: StepRef
    position: Length = 0.03
    yaw_deg: AngleDeg = 20.0
    height: Length = 0.01


class StillCheck(StrictModel):
    """While the steps of ``during`` run, the object moves less than ``position`` and turns less
    than ``angle_deg`` relative to ``frame``; with ``resting_as_after``, it also lies where that
    step's demonstration left it (within ``rest_height`` and ``rest_distance``) when they start."""

    object: Name
    frame: str
    during: StepRef | Annotated[list[StepRef], Field(min_length=1)] = Field(description="a step, or a list of steps")
    position: Length = 0.01
    angle_deg: AngleDeg = 10.0
    resting_as_after: StepRef | None = None
    rest_height: Length = 0.02
    rest_distance: Length = 0.10

    @field_validator("during", mode="after")
    @classmethod
    def _as_list(cls, value: str | list[str]) -> list[str]:
        return [value] if isinstance(value, str) else value


class CutThroughCheck(StrictModel):
    """The cutting model (``scene.cutting``) cut through; with ``pull``, the end piece also leaves
    the rest when pulled on a copy of the final state."""

    pull: StrictBool = True


class InHandCheck(StrictModel):
    """The object's pose in the arm's hand (its TCP frame) drifts less than ``position`` and
    ``angle_deg`` from the arm's first sample of the run to its last; with ``contact``, the hand
    still touches it at the end."""

    object: Name
    arm: Literal["left", "right"]
    position: Length = 0.02
    angle_deg: AngleDeg = 15.0
    contact: StrictBool = True


class AtGoalCheck(StrictModel):
    """Each step's last execution ends within ``position`` and ``angle_deg`` of its goal."""

    steps: list[StepRef] = Field(min_length=1)
    position: Length = 0.02
    angle_deg: AngleDeg = 10.0


class RestingOnCheck(StrictModel):
    """At the end the object touches ``support`` (an object) and lies above it."""

    object: Name
    support: Name


class InsideCheck(StrictModel):
    """At the end the object's frame lies inside ``container``'s bounding box (all its geoms, in
    the container's frame), shrunk by ``margin``."""

    object: Name
    container: Name
    margin: Length = 0.0


class ContactCheck(StrictModel):
    """At the end the two (objects, or ``left_hand`` / ``right_hand``) touch, or, with
    ``touching: false``, do not."""

    between: tuple[str, str]
    touching: StrictBool = True


CHECK_KINDS: dict[str, type[StrictModel]] = {
    "lifted": LiftedCheck, "placed": PlacedCheck, "still": StillCheck, "cut_through": CutThroughCheck,
    "in_hand": InHandCheck, "at_goal": AtGoalCheck, "resting_on": RestingOnCheck, "inside": InsideCheck,
    "contact": ContactCheck,
}


class CheckEntry(StrictModel):
    """One check of ``checks:``: a ``name`` (what the outcome table prints) and exactly one kind."""

    name: str = Field("", max_length=60, description="shown in the outcome; default: the kind")
    lifted: LiftedCheck | None = None
    placed: PlacedCheck | None = None
    still: StillCheck | None = None
    cut_through: CutThroughCheck | None = None
    in_hand: InHandCheck | None = None
    at_goal: AtGoalCheck | None = None
    resting_on: RestingOnCheck | None = None
    inside: InsideCheck | None = None
    contact: ContactCheck | None = None

    @model_validator(mode="before")
    @classmethod
    def _exactly_one_kind(cls, value: Any) -> Any:
        if isinstance(value, dict):
            kinds = [k for k in value if k in CHECK_KINDS]
            if len(kinds) != 1:
                given = f"got {', '.join(kinds)}" if kinds else "got none"
                raise ValueError(f"a check names exactly one kind ({', '.join(CHECK_KINDS)}); {given}")
        return value

    @property
    def kind(self) -> str:
        return next(k for k in CHECK_KINDS if getattr(self, k) is not None)

    @property
    def spec(self) -> StrictModel:
        return getattr(self, self.kind)

    @property
    def title(self) -> str:
        return self.name or self.kind.replace("_", " ")


# --------------------------------------------------------------------------------------------
# The task


class Task(StrictModel):
    """A task file (``tasks/*.yaml``)."""

    version: Annotated[Literal[1], BeforeValidator(_format_version)] = Field(description="format version of the task file")
    name: Name = Field(description="the task's name; recordings and primitives carry it")
    recordings: str | None = Field(
        None, max_length=500,
        description="the folder of the demonstrations, relative to the task file (e.g. ../recordings/NAME); "
        "absent: NAME/recordings next to the task file",
    )
    description: str = ""
    scene: Scene
    initial_posture: InitialPosture = InitialPosture()
    hand_shapes: dict[Name, FingerMap] = Field(
        default_factory=dict, description="named hand shapes (absolute finger joints, rad); 'open' is all zeros unless given"
    )
    defaults: Defaults = Defaults()
    teacher: TeacherSettings = TeacherSettings()
    arms: Arms
    checks: list[CheckEntry] | None = Field(
        None, description="what success means; absent: the generic verdict (every step at its goal, no object off the table, no safety stop)"
    )

    # -- queries used by record / learn / run ----------------------------------------------

    def steps(self, side: str) -> list[Step]:
        return self.arms.of(side)

    def step(self, side: str, name: str) -> Step:
        for step in self.arms.of(side):
            if step.name == name:
                return step
        known = ", ".join(s.name for s in self.arms.of(side)) or "none"
        raise KeyError(f"no step {name!r} in arm {side} (known: {known})")

    def hand_shape(self, name: str) -> np.ndarray:
        """The 15 finger joints of a named shape (contract order)."""
        if name == "open" and "open" not in self.hand_shapes:
            return np.zeros(len(HAND_JOINTS))
        return finger_vector(self.hand_shapes[name])

    def finger_offset(self, side: str, step_name: str) -> np.ndarray:
        """The 15 finger goal offsets of a step (rad, contract order)."""
        return finger_vector(self.step(side, step_name).goal.offset.fingers)

    def held_at_start(self) -> dict[str, str]:
        """Objects that a hand holds at the start (``initial_posture.SIDE.holding``) -> that side."""
        held: dict[str, str] = {}
        for side in SIDES:
            name = getattr(self.initial_posture, side).holding
            if name is not None:
                held.setdefault(name, side)
        return held
