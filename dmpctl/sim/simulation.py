"""The simulated robot: MuJoCo physics and the commanded robot (:mod:`dmpctl.sim.robot`) stepped
together at 1 kHz.

One tick: take the queued commands, ``mj_step1`` (kinematics, mass matrix, bias forces), advance
each arm's trajectory source, compute torques and safety, record, ``mj_step2`` (constraints and
integration), then check the physics, update the cut (when the scene has a cutting model), sample
motion capture. Nothing here resets the state by itself.

A scene is the Darias plus whatever its author puts in it: nothing here needs an object of the
shipped scene. Features of a task's physics are turned on by naming their parts: a cutting model
(``cutting=CuttingSpec(...)``), objects held from the start (:mod:`dmpctl.sim.held_start`).

    sim = Simulation.load()
    sim.submit(ExecuteReference("left", reference, record=True, result=future))
    sim.run(reference.duration + 0.5)
    recording = future.result()
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from dmpctl.robot.contract import CONTROL_PERIOD
from dmpctl.robot.files import DEFAULT_SCENE_XML
from dmpctl.robot.index import RobotIndex
from dmpctl.sim.controller import ControllerConfig
from dmpctl.sim.cutting import CuttingModel, CuttingSpec
from dmpctl.sim.plant import InterfacePlant, MujocoPlant, SimulatedDarias
from dmpctl.sim.robot import Robot, minimum_jerk
from dmpctl.sim.safety import SimulationDiverged
from dmpctl.sim.tracking import MotionCapture, MotionCaptureSettings

__all__ = ["SCENE_PATH", "Simulation", "free_bodies", "minimum_jerk", "model_digest"]

log = logging.getLogger("dmpctl.sim")

SCENE_PATH = DEFAULT_SCENE_XML
#: Where the controller's kinematics and dynamics come from: MuJoCo's own forward pass, or
#: Pinocchio from the joint state alone (the robot behind its interface, as a real Darias is).
DYNAMICS = ("mujoco", "pinocchio")


#: The arrays of a compiled model that make its physics (what two copies of a scene must agree on).
_DIGESTED = ("body_parentid", "body_pos", "body_quat", "body_mass", "body_inertia", "body_ipos", "body_iquat",
             "jnt_type", "jnt_bodyid", "jnt_range", "dof_damping", "dof_armature", "geom_type", "geom_bodyid", "geom_size",
             "geom_pos", "geom_quat", "geom_friction", "eq_type", "eq_obj1id", "eq_obj2id", "key_qpos", "names")


def model_digest(model: mujoco.MjModel) -> str:
    """A short fingerprint of a compiled scene's physics: its bodies, their masses and inertias,
    joints, geoms (shape, size, friction), equalities, keyframes, names and time step. A client
    that judges a server's run in its own copy of the scene compares it with the server's, so a
    box 2 cm larger under the same name is not judged as the other box."""
    import hashlib

    digest = hashlib.sha256(np.array([model.opt.timestep, *model.opt.gravity]).tobytes())
    for name in _DIGESTED:
        digest.update(np.ascontiguousarray(getattr(model, name)).tobytes())
    return digest.hexdigest()[:16]


def free_bodies(model: mujoco.MjModel) -> tuple[str, ...]:
    """The named bodies whose first joint is free (the loose objects of a scene), in model order."""
    free = mujoco.mjtJoint.mjJNT_FREE
    return tuple(model.body(b).name for b in range(1, model.nbody)
                 if model.body_jntnum[b] and model.jnt_type[model.body_jntadr[b]] == free and model.body(b).name)


class Simulation(Robot):
    """The commanded robot (:class:`~dmpctl.sim.robot.Robot`) in MuJoCo's physics at 1 kHz.

    ``cutting``: the scene's cuttable object and tool (``sim.cutting`` is then its
    :class:`~dmpctl.sim.cutting.CuttingModel`, else None and nothing of a cut is required).
    ``tracked``: the bodies motion capture follows (``sim.mocap``); default: every body of the
    scene with a free joint. ``dynamics``: where the controller's kinematics and dynamics come
    from, MuJoCo's forward pass of the tick (the fast default) or ``"pinocchio"``: the controller
    then sees the simulated Darias only through :class:`~dmpctl.robot.interface.RobotIO` (joint
    state in, torques and finger targets out, :class:`~dmpctl.sim.plant.SimulatedDarias`) and
    computes the rest from Pinocchio, as it would on the real robot.
    """

    simulated = True

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, config: ControllerConfig | None = None,
                 cutting: CuttingSpec | None = None, mocap: MotionCaptureSettings | None = None,
                 tracked: Sequence[str] | None = None, dynamics: str = "mujoco") -> None:
        if not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET:
            raise ValueError("the scene must disable autoreset (<flag autoreset=\"disable\"/>)")
        if abs(model.opt.timestep - CONTROL_PERIOD) > 1e-12:
            raise ValueError(f"the scene's timestep must be {CONTROL_PERIOD} s (1 kHz control)")
        if dynamics not in DYNAMICS:
            raise ValueError(f"dynamics {dynamics!r}: one of {', '.join(DYNAMICS)}")
        self.model, self.data = model, data
        self.index = RobotIndex.from_model(model)
        self.dynamics = dynamics
        plant = MujocoPlant(model, data, self.index) if dynamics == "mujoco" else InterfacePlant(SimulatedDarias(model, data, self.index))
        super().__init__(plant, config, hold=False)
        self.cutting = None if cutting is None else CuttingModel(model, data, cutting)
        self.mocap = MotionCapture(model, data, bodies=free_bodies(model) if tracked is None else tuple(tracked),
                                   settings=mocap)
        self._qvel = data.qvel
        self._ones_nv = np.ones(model.nv)
        self._initialise_targets()

    @classmethod
    def load(cls, scene: str | Path = SCENE_PATH, keyframe: str | None = "home", **kwargs) -> Simulation:
        """Load the scene (default ``robots/darias/scene.xml``), start from a keyframe; ``kwargs``
        as the constructor's (``config``, ``cutting``, ``mocap``, ``tracked``, ``dynamics``)."""
        model = mujoco.MjModel.from_xml_path(str(scene))
        data = mujoco.MjData(model)
        if keyframe is not None:
            mujoco.mj_resetDataKeyframe(model, data, model.key(keyframe).id)
        mujoco.mj_forward(model, data)
        return cls(model, data, **kwargs)

    # --- state ----------------------------------------------------------------------------------

    def _initialise_targets(self) -> None:
        """Every arm holds its current pose; fingers hold their current positions."""
        mujoco.mj_forward(self.model, self.data)
        if isinstance(self.plant, InterfacePlant):
            self.plant.begin_tick()  # the joint state read (its mj_step1 integrates nothing)
        super()._initialise_targets()
        self.tick = int(round(self.data.time / CONTROL_PERIOD))

    def get_state(self) -> np.ndarray:
        """The full integration state (incl. userdata, where a cut keeps its depth, and eq_active)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def set_state(self, state: np.ndarray, finger_targets: np.ndarray | None = None) -> None:
        """Restore a state from ``get_state``; the arms then hold where they are.

        The finger targets are controller state, not physics: pass the saved ones
        (``controller.finger_target``) to keep a grasp squeezing; by default the fingers hold
        their current positions (which lets a squeezing grasp relax).
        """
        mujoco.mj_setState(self.model, self.data, np.asarray(state, float), mujoco.mjtState.mjSTATE_INTEGRATION)
        self.mocap.reset()
        self._end_recordings()
        self._initialise_targets()  # runs mj_forward
        if self.cutting is not None:
            self.cutting.sync()
        if finger_targets is not None:
            self.controller.finger_target[:] = finger_targets

    def reset_robot_home(self) -> None:
        """Robot joints to the ``home`` keyframe, objects and the cut untouched."""
        key = self.model.key("home").id
        ix = self.index
        qpos = np.concatenate([ix.arm_qpos.ravel(), ix.hand_qpos.ravel()])
        self.data.qpos[qpos] = self.model.key_qpos[key][qpos]
        self.data.qvel[np.concatenate([ix.arm_dof.ravel(), ix.hand_dof.ravel()])] = 0.0
        self._end_recordings()
        self._initialise_targets()

    def welded_bodies(self, body: str) -> list[int]:
        """The body and every body welded to it (an active weld equality): they move together."""
        m, d = self.model, self.data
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

    def place_body(self, body: str, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Put a free body at a pose (world frame, wxyz) at rest, the bodies welded to it moved
        rigidly with it; motion capture starts again from the new state."""
        from dmpctl.maths.rotations import matrix_from_quat, quat_multiply, quat_normalize

        m, d = self.model, self.data
        try:
            b = m.body(body).id
        except KeyError:
            raise ValueError(f"no body {body!r} in the scene") from None
        new_quaternion = quat_normalize(quaternion)
        old_position, old_quaternion = d.xpos[b].copy(), d.xquat[b].copy()
        rotation = matrix_from_quat(new_quaternion) @ matrix_from_quat(old_quaternion).T
        turn = quat_normalize(quat_multiply(new_quaternion, np.array([1.0, -1, -1, -1]) * old_quaternion))
        for g in self.welded_bodies(body):
            joint = m.body_jntadr[g]
            if m.body_jntnum[g] != 1 or m.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
                raise ValueError(f"body {m.body(g).name!r} has no free joint: it cannot be placed")
            q, v = m.jnt_qposadr[joint], m.jnt_dofadr[joint]
            d.qpos[q:q + 3] = np.asarray(position, float) + rotation @ (d.qpos[q:q + 3] - old_position)
            d.qpos[q + 3:q + 7] = quat_normalize(quat_multiply(turn, d.qpos[q + 3:q + 7]))
            d.qvel[v:v + 6] = 0.0
        mujoco.mj_forward(m, d)
        self.mocap.reset()

    # --- the 1 kHz tick -------------------------------------------------------------------------

    def _after_tick(self) -> None:
        """After the physics step: the NaN check, the cut, motion capture."""
        d = self.data
        # A NaN anywhere reaches the velocities within a step (a dot product: no Python wrapper).
        if not math.isfinite(np.dot(self._qvel, self._ones_nv)):
            for arm in range(len(self.sides)):
                self._arm_source[arm] = None
            self._update_active()
            self._end_recordings()
            raise SimulationDiverged(
                f"the physics diverged at t = {d.time:.3f} s (NaN/inf in qpos or qvel); "
                "the state is left as it is, nothing was reset")
        cutting = self.cutting
        if cutting is not None:
            cutting.update()
        mocap = self.mocap
        if d.time + 1e-9 >= mocap.next_capture:  # (what capture() checks first, without the call)
            mocap.capture()

    # --- reading --------------------------------------------------------------------------------

    def contact_force(self, bodies_a: str | list[str], bodies_b: str | list[str] | None = None,
                      data: mujoco.MjData | None = None) -> np.ndarray:
        """Net contact force (3,), world frame, that bodies ``b`` (default: anything) exert on
        bodies ``a``; names are bodies, each taken with its whole subtree. ``data``: read these
        contacts instead of the simulation's own (e.g. a copy of its state, all islands awake)."""
        m, d = self.model, self.data if data is None else data
        set_a = self._subtree_bodies(bodies_a)
        set_b = None if bodies_b is None else self._subtree_bodies(bodies_b)
        total = np.zeros(3)
        wrench = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.efc_address < 0:
                continue
            b1, b2 = m.geom_bodyid[c.geom[0]], m.geom_bodyid[c.geom[1]]
            if b1 in set_a and (set_b is None or b2 in set_b) and b2 not in set_a:
                sign = -1.0  # contact force acts on geom2 along +normal; on geom1 it is opposite
            elif b2 in set_a and (set_b is None or b1 in set_b) and b1 not in set_a:
                sign = 1.0
            else:
                continue
            mujoco.mj_contactForce(m, d, i, wrench)
            total += sign * (c.frame.reshape(3, 3).T @ wrench[:3])
        return total

    def _subtree_bodies(self, names: str | list[str]) -> set[int]:
        names = [names] if isinstance(names, str) else names
        roots = {self.model.body(n).id for n in names}
        out = set()
        for b in range(self.model.nbody):
            a = b
            while True:
                if a in roots:
                    out.add(b)
                    break
                if a == 0:
                    break
                a = self.model.body_parentid[a]
        return out
