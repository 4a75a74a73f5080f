"""A run's time series for Rerun, buffered: on the sampled ticks only numbers are copied, one row
per buffer, into preallocated numpy arrays (:class:`SeriesBuffer`: commanded and actual TCP
poses, fingers and their targets, contact force, cut depth, blade force; :class:`BodyPoses`: the
moving bodies' poses), and sending a buffer logs each entity's rows as columns on the
``sim_time`` timeline, one ``send_columns`` per entity (:func:`send_scalars`). Per-call
``rr.log`` at 1 kHz costs about 140 µs a tick, columns well under 1 µs (shared/guides).

Also here: the series' names in the viewer (:func:`log_series_lines`) and a planned execution's
DMP phase and forcing term (:func:`dmp_terms`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl.robot.contract import SIDES
from dmpctl.viz.rerun_scene import xyzw

if TYPE_CHECKING:
    import mujoco

    from dmpctl.dmp import PoseDMP
    from dmpctl.sim import Simulation

TIMELINE = "sim_time"
FINGER_COLUMNS = [f"{finger}_j{j}" for finger in ("thumb", "index", "middle", "ring", "little") for j in range(3)]

# Per-arm layout of one row of the series buffer.
_ARM_FIELDS = {"commanded_position": 3, "actual_position": 3, "commanded_quaternion": 4, "actual_quaternion": 4,
               "fingers": 15, "finger_targets": 15, "contact_force": 3}
_ARM_WIDTH = sum(_ARM_FIELDS.values())


def _arm_slices() -> dict[str, slice]:
    out, start = {}, 0
    for name, width in _ARM_FIELDS.items():
        out[name] = slice(start, start + width)
        start += width
    return out


_ARM_SLICES = _arm_slices()


def send_scalars(rec: Any, entity: str, times: list, block: np.ndarray) -> None:
    """``block`` (n, k): k series of one entity at n times (one send_columns)."""
    import rerun as rr

    n, k = block.shape
    rec.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=np.ascontiguousarray(block).ravel()).partition([k] * n))


def log_series_lines(rec: Any) -> None:
    """Name every series of the run (static ``SeriesLines``): per arm, and the task's."""
    import rerun as rr

    for side in SIDES:
        base = f"arms/{side}"
        for entity, names in (("position/commanded", ["x", "y", "z"]), ("position/actual", ["x", "y", "z"]),
                              ("orientation/commanded", ["w", "x", "y", "z"]), ("orientation/actual", ["w", "x", "y", "z"]),
                              ("tracking_error", ["position (mm)", "orientation (deg)"]),
                              ("fingers/actual", FINGER_COLUMNS), ("fingers/target", FINGER_COLUMNS),
                              ("contact_force", ["x (N)", "y (N)", "z (N)"]), ("dmp/phase", ["phase"]),
                              ("dmp/forcing", ["f x", "f y", "f z"])):
            rec.log(f"{base}/{entity}", rr.SeriesLines(names=[f"{side} {entity} {n}" for n in names]), static=True)
    rec.log("task/cut_depth", rr.SeriesLines(names=["cut depth (mm)"]), static=True)
    rec.log("task/blade_force", rr.SeriesLines(names=["blade normal force on the kerf (N)"]), static=True)


