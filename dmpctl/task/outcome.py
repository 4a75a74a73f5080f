"""A run's outcome: the task file's checks (:mod:`dmpctl.task.checks`) on what the run did and
the physics state it ended in (``dmpctl run`` prints it; ``run.json`` keeps it)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl.task.checks import Check, Outcome, RunFacts, demonstrated_steps, evaluate, generic_checks
from dmpctl.task.recording import Recording
from dmpctl.task.runlog import ExecutionLog, RunStop

if TYPE_CHECKING:
    from dmpctl.sim import Simulation
    from dmpctl.task.loading import TaskFile

__all__ = ["Outcome", "SimulatedFinalState", "evaluate_run"]

#: The pull that tells a cut through from one that is not: upwards on the end piece, this many
#: times its weight, for this many ticks; the halves part when the piece moves more than 1 cm.
PULL_WEIGHTS, PULL_TICKS, PARTED = 4.0, 150, 0.01


class SimulatedFinalState:
    """:class:`dmpctl.task.checks.FinalState` read from a simulation (not advanced: the pull runs
    on a copy of its state)."""

    def __init__(self, task_file: TaskFile, sim: Simulation) -> None:
        self.task, self.sim = task_file.task, sim
        self._awake: Any = None  # mujoco.MjData, made on first use

    def _awake_data(self):
        """The final state on a copy with every island awake. With island sleeping on, MuJoCo
        generates no contacts between sleeping trees, so an object at rest on another (a box in
        its tray) would read 0 N in the simulation's own data; a fresh copy of the state starts
        awake, and one forward pass finds its contacts and their forces."""
        if self._awake is None:
            import mujoco

            m = self.sim.model
            self._awake = mujoco.MjData(m)
            mujoco.mj_setState(m, self._awake, self.sim.get_state(), mujoco.mjtState.mjSTATE_INTEGRATION)
            self._awake.ctrl[:] = self.sim.data.ctrl
            mujoco.mj_forward(m, self._awake)
        return self._awake

    def _body(self, name: str) -> str:
        objects = self.task.scene.objects
        return objects[name].body if name in objects else name  # left_hand / right_hand are bodies

    def contact_force(self, a: str, b: str) -> float:
        return float(np.linalg.norm(self.sim.contact_force(self._body(a), self._body(b), data=self._awake_data())))

    def bounding_box(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """The corners of the object's geoms' axis-aligned boxes (MuJoCo's ``geom_aabb``), in the
        object's body frame, over the body and its subtree."""
        m, d = self.sim.model, self.sim.data
        root = m.body(self._body(name)).id
        bodies = {b for b in range(m.nbody) if b == root or _descends(m, b, root)}
        rotation, origin = d.xmat[root].reshape(3, 3), d.xpos[root]
        corners = []
        for g in range(m.ngeom):
            if m.geom_bodyid[g] not in bodies:
                continue
            centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            box = centre + half * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            world = d.geom_xpos[g] + box @ d.geom_xmat[g].reshape(3, 3).T
            corners.append((world - origin) @ rotation)
        if not corners:
            return np.zeros(3), np.zeros(3)
        points = np.concatenate(corners)
        return points.min(axis=0), points.max(axis=0)

    def cut(self, pull: bool) -> tuple[float, bool, bool | None]:
        import mujoco

        cutting = self.sim.cutting
        if cutting is None:
            return 0.0, False, None
        if not pull:
            return cutting.depth, cutting.cut_through, None
        m, d = self.sim.model, self.sim.data
        end_id, kept_id = cutting.end_body, cutting.kept_body
        copy = mujoco.MjData(m)
        mujoco.mj_setState(m, copy, self.sim.get_state(), mujoco.mjtState.mjSTATE_INTEGRATION)
        copy.ctrl[:] = d.ctrl
        mujoco.mj_forward(m, copy)
        before = copy.xpos[end_id] - copy.xpos[kept_id]
        weight = m.body_mass[end_id] * -m.opt.gravity[2]
        force = PULL_WEIGHTS * weight * np.array([0.0, 0.0, 1.0])
        for _ in range(PULL_TICKS):
            copy.xfrc_applied[end_id, :3] = force
            mujoco.mj_step(m, copy)
        after = copy.xpos[end_id] - copy.xpos[kept_id]
        parts = bool(np.linalg.norm(after - before) > PARTED) if np.all(np.isfinite(after)) else None
        return cutting.depth, cutting.cut_through, parts


def _descends(model, body: int, root: int) -> bool:
    while body > 0:
        body = int(model.body_parentid[body])
        if body == root:
            return True
    return False


def check_now(task_file: TaskFile, name: str, recordings: Sequence[Recording], executions: Sequence[ExecutionLog],
              sim: Simulation) -> Check:
    """One of the task's checks (by name) on the run so far: its recordings and executions up to
    now and the simulation as it is (not advanced: a pull runs on a copy). What ``repeat: {until}``
    asks after each complete execution of its step."""
    from dmpctl.task.checks import KINDS
    from dmpctl.task.recording import load

    entry = next(e for e in task_file.task.checks or [] if e.title == name)  # consistency: it exists
    demonstrations: dict[str, Recording] = {}
    for ref in demonstrated_steps([entry]):
        path = task_file.recording_path(*ref.split(".", 1))
        if path.exists():
            demonstrations[ref] = load(path)
    facts = RunFacts(recordings, executions, None, demonstrations, SimulatedFinalState(task_file, sim))
    return KINDS[entry.kind](entry.title, entry.spec, facts)


def evaluate_run(task_file: TaskFile, recordings: Sequence[Recording], executions: Sequence[ExecutionLog],
                 stop: RunStop | None, sim: Simulation | None) -> Outcome:
    """The task's checks (or the generic verdict) on a run of ``task_file`` that left ``sim`` in
    its final state (no physics is judged after a blow-up: nothing in it is valid)."""
    from dmpctl.task.recording import load

    entries = task_file.task.checks
    demonstrations: dict[str, Recording] = {}
    for ref in demonstrated_steps(entries or []):
        path = task_file.recording_path(*ref.split(".", 1))
        if path.exists():
            demonstrations[ref] = load(path)
    final = None if sim is None or (stop is not None and stop.kind == "diverged") else SimulatedFinalState(task_file, sim)
    facts = RunFacts(recordings, executions, stop, demonstrations, final)
    return generic_checks(task_file.task, facts) if entries is None else evaluate(entries, facts)
