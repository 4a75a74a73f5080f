"""Where ``mj_step``'s time goes on the cutting scene, and which model/solver settings would cut it.

A study, not a change: every setting is tried on an in-memory copy of the scene (``MjSpec`` edits
or ``MjModel`` fields); the committed XML files are never touched.

For each variant, from the task's start state (knife held by the right hand):
  1. "knife" window (3.2 s): the right hand holds the knife 1 s, then four fast 0.1 m moves;
  2. the left hand grasps the eggplant on the table, the knife goes over the cut;
  3. "stroke" window (~4.9 s): a pressing stroke of three 0.18 m passes (as tests/test_cut.py);
and, in a second run from the ``home`` keyframe as tests/test_grasp.py, the left hand grasps the
eggplant, lifts it 0.15 m and shakes it (±40 mm, 2 Hz). The first sequence runs under the controller (closed loop). The two windows are then replayed
through bare ``mj_step`` with the recorded torques from their saved start states (the replay is
the same trajectory: ``ctrl`` only enters ``mj_step2``), ``--repeats`` times, and the medians of
wall time and of MuJoCo's stage timers (``MjData.timer``) are reported.

Physics checks (bounds of the existing tests): knife drift in the hand through the fast moves
(< 5 mm) and through the stroke (< 5 mm), cut through after the stroke, eggplant lifted (> 50 mm)
and its slip in the hand during the shake (< 12 mm).

    python bench/profile_physics.py [--repeats 3] [--variants baseline,noslip=0,...] [--list]
    python bench/profile_physics.py --controller      # the controller's Python per tick (CPU time)
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from dmpctl.sim import SCENE_PATH, ExecuteReference, SetFingers, Simulation, start_holding
from dmpctl.sim.commands import Reference
from dmpctl.sim.cutting import CuttingModel
from dmpctl.sim.scripted import (
    WRAP_PRESHAPE,
    WRAP_SQUEEZE,
    Cutter,
    concatenate,
    minimum_jerk_reference,
    top_grasp_pose,
)
from dmpctl.task.initial_state import cutting_spec, grips
from dmpctl.task.loading import load_task

#: The shipped task's cutting model and knife grip (the simulator knows no task).
TASK = load_task(Path(__file__).resolve().parents[1] / "tasks" / "cut_eggplant.yaml").task
CUTTING, GRIPS = cutting_spec(TASK), grips(TASK)
#: Where on the blade scripted strokes cut, knife frame (mid-blade; = tests/shipped_scene.py).
BLADE_POINT = np.array([0.15, 0.0, -0.05])

T = mujoco.mjtTimer
TABLE_TOP = 0.75
FINGERS = ("thumb", "index", "middle", "ring", "little")
STAGES = [  # (label, timers summed)
    ("kin", [T.mjTIMER_POS_KINEMATICS, T.mjTIMER_POS_INERTIA]),
    ("broad", [T.mjTIMER_COL_BROAD]),
    ("narrow", [T.mjTIMER_COL_NARROW]),
    ("make", [T.mjTIMER_POS_MAKE]),
    ("project", [T.mjTIMER_POS_PROJECT]),
    ("vel+act", [T.mjTIMER_VELOCITY, T.mjTIMER_ACTUATION]),
    ("solve", [T.mjTIMER_CONSTRAINT]),
    ("advance", [T.mjTIMER_ADVANCE]),
]
PHYSICS_TIMERS = [T.mjTIMER_POSITION, T.mjTIMER_VELOCITY, T.mjTIMER_ACTUATION, T.mjTIMER_CONSTRAINT,
                  T.mjTIMER_ADVANCE]


# --- variants: edits of an MjSpec copy and/or of the compiled MjModel -----------------------------

@dataclass
class Variant:
    name: str
    spec_edits: list[Callable[[mujoco.MjSpec], None]] = field(default_factory=list)
    model_edits: list[Callable[[mujoco.MjModel], None]] = field(default_factory=list)
    note: str = ""

    def build(self) -> mujoco.MjModel:
        spec = mujoco.MjSpec.from_file(str(SCENE_PATH))
        for edit in self.spec_edits:
            edit(spec)
        model = spec.compile()
        for edit in self.model_edits:
            edit(model)
        return model

    def __add__(self, other: Variant) -> Variant:
        return Variant(f"{self.name} + {other.name}", self.spec_edits + other.spec_edits,
                       self.model_edits + other.model_edits)


def _opt(**values) -> Callable[[mujoco.MjModel], None]:
    def edit(model: mujoco.MjModel) -> None:
        for key, value in values.items():
            setattr(model.opt, key, value)
    return edit


def _flags(disable_on: int = 0, disable_off: int = 0, enable_on: int = 0) -> Callable[[mujoco.MjModel], None]:
    def edit(model: mujoco.MjModel) -> None:
        model.opt.disableflags = (int(model.opt.disableflags) | int(disable_on)) & ~int(disable_off)
        model.opt.enableflags = int(model.opt.enableflags) | int(enable_on)
    return edit


def _finger_bodies(side: str, finger: str) -> list[str]:
    return [f"{side}_{finger}_{part}" for part in ("proximal", "medial", "distal")]


def _arm_bodies(side: str) -> list[str]:
    return [f"{side}_base"] + [f"{side}_link{i}" for i in range(1, 8)]


def _robot_bodies(side: str) -> list[str]:
    return _arm_bodies(side) + [f"{side}_hand"] + [b for f in FINGERS for b in _finger_bodies(side, f)]


def _exclude_pairs(pairs) -> Callable[[mujoco.MjSpec], None]:
    def edit(spec: mujoco.MjSpec) -> None:
        existing = {frozenset((e.bodyname1, e.bodyname2)) for e in spec.excludes}
        for a, b in pairs:
            if a != b and frozenset((a, b)) not in existing:
                spec.add_exclude(bodyname1=a, bodyname2=b)
                existing.add(frozenset((a, b)))
    return edit


def _finger_finger_pairs():
    """Different fingers of one hand."""
    for side in ("left", "right"):
        for f1, f2 in itertools.combinations(FINGERS, 2):
            yield from itertools.product(_finger_bodies(side, f1), _finger_bodies(side, f2))


def _finger_palm_pairs():
    """Medial/distal links against their own palm (the proximal ones are already excluded)."""
    for side in ("left", "right"):
        for f in FINGERS:
            for b in _finger_bodies(side, f)[1:]:
                yield f"{side}_hand", b


def _arm_arm_pairs():
    """Left robot against right robot, and each arm against the torso and within itself
    (non-adjacent links; the hands' own pairs are left alone)."""
    left, right = _robot_bodies("left"), _robot_bodies("right")
    yield from itertools.product(left, right)
    for side in ("left", "right"):
        links = _arm_bodies(side) + [f"{side}_hand"]
        yield from (("torso", b) for b in _robot_bodies(side))
        yield from itertools.combinations(links, 2)


def _arm_self_torso_pairs():
    """Within one arm (its links and palm, non-adjacent ones: MuJoCo already filters parent and
    child) and each arm and palm against the torso; the hands' pairs and left against right stay."""
    for side in ("left", "right"):
        links = _arm_bodies(side) + [f"{side}_hand"]
        yield from (("torso", b) for b in links)
        yield from itertools.combinations(links, 2)


def _floor_only_objects(model: mujoco.MjModel) -> None:
    """The floor meets only the loose objects (a dropped object still lands), not the robot."""
    floor = model.geom("floor").id
    model.geom_contype[floor] = 8
    model.geom_conaffinity[floor] = 8
    for name in ("cutting_board", "eggplant_body", "eggplant_end_neck", "knife_handle"):
        model.geom_conaffinity[model.geom(name).id] |= 8


def _cylinders_to_capsules(spec: mujoco.MjSpec) -> None:
    for name in ("eggplant_neck", "eggplant_end_neck"):
        spec.geom(name).type = mujoco.mjtGeom.mjGEOM_CAPSULE


def _knife_handle_capsule(spec: mujoco.MjSpec) -> None:
    g = spec.geom("knife_handle")
    g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
    g.size = [0.0155, 0.04, 0.0]  # radius, half-length: the box's 110 x 32 x 30 mm envelope
    g.quat = [0.70710678, 0.0, 0.70710678, 0.0]  # axis along the knife's x


def _palm_capsules(spec: mujoco.MjSpec) -> None:
    """Palm boxes (20 x 52 x 30 mm half sizes) as capsules across the palm."""
    for side in ("left", "right"):
        g = spec.geom(f"{side}_palm_collision")
        g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        g.size = [0.03, 0.03, 0.0]
        g.quat = [0.70710678, 0.70710678, 0.0, 0.0]  # axis along the palm's y


D, E = mujoco.mjtDisableBit, mujoco.mjtEnableBit
VARIANTS = {v.name: v for v in [
    Variant("baseline", note="as committed (scene.xml: Newton, elliptic, impratio 10, no noslip, sleep, midphase)"),
    Variant("impratio=100", model_edits=[_opt(impratio=100.0)], note="the previous setting (with the grip of this start)"),
    Variant("noslip=1", model_edits=[_opt(noslip_iterations=1)]),
    Variant("noslip=0", model_edits=[_opt(noslip_iterations=0)]),
    Variant("tolerance=1e-6", model_edits=[_opt(tolerance=1e-6)]),
    Variant("iter=10,ls=10", model_edits=[_opt(iterations=10, ls_iterations=10)]),
    Variant("pyramidal", model_edits=[_opt(cone=mujoco.mjtCone.mjCONE_PYRAMIDAL)]),
    Variant("impratio=1", model_edits=[_opt(impratio=1.0)]),
    Variant("jacobian=dense", model_edits=[_opt(jacobian=mujoco.mjtJacobian.mjJAC_DENSE)]),
    Variant("solver=CG", model_edits=[_opt(solver=mujoco.mjtSolver.mjSOL_CG)]),
    Variant("midphase on", model_edits=[_flags(disable_off=D.mjDSBL_MIDPHASE)]),
    Variant("islands off", model_edits=[_flags(disable_on=D.mjDSBL_ISLAND)]),
    Variant("warmstart off", model_edits=[_flags(disable_on=D.mjDSBL_WARMSTART)]),
    Variant("sleep on", model_edits=[_flags(enable_on=E.mjENBL_SLEEP)]),
    Variant("euler", model_edits=[_opt(integrator=mujoco.mjtIntegrator.mjINT_EULER)]),
    Variant("multiccd off", model_edits=[_flags(disable_on=D.mjDSBL_MULTICCD)]),
    Variant("noslip=0 + impratio=30", model_edits=[_opt(noslip_iterations=0, impratio=30.0)]),
    Variant("noslip=0 + impratio=100", model_edits=[_opt(noslip_iterations=0, impratio=100.0)]),
    Variant("x finger-finger", spec_edits=[_exclude_pairs(_finger_finger_pairs())]),
    Variant("x finger-palm", spec_edits=[_exclude_pairs(_finger_palm_pairs())]),
    Variant("x arm-arm/torso", spec_edits=[_exclude_pairs(_arm_arm_pairs())]),
    Variant("x arm-self/torso", spec_edits=[_exclude_pairs(_arm_self_torso_pairs())],
            note="within one arm and arm/palm vs torso; hands and left vs right kept"),
    Variant("tolerance=1e-7", model_edits=[_opt(tolerance=1e-7)]),
    Variant("ls_tolerance=0.1", model_edits=[_opt(ls_tolerance=0.1)]),
    Variant("floor: objects only", model_edits=[_floor_only_objects]),
    Variant("egg cyl->capsule", spec_edits=[_cylinders_to_capsules]),
    Variant("handle box->capsule", spec_edits=[_knife_handle_capsule]),
    Variant("palm box->capsule", spec_edits=[_palm_capsules]),
]}
def _combo(name: str, parts: list[str]) -> Variant:
    """Several variants at once (their edits in order)."""
    return Variant(name, [e for p in parts for e in VARIANTS[p].spec_edits],
                   [e for p in parts for e in VARIANTS[p].model_edits], note=" + ".join(parts))


#: Settings that leave the measured physics unchanged (sleep: objects at rest are frozen).
SAFE = ["midphase on", "x arm-arm/torso", "floor: objects only", "sleep on"]
COMBOS = [
    _combo("noslip=1 + midphase on", ["noslip=1", "midphase on"]),
    _combo("safe set", SAFE),
    _combo("safe set + noslip=0", SAFE + ["noslip=0"]),
    _combo("safe set + noslip=0 + impratio=30", SAFE + ["noslip=0 + impratio=30"]),
    _combo("safe set + noslip=0 + impratio=100", SAFE + ["noslip=0 + impratio=100"]),
    _combo("safe set + noslip=0 + multiccd off", SAFE + ["noslip=0", "multiccd off"]),
]
VARIANTS.update({v.name: v for v in COMBOS})


# --- the scripted sequence and its checks -----------------------------------------------------------

def _in_tcp_frame(sim: Simulation, side: str, body: str) -> np.ndarray:
    d = sim.data
    tcp = sim.index.tcp_site[sim.index.side_index(side)]
    return d.site_xmat[tcp].reshape(3, 3).T @ (d.body(body).xpos - d.site_xpos[tcp])


class Recorder:
    """Steps ``sim`` and keeps the torques, contact statistics and the physics stage timers."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self.ctrl: list[np.ndarray] = []
        self.ncon: list[int] = []
        self.nefc: list[int] = []
        self.iterations = 0  # Newton iterations, summed over the islands
        self.pairs: Counter = Counter()
        self.ticks = 0
        self.wall = 0.0  # CPU time of sim.step
        self.real = 0.0  # wall time of sim.step
        self.physics = 0.0  # MuJoCo's timers (wall clock)

    def step(self, n: int = 1) -> None:
        sim, d = self.sim, self.sim.data
        for _ in range(n):
            before = sum(d.timer[t].duration for t in PHYSICS_TIMERS)
            begin, begin_wall = time.process_time(), time.perf_counter()
            sim.step()
            self.wall += time.process_time() - begin
            self.real += time.perf_counter() - begin_wall
            self.physics += sum(d.timer[t].duration for t in PHYSICS_TIMERS) - before
            self.ticks += 1
            self.iterations += int(d.solver_niter[: max(d.nisland, 1)].sum())
            if self.ctrl is not None:
                self.ctrl.append(d.ctrl.copy())
            if self.ticks % 20 == 0:
                self.ncon.append(d.ncon)
                self.nefc.append(d.nefc)
                for c in d.contact[: d.ncon]:
                    self.pairs[_category(sim.model, c.geom[0], c.geom[1])] += 1

    def run(self, seconds: float) -> None:
        self.step(int(round(seconds / 0.001)))

    def move(self, side, position, quaternion, duration, settle=0.3, fingers=None) -> None:
        sim = self.sim
        p0, q0 = sim.tcp_pose(side)
        arm = sim.index.side_index(side)
        f0 = sim.controller.finger_target[arm].copy()
        reference = minimum_jerk_reference(p0, q0, position, q0 if quaternion is None else quaternion, duration,
                                           f0, f0 if fingers is None else fingers)
        sim.submit(ExecuteReference(side, reference))
        self.run(duration + settle)


def _category(model: mujoco.MjModel, g1: int, g2: int) -> str:
    names = sorted(model.body(model.geom_bodyid[g]).name for g in (g1, g2))

    def kind(body: str) -> str:
        if body in ("world", "table"):
            return "table/floor"
        if body in ("cutting_board",):
            return "board"
        if body.startswith("eggplant"):
            return "eggplant"
        if body == "knife":
            return "knife"
        if body == "torso":
            return "torso"
        side = body.split("_")[0]
        if "_hand" in body:
            return f"{side} palm"
        if any(f"_{f}_" in body for f in FINGERS):
            return f"{side} finger"
        return f"{side} arm"

    k1, k2 = sorted((kind(names[0]), kind(names[1])))
    if k1 == k2 and "finger" in k1:
        f1, f2 = (n.split("_")[1] for n in names)
        return f"{k1}-{k2} ({'same' if f1 == f2 else 'other'} finger)"
    return f"{k1} - {k2}"


@dataclass
class Outcome:
    knife_drift_moves: float = np.nan
    knife_drift_stroke: float = np.nan
    cut_through: bool = False
    peak_force: float = np.nan
    lifted: float = np.nan
    slip: float = np.nan
    diverged: str = ""
    windows: dict = field(default_factory=dict)  # name -> (start state, ctrl rows)
    wall_per_tick: float = np.nan
    physics_per_tick: float = np.nan
    ncon: float = np.nan
    nefc: float = np.nan
    iterations: float = np.nan  # Newton iterations a tick (all islands)
    pairs: Counter = field(default_factory=Counter)

    def ok(self) -> bool:
        return (not self.diverged and self.knife_drift_moves < 0.005 and self.knife_drift_stroke < 0.005
                and self.cut_through and (np.isnan(self.lifted) or (self.lifted > 0.05 and self.slip < 0.012)))


def run_sequence(model: mujoco.MjModel, start: tuple[np.ndarray, np.ndarray]) -> Outcome:
    """The scripted task sequence under the controller; see the module docstring."""
    data = mujoco.MjData(model)
    sim = Simulation(model, data, cutting=CUTTING)
    sim.set_state(start[0], finger_targets=start[1])
    rec = Recorder(sim)
    out = Outcome()
    d = sim.data
    try:
        # 1. knife: hold, then four fast moves (tests/test_grasp.py)
        state = sim.get_state()
        rec.ctrl = []
        knife0 = _in_tcp_frame(sim, "right", "knife")
        rec.run(1.0)
        p, q = sim.tcp_pose("right")
        for offset in ([0.10, 0.0, -0.05], [-0.10, 0.0, 0.05], [0.10, 0.0, -0.05], [-0.10, 0.0, 0.05]):
            rec.move("right", p + offset, q, 0.5, settle=0.05)
        out.knife_drift_moves = float(np.linalg.norm(_in_tcp_frame(sim, "right", "knife") - knife0))
        out.windows["knife"] = (state, np.array(rec.ctrl))
        rec.ctrl = None
        # 2. left grasp of the eggplant on the table, knife over the cut (tests/test_cut.py fixture)
        eggplant = d.body("eggplant")
        grasp_p, grasp_q = top_grasp_pose(eggplant.xpos.copy(), eggplant.xmat.reshape(3, 3).copy())
        sim.submit(SetFingers("left", WRAP_PRESHAPE, 0.5))
        rec.move("left", grasp_p + [0.0, 0.0, 0.10], grasp_q, 2.0)
        rec.move("left", grasp_p, grasp_q, 1.5)
        sim.submit(SetFingers("left", WRAP_SQUEEZE, 1.0))
        rec.run(1.3)
        cutter = Cutter(sim, BLADE_POINT)
        cut_site = sim.model.site("eggplant_cut_plane").id
        rec.move("right", cutter.tcp_for(d.site_xpos[cut_site] + [0.0, 0.0, 0.05]), cutter.quaternion, 1.5)
        # 3. stroke: three pressing passes of 0.18 m toward 5 mm below the table top
        state = sim.get_state()
        rec.ctrl = []
        knife0 = _in_tcp_frame(sim, "right", "knife")
        peak = _stroke(sim, rec, cutter, goal_z=TABLE_TOP - 0.005, travel=0.18, duration=1.2, passes=3)
        out.peak_force = peak
        out.cut_through = sim.cutting.cut_through
        out.knife_drift_stroke = float(np.linalg.norm(_in_tcp_frame(sim, "right", "knife") - knife0))
        out.windows["stroke"] = (state, np.array(rec.ctrl))
        rec.ctrl = None
        if sim.events:
            out.diverged = "; ".join(str(e) for e in sim.events)
    except Exception as error:  # a variant that blows up is a result, not a crash of the study
        out.diverged = f"{type(error).__name__}: {error}"
    out.wall_per_tick = rec.wall / max(rec.ticks, 1)
    out.physics_per_tick = rec.physics / max(rec.ticks, 1) * rec.wall / max(rec.real, 1e-9)
    out.ncon = float(np.mean(rec.ncon)) if rec.ncon else np.nan
    out.nefc = float(np.mean(rec.nefc)) if rec.nefc else np.nan
    out.iterations = rec.iterations / max(rec.ticks, 1)
    out.pairs = rec.pairs
    return out


def run_grasp_check(model: mujoco.MjModel) -> tuple[float, float, str]:
    """tests/test_grasp.py: from ``home``, grasp the eggplant, lift it 0.15 m, shake it 2 s.

    Returns how far it was lifted and its largest slip in the hand while shaken, m, and any
    safety stop or error."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    sim = Simulation(model, data, cutting=CUTTING)
    rec = Recorder(sim)
    rec.ctrl = None
    try:
        eggplant = data.body("eggplant")
        start = eggplant.xpos.copy()
        grasp_p, grasp_q = top_grasp_pose(start, eggplant.xmat.reshape(3, 3).copy())
        sim.submit(SetFingers("left", WRAP_PRESHAPE, 0.5))
        rec.run(0.5)
        rec.move("left", grasp_p + [0.0, 0.0, 0.10], grasp_q, 2.0)
        rec.move("left", grasp_p, grasp_q, 1.5)
        sim.submit(SetFingers("left", WRAP_SQUEEZE, 1.0))
        rec.run(1.3)
        rec.move("left", grasp_p + [0.0, 0.0, 0.15], grasp_q, 1.5)
        lifted = float(eggplant.xpos[2] - start[2])
        in_hand = _in_tcp_frame(sim, "left", "eggplant")
        p, q = sim.tcp_pose("left")
        t = np.arange(0.0, 2.0, 0.001)
        w = 2 * np.pi * 2.0
        direction = np.array([1.0, 0.0, 0.5])
        velocity = np.zeros((len(t), 6))
        velocity[:, :3] = 0.04 * w * np.cos(w * t)[:, None] * direction
        sim.submit(ExecuteReference("left", Reference(p + 0.04 * np.sin(w * t)[:, None] * direction,
                                                      np.tile(q, (len(t), 1)), velocity)))
        slip = 0.0
        for _ in range(2300):
            rec.step()
            slip = max(slip, float(np.linalg.norm(_in_tcp_frame(sim, "left", "eggplant") - in_hand)))
        return lifted, slip, "; ".join(str(e) for e in sim.events)
    except Exception as error:
        return np.nan, np.nan, f"{type(error).__name__}: {error}"


def _stroke(sim: Simulation, rec: Recorder, cutter: Cutter, goal_z: float, travel: float, duration: float,
            passes: int) -> float:
    d = sim.data
    cut = d.site_xpos[sim.model.site("eggplant_cut_plane").id].copy()
    top = cut[2] + 0.03
    q = cutter.quaternion
    back = cutter.tcp_for(np.array([cut[0] - travel / 2, cut[1], top]))
    start = cutter.tcp_for(np.array([cut[0] - travel / 2, cut[1], goal_z]))
    end = cutter.tcp_for(np.array([cut[0] + travel / 2, cut[1], goal_z]))
    lift = cutter.tcp_for(np.array([cut[0] + travel / 2 * (1 if passes % 2 else -1), cut[1], top + 0.02]))
    p, _ = sim.tcp_pose("right")
    slides = [minimum_jerk_reference(*((start, q, end, q) if k % 2 == 0 else (end, q, start, q)), duration)
              for k in range(passes)]
    last = end if passes % 2 else start
    reference = concatenate([minimum_jerk_reference(p, q, back, q, 0.6), minimum_jerk_reference(back, q, start, q, 0.5),
                             *slides, minimum_jerk_reference(last, q, lift, q, 0.5)])
    sim.submit(ExecuteReference("right", reference))
    peak = 0.0
    for _ in range(len(reference) + 300):
        rec.step()
        peak = max(peak, sim.cutting.last_normal_force)
    return peak


# --- bare replay of a window ------------------------------------------------------------------------

class Replay:
    """Bare mj_step (or mj_step1 + mj_step2) of a recorded window from its saved start state."""

    def __init__(self, model: mujoco.MjModel, window: tuple[np.ndarray, np.ndarray], cutting: bool,
                 split: bool = False) -> None:
        self.model, (state, self.ctrl) = model, window
        self.data = mujoco.MjData(model)
        mujoco.mj_setState(model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(model, self.data)
        self.cut = CuttingModel(model, self.data, CUTTING) if cutting else None
        self.split = split
        self.tick = 0
        self.cpu = self.wall = 0.0
        self._timers0 = [self.data.timer[i].duration for i in range(T.mjNTIMER)]

    def run(self, ticks: int) -> None:
        m, d, cut = self.model, self.data, self.cut
        rows = self.ctrl[self.tick:self.tick + ticks]
        begin_wall, begin_cpu = time.perf_counter(), time.process_time()
        for row in rows:
            if self.split:
                mujoco.mj_step1(m, d)
                d.ctrl[:] = row
                mujoco.mj_step2(m, d)
            else:
                d.ctrl[:] = row
                mujoco.mj_step(m, d)
            if cut is not None:
                cut.update()
        self.wall += time.perf_counter() - begin_wall
        self.cpu += time.process_time() - begin_cpu
        self.tick += len(rows)

    def done(self) -> bool:
        return self.tick >= len(self.ctrl)

    def stages(self) -> dict[str, float]:
        """MuJoCo's stage timers (wall clock), µs/tick, scaled by this replay's CPU/wall ratio."""
        t = [self.data.timer[i].duration - self._timers0[i] for i in range(T.mjNTIMER)]
        scale = self.cpu / self.wall
        return {label: sum(t[i] for i in timers) / self.tick * 1e6 * scale for label, timers in STAGES}


CHUNK = 20  # ticks: replays of a variant and of the baseline alternate at this grain


def paired_replay(model, window, base_model, base_window, repeats, cutting=False,
                  split=False) -> tuple[float, float, dict]:
    """The variant's window replayed in chunks alternating with the baseline's (the machine is
    shared: both then see the same load). Returns the variant's CPU s/tick, the ratio to the
    baseline, both medians of ``repeats``, and the variant's stage timers (median)."""
    cpus, ratios, stages = [], [], []
    for _ in range(repeats):
        base = Replay(base_model, base_window, cutting)
        run = Replay(model, window, cutting, split)
        while not (base.done() and run.done()):
            base.run(CHUNK)
            run.run(CHUNK)
        cpus.append(run.cpu / run.tick)
        ratios.append((run.cpu / run.tick) / (base.cpu / base.tick))
        stages.append(run.stages())
    return (statistics.median(cpus), statistics.median(ratios),
            {k: statistics.median(s[k] for s in stages) for k in stages[0]})


# --- the controller's Python per tick ---------------------------------------------------------------

class _TimedMujoco:
    """``mujoco`` as ``dmpctl.sim.simulation`` sees it, with ``mj_step1``/``mj_step2`` timed."""

    def __init__(self, parts: Counter, clock) -> None:
        self._parts, self._clock = parts, clock

    def __getattr__(self, name):
        return getattr(mujoco, name)

    def mj_step1(self, m, d) -> None:
        begin = self._clock()
        mujoco.mj_step1(m, d)
        self._parts["mj_step1"] += self._clock() - begin

    def mj_step2(self, m, d) -> None:
        begin = self._clock()
        mujoco.mj_step2(m, d)
        self._parts["mj_step2"] += self._clock() - begin


def profile_controller(start, repeats: int) -> None:
    """CPU time of the parts of ``Simulation.step`` over the knife window (closed loop), medians;
    each part's timer overhead (measured on an empty call) is taken off."""
    import dmpctl.sim.simulation as simulation_module

    clock = time.process_time
    results = []
    for _ in range(repeats):
        sim = Simulation.load(cutting=CUTTING)
        sim.set_state(start[0], finger_targets=start[1])
        parts = Counter()
        calls = Counter()
        for owner, name in [(sim.controller, "measure"), (sim.controller, "compute"),
                            (sim.controller, "refresh_dynamics"), (sim.cutting, "update"), (sim.mocap, "capture")]:
            original = getattr(owner, name)

            def timed(*args, _f=original, _n=name, **kwargs):
                begin = clock()
                result = _f(*args, **kwargs)
                parts[_n] += clock() - begin
                calls[_n] += 1
                return result
            setattr(owner, name, timed)

        def empty() -> None:
            pass
        begin = clock()
        for _ in range(20000):
            a = clock()
            empty()
            parts["(calibration)"] += clock() - a
        overhead = parts.pop("(calibration)") / 20000
        p, q = sim.tcp_pose("right")
        ticks = 0
        simulation_module.mujoco = _TimedMujoco(parts, clock)
        try:
            begin = clock()
            for offset in ([0.10, 0.0, -0.05], [-0.10, 0.0, 0.05], [0.10, 0.0, -0.05], [-0.10, 0.0, 0.05]):
                p0, q0 = sim.tcp_pose("right")
                sim.submit(ExecuteReference("right", minimum_jerk_reference(p0, q0, p + offset, q, 0.5)))
                sim.run(0.55)
                ticks += 550
            total = clock() - begin
        finally:
            simulation_module.mujoco = mujoco
        calls["mj_step1"] = calls["mj_step2"] = ticks
        # Each timed part's own timer overhead off; the parts nested in measure (refresh) once more.
        for name in parts:
            parts[name] -= calls[name] * overhead
        parts["measure"] -= calls["refresh_dynamics"] * overhead
        total -= sum(calls.values()) * overhead
        parts["step total"] = total
        results.append({k: v / ticks * 1e6 for k, v in parts.items()})
    med = {k: statistics.median(r[k] for r in results) for k in results[0]}
    med["measure (excl. refresh)"] = med["measure"] - med["refresh_dynamics"]
    med["physics"] = med["mj_step1"] + med["mj_step2"]
    med["python"] = med["step total"] - med["physics"]
    med["rest of step (commands, sources, recorders, checks)"] = (
        med["python"] - med["measure"] - med["compute"] - med["update"] - med["capture"])
    period = sim.controller.config.dynamics_period
    print(f"\ncontroller per tick, knife window closed loop (2.2 s), median of {repeats}  [CPU µs/tick]")
    for k in ["step total", "physics", "python", "measure (excl. refresh)", "refresh_dynamics", "compute", "update",
              "capture", "rest of step (commands, sources, recorders, checks)"]:
        label = {"update": "cutting.update", "capture": "mocap.capture", "physics": "physics (mj_step1 + mj_step2)",
                 "python": "python (the rest, split below)",
                 "refresh_dynamics": f"refresh_dynamics (every {period} ticks, averaged)"}.get(k, k)
        print(f"  {label:52s} {med[k]:8.1f}")


# --- main ---------------------------------------------------------------------------------------------

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--variants", type=str, default="", help="comma-separated names (default: all)")
    parser.add_argument("--list", action="store_true", help="list the variants and exit")
    parser.add_argument("--controller", action="store_true", help="profile the controller's Python instead")
    parser.add_argument("--skip-grasp", action="store_true", help="skip the lift-and-shake check (timing only)")
    args = parser.parse_args()
    if args.list:
        for name, v in VARIANTS.items():
            print(f"{name:45s} {v.note}")
        return
    sim = Simulation.load(cutting=CUTTING)
    start_holding(sim, GRIPS)
    start = (sim.get_state(), sim.controller.finger_target.copy())
    if args.controller:
        profile_controller(start, args.repeats)
        return
    names = [n.strip() for n in args.variants.split(",") if n.strip()] or list(VARIANTS)
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variants {unknown}; see --list")
    print(f"full cutting scene (nv {sim.model.nv}), knife in the right hand; medians of {args.repeats} bare replays, "
          "CPU time of this process, each replay paired with one of the baseline")
    print("knife: 3.2 s hold + fast moves; stroke: ~4.9 s, both hands grasping, blade on the kerf; "
          "task: the whole 17.6 s sequence under the controller (one run)")
    head = (f"{'variant':46s} {'knife':>6s} {'/base':>5s} {'stroke':>6s} {'/base':>5s} {'xRT':>5s} {'step12':>6s} "
            f"{'task':>6s} {'phys':>5s} "
            f"{'ncon':>5s} {'nefc':>5s} {'iter':>4s} | " + " ".join(f"{label:>7s}" for label, _ in STAGES)
            + " | drift mv  drift st  cut  lift  slip  ok")
    print(f"{'':46s} {'CPU µs/tick, bare mj_step':>32s} {'':>6s} {'closed loop':>12s}   "
          "stage timers, stroke window, µs/tick  | mm")
    print(head)
    first_pairs = None
    base_model = VARIANTS["baseline"].build()
    base = run_sequence(base_model, start)
    for name in names:
        model = VARIANTS[name].build()
        out = base if name == "baseline" else run_sequence(model, start)
        if name == "baseline":
            model = base_model
        if not args.skip_grasp:
            out.lifted, out.slip, problem = run_grasp_check(model)
            if problem:
                out.diverged = "; ".join(x for x in (out.diverged, "grasp: " + problem) if x)
        if first_pairs is None:
            first_pairs = (name, out.pairs, out.ncon)
        knife = stroke = split = knife_ratio = stroke_ratio = np.nan
        stages = {label: np.nan for label, _ in STAGES}
        if "knife" in out.windows:
            knife, knife_ratio, _ = paired_replay(model, out.windows["knife"], base_model, base.windows["knife"],
                                                  args.repeats)
        if "stroke" in out.windows:
            stroke, stroke_ratio, stages = paired_replay(model, out.windows["stroke"], base_model,
                                                         base.windows["stroke"], args.repeats, cutting=True)
            if name == "baseline":
                split = paired_replay(model, out.windows["stroke"], base_model, base.windows["stroke"],
                                      args.repeats, cutting=True, split=True)[0]
        print(f"{name:46s} {knife * 1e6:6.1f} {knife_ratio:5.2f} {stroke * 1e6:6.1f} {stroke_ratio:5.2f} "
              f"{1e-3 / stroke:5.1f} {split * 1e6:6.1f} "
              f"{out.wall_per_tick * 1e6:6.1f} {out.physics_per_tick * 1e6:5.0f} {out.ncon:5.1f} {out.nefc:5.0f} {out.iterations:4.1f} | "
              + " ".join(f"{stages[label]:7.1f}" for label, _ in STAGES)
              + f" | {out.knife_drift_moves * 1e3:8.2f} {out.knife_drift_stroke * 1e3:8.2f} "
              f"{'yes' if out.cut_through else 'no':>4s} {out.lifted * 1e3:5.0f} {out.slip * 1e3:5.1f} "
              f"{'ok' if out.ok() else 'FAIL'}" + (f"  [{out.diverged[:80]}]" if out.diverged else ""), flush=True)
    if first_pairs is not None:
        name, pairs, ncon = first_pairs
        total = sum(pairs.values())
        print(f"\ncontacts by pair over the whole sequence, variant '{name}' (mean {ncon:.1f} a tick), share:")
        for key, count in pairs.most_common():
            print(f"  {key:45s} {count / total * 100:5.1f} %  ({count / total * ncon:4.1f} a tick)")
    print("\ncolumns: knife/stroke = bare mj_step, CPU µs/tick of the two windows (median); /base = median "
          "ratio to the baseline replayed alternately in 20-tick chunks; xRT = real-time factor of the stroke "
          "window; step12 = the stroke window with mj_step1 + mj_step2 (baseline only); task = CPU µs/tick of "
          "Simulation.step over the whole sequence (one run), phys = its physics share (MuJoCo's timers), "
          "iter = its Newton iterations a tick (all islands); "
          "stage timers of the stroke window (solve = solver + noslip, project = A R for noslip); "
          "drift mv/st = knife drift in the hand through the fast moves / the stroke (bound 5 mm); "
          "lift = eggplant lifted (> 50 mm); slip = eggplant slip in the hand while shaken (< 12 mm)")


if __name__ == "__main__":
    main()