class SeriesBuffer:
    """``rows`` preallocated samples of the series: per arm the commanded and actual TCP pose,
    fingers and their targets and the contact force (``arm``), and the cut depth and blade force
    (``task``); ``n`` of them hold data."""

    def __init__(self, rows: int = 0) -> None:
        self.t = np.empty(rows)
        self.arm = np.empty((rows, 2, _ARM_WIDTH))
        self.task = np.empty((rows, 2))
        self.n = 0

    @property
    def capacity(self) -> int:
        return len(self.t)

    def add(self, sim: Simulation, timestep: float) -> float:
        """Copy the controller's numbers of the latest tick into the next row (there must be
        room); returns the sample's time."""
        k = self.n
        ctrl = sim.controller
        # the controller measured these at the tick's start, before the integration advanced the time
        self.t[k] = t = sim.data.time - timestep
        np.concatenate((ctrl.position_target, ctrl.tcp_position, ctrl.quaternion_target, ctrl.tcp_quaternion,
                        ctrl.fingers, ctrl.finger_target, ctrl.external_wrench[:, :3]), axis=1, out=self.arm[k])
        task = self.task[k]
        cutting = sim.cutting  # None: the scene has no cutting model (and maybe no userdata)
        task[0] = 0.0 if cutting is None else cutting.depth
        task[1] = 0.0 if cutting is None else cutting.last_normal_force
        self.n = k + 1
        return t

    def actual_positions(self, start: int) -> np.ndarray:
        """(rows, 2, 3) float32: the actual TCP positions of the samples from ``start`` on."""
        return self.arm[start:self.n, :, _ARM_SLICES["actual_position"]].astype(np.float32)

    def send(self, rec: Any) -> None:
        """Send the samples as columns (one ``send_columns`` per entity, the tracking error
        computed here) and empty the buffer."""
        import rerun as rr

        from dmpctl.maths import quat_angle

        n = self.n
        times = [rr.TimeColumn(TIMELINE, duration=self.t[:n].copy())]
        arm = self.arm[:n]
        for a, side in enumerate(SIDES):
            values = {name: arm[:, a, sl] for name, sl in _ARM_SLICES.items()}
            error = np.stack((1e3 * np.linalg.norm(values["commanded_position"] - values["actual_position"], axis=1),
                              np.degrees(quat_angle(values["commanded_quaternion"], values["actual_quaternion"]))), axis=1)
            for entity, block in (("position/commanded", values["commanded_position"]),
                                  ("position/actual", values["actual_position"]),
                                  ("orientation/commanded", values["commanded_quaternion"]),
                                  ("orientation/actual", values["actual_quaternion"]),
                                  ("tracking_error", error), ("fingers/actual", values["fingers"]),
                                  ("fingers/target", values["finger_targets"]), ("contact_force", values["contact_force"])):
                send_scalars(rec, f"arms/{side}/{entity}", times, block)
        send_scalars(rec, "task/cut_depth", times, 1e3 * self.task[:n, :1])
        send_scalars(rec, "task/blade_force", times, self.task[:n, 1:2])
        self.n = 0


class BodyPoses:
    """``rows`` preallocated samples of the poses of the ``bodies`` (model indices) that can
    move, sent as transforms of their entities ``paths``; ``n`` of them hold data."""

    def __init__(self, rows: int = 0, bodies: np.ndarray | None = None, paths: list[str] | None = None) -> None:
        self.bodies = np.empty(0, dtype=int) if bodies is None else bodies
        self.paths = paths or []
        self.t = np.empty(rows)
        self.position = np.empty((rows, len(self.bodies), 3))
        self.quaternion = np.empty((rows, len(self.bodies), 4))
        self.n = 0

    @property
    def capacity(self) -> int:
        return len(self.t)

    def add(self, data: mujoco.MjData, timestep: float) -> None:
        """Copy the bodies' poses of the latest tick into the next row (there must be room)."""
        k = self.n
        self.t[k] = data.time - timestep  # kinematics of the tick's start (mj_step1)
        np.take(data.xpos, self.bodies, axis=0, out=self.position[k])
        np.take(data.xquat, self.bodies, axis=0, out=self.quaternion[k])
        self.n = k + 1

    def send(self, rec: Any) -> None:
        """Send the samples as one column of transforms per body and empty the buffer."""
        import rerun as rr

        m = self.n
        times = [rr.TimeColumn(TIMELINE, duration=self.t[:m].copy())]
        positions = self.position[:m].astype(np.float32)
        quaternions = xyzw(self.quaternion[:m]).astype(np.float32)
        for j, path in enumerate(self.paths):
            rec.send_columns(path, indexes=times,
                             columns=rr.Transform3D.columns(translation=positions[:, j], quaternion=quaternions[:, j]))
        self.n = 0


def dmp_terms(primitive: PoseDMP, motion: Any, stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (n,), the phase x(t) (n,) and the position part's forcing term f(x) (n, 3) of a
    planned execution (:class:`dmpctl.task.planning.PlannedMotion` of ``primitive``), exactly as
    its rollout computed them: same duration, same start and goal, same scale of the forcing.
    ``stride``: every stride-th sample only (computed for those alone)."""
    position = primitive.position
    t_all = np.asarray(motion.t, dtype=float)
    t = t_all[::stride]
    phase = np.exp(-position.alpha_x * t / t_all[-1])
    start = np.concatenate((motion.position[0], motion.fingers[0]))
    goal = np.concatenate((motion.goal.position, motion.goal_fingers))
    forcing = position.forcing(phase, position.forcing_scale(start, goal))  # the rollout's own scale
    return t, phase, forcing[:, :3]
