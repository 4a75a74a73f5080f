"""Recording a demonstration: one arm and the tracked objects sampled at every tick of the
simulation, whoever teaches (the scripted teacher or a person in the viewer)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from dmpctl.errors import DmpctlError
from dmpctl.robot.contract import CONTROL_RATE_HZ
from dmpctl.task.recording import Recording

if TYPE_CHECKING:
    from dmpctl.sim import Simulation


def applied_force_slices(model) -> list[slice]:
    """Where ``qfrc_applied`` and ``xfrc_applied`` sit in an ``mjSTATE_INTEGRATION`` vector."""
    import mujoco

    slices, offset = [], 0
    for bit in range(15):
        element = 1 << bit
        if not element & int(mujoco.mjtState.mjSTATE_INTEGRATION):
            continue
        size = mujoco.mj_stateSize(model, element)
        if element in (int(mujoco.mjtState.mjSTATE_QFRC_APPLIED), int(mujoco.mjtState.mjSTATE_XFRC_APPLIED)):
            slices.append(slice(offset, offset + size))
        offset += size
    return slices


class StepRecorder:
    """Samples one arm and the tracked objects at every tick: call :meth:`before_tick` before
    ``sim.step()`` and :meth:`after_tick` after it; :meth:`finish` makes the :class:`Recording`.

    Row k holds what the tick measured (``mj_step1``: state before its integration), so
    ``state_start`` is the state before the first tick and ``state_end`` the state before the
    last one, exactly the states the first and last rows describe (snapshots are taken before
    the teacher sets the tick's force, an input). The teacher lets go at the last sample: the
    applied forces of ``state_end`` are zero, so the next step starts with no force left over.
    """

    def __init__(self, sim: Simulation, side: str, object_bodies: dict[str, str], capacity: int = 20000) -> None:
        self.sim, self.side = sim, side
        self.arm = sim.index.side_index(side)
        self.object_names = tuple(object_bodies)
        self._bodies = np.array([sim.model.body(b).id for b in object_bodies.values()], dtype=int)
        self._rows = np.empty((capacity, 7 + 15 + 3 + 4 + 7 * len(self._bodies)))
        self._targets = np.empty((capacity, 15))  # the fingers' commanded joints (hand_target)
        self._wrench = np.empty((capacity, 6))  # what the hand pressed with (hand_wrench)
        self._finger_force = np.empty((capacity, 5))  # each finger's contact force (finger_force)
        from dmpctl.sim.contact_wrench import HandContactSensor

        self._contacts = HandContactSensor(sim.model, sim.index)
        self._state = np.empty(0)
        self.state_start: np.ndarray | None = None
        self.n = 0

    def before_tick(self) -> None:
        self._state = self.sim.get_state()
        if self.state_start is None:
            self.state_start = self._state

    def after_tick(self) -> None:
        if self.n == len(self._rows):
            self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
            self._targets = np.concatenate([self._targets, np.empty_like(self._targets)])
            self._wrench = np.concatenate([self._wrench, np.empty_like(self._wrench)])
            self._finger_force = np.concatenate([self._finger_force, np.empty_like(self._finger_force)])
        ctrl, d, arm = self.sim.controller, self.sim.data, self.arm
        row = self._rows[self.n]
        row[0:7] = ctrl.q[arm]
        row[7:22] = ctrl.fingers[arm]
        self._targets[self.n] = ctrl.finger_target[arm]
        self._contacts.measure(d)
        self._wrench[self.n] = self._contacts.wrench[arm]
        self._finger_force[self.n] = self._contacts.finger_force[arm]
        row[22:25] = ctrl.tcp_position[arm]
        row[25:29] = ctrl.tcp_quaternion[arm]
        poses = row[29:].reshape(-1, 7)
        poses[:, :3] = d.xpos[self._bodies]
        poses[:, 3:] = d.xquat[self._bodies]
        self.n += 1

    def finish(self, task: str, step: str, created_by: str, extra: dict[str, Any]) -> Recording:
        import mujoco

        if self.n < 2:
            raise DmpctlError(f"{self.side}.{step}: nothing was recorded (start and stop the recording with Space)")
        rows = self._rows[: self.n]
        state_end = self._state.copy()
        for part in applied_force_slices(self.sim.model):
            state_end[part] = 0.0
        return Recording(
            task=task, step=step, arm=self.side,
            t=np.arange(self.n) / CONTROL_RATE_HZ,
            arm_q=rows[:, 0:7], hand_q=rows[:, 7:22], hand_target=self._targets[: self.n],
            hand_wrench=self._wrench[: self.n], finger_force=self._finger_force[: self.n], tcp_pos=rows[:, 22:25], tcp_quat=rows[:, 25:29],
            objects=rows[:, 29:].reshape(self.n, -1, 7), object_names=self.object_names,
            rate_hz=CONTROL_RATE_HZ, source="simulated", created_by=created_by,
            state_start=self.state_start, state_end=state_end, state_spec=int(mujoco.mjtState.mjSTATE_INTEGRATION),
            extra=extra,
        )
