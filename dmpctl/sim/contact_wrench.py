"""What each hand presses with: the contact wrench at its TCP and each finger's contact force.

A taught press is a force, not a pose: the teacher pushes the palm onto the eggplant, the
eggplant onto the board, the blade into the flesh, and the recorded TCP stops where the contact
stopped it. To press the same way, an execution under the impedance controller needs that force
too (:mod:`dmpctl.task.learning` turns it into the pose the spring must aim at, F = K d). The
sensor measures it the way a wrist force-torque sensor behind the palm would, but without the
person's own grip: the sum of MuJoCo's contact forces between the hand's bodies (palm and
fingers) and every body that is not the robot, as

    f = −Σ_c f_c,        τ = −Σ_c (p_c − p_tcp) × f_c,

where ``f_c`` is the force contact ``c`` exerts on the hand at its point ``p_c``: the wrench the
hand applies *to what it touches* (a palm pressing down on the table: f_z < 0), about the TCP,
world-aligned. An object held in the hand counts: carrying the eggplant the hand pushes up with
its weight. Each finger's force is the sum of the normal forces on its links.

MuJoCo only: the contacts of ``mj_step``'s last ``mj_forward`` (``data.contact``,
``mj_contactForce``). Contacts among the robot's own bodies are left out.
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np

from dmpctl.robot.contract import FINGERS
from dmpctl.robot.index import RobotIndex

#: The kernel's one signature, any layout ('A'): MuJoCo's contact fields are strided views into its
#: contact structs, contiguous only when there are none, and a second compilation for those would
#: stall the 1 kHz loop of ``dmpctl serve`` at its first recorded tick (half a second, measured).
_SIGNATURE = ("void(int64, int32[:, :], int32[:], int32[:], float64[:, :], float64[:, :], float64[:], int32[:], int64[:], "
              "int64[:], boolean[:], float64[:, :], float64[:, :], float64[:, :])")


@numba.njit(_SIGNATURE, cache=True, nogil=True)
def _accumulate(n_contacts: int, geom: np.ndarray, efc_address: np.ndarray, dim: np.ndarray, frame: np.ndarray,
                pos: np.ndarray, efc_force: np.ndarray, geom_body: np.ndarray, hand_of: np.ndarray, finger_of: np.ndarray,
                robot: np.ndarray, tcp: np.ndarray, wrench: np.ndarray, finger_force: np.ndarray) -> None:
    """The module docstring's sums over elliptic-cone contacts, one contact at a time (compiled):
    the contact-frame force is ``efc_force``'s first rows at the contact's address."""
    wrench[:] = 0.0
    finger_force[:] = 0.0
    for i in range(n_contacts):
        adr = efc_address[i]
        if adr < 0:
            continue
        b1, b2 = geom_body[geom[i, 0]], geom_body[geom[i, 1]]
        for end in range(2):
            mine, other = (b2, b1) if end == 1 else (b1, b2)
            side = hand_of[mine]
            if side < 0 or robot[other]:
                continue
            normal = efc_force[adr]
            t1 = efc_force[adr + 1] if dim[i] >= 3 else 0.0
            t2 = efc_force[adr + 2] if dim[i] >= 3 else 0.0
            sign = 1.0 if end == 1 else -1.0  # the contact force acts on geom2 along +normal
            f = np.empty(3)
            for a in range(3):
                f[a] = sign * (frame[i, a] * normal + frame[i, 3 + a] * t1 + frame[i, 6 + a] * t2)
            r0, r1, r2 = pos[i, 0] - tcp[side, 0], pos[i, 1] - tcp[side, 1], pos[i, 2] - tcp[side, 2]
            wrench[side, 0] -= f[0]
            wrench[side, 1] -= f[1]
            wrench[side, 2] -= f[2]
            wrench[side, 3] -= r1 * f[2] - r2 * f[1]
            wrench[side, 4] -= r2 * f[0] - r0 * f[2]
            wrench[side, 5] -= r0 * f[1] - r1 * f[0]
            finger = finger_of[mine]
            if finger >= 0:
                finger_force[side, finger] += abs(normal)


class HandContactSensor:
    """Per tick, the wrench each hand applies to its surroundings and its fingers' contact forces.

    ``kernel``: "compiled" (numba: a few microseconds a tick; elliptic cones, the shipped scene's)
    or "numpy" (the same sums vectorized, and the only one for pyramidal cones, through
    ``mj_contactForce``); the tests hold them to each other.
    """

    def __init__(self, model: mujoco.MjModel, index: RobotIndex, kernel: str = "compiled") -> None:
        if kernel not in ("compiled", "numpy"):
            raise ValueError(f"unknown kernel {kernel!r}: compiled or numpy")
        self.model, self.index = model, index
        self.kernel = kernel if model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC else "numpy"
        n_sides = len(index.sides)
        # hand_of[b]: which side's hand body b belongs to (-1: none); finger_of[b]: its finger (-1: palm or none)
        self._hand_of = np.full(model.nbody, -1, dtype=int)
        self._finger_of = np.full(model.nbody, -1, dtype=int)
        robot = np.zeros(model.nbody, dtype=bool)
        for s, side in enumerate(index.sides):
            hand = model.body(f"{side}_hand").id
            base = model.body(f"{side}_base").id
            for b in range(model.nbody):
                if _descends(model, b, hand):
                    self._hand_of[b] = s
                    name = model.body(b).name
                    for f, finger in enumerate(FINGERS):
                        if name.startswith(f"{side}_{finger}_"):
                            self._finger_of[b] = f
                if _descends(model, b, base):
                    robot[b] = True
        robot[model.body("torso").id] = True
        self._robot = robot
        self._geom_body = model.geom_bodyid.copy()
        self.wrench = np.zeros((n_sides, 6))
        self.finger_force = np.zeros((n_sides, len(FINGERS)))

    def measure(self, data: mujoco.MjData) -> None:
        """Fill :attr:`wrench` (sides, 6) and :attr:`finger_force` (sides, 5) from ``data``'s contacts."""
        if self.kernel == "compiled":
            n = data.ncon
            contacts = data.contact
            _accumulate(n, contacts.geom, contacts.efc_address, contacts.dim, contacts.frame, contacts.pos, data.efc_force,
                        self._geom_body, self._hand_of, self._finger_of, self._robot, data.site_xpos[self.index.tcp_site],
                        self.wrench, self.finger_force)
            return
        self.wrench[:] = 0.0
        self.finger_force[:] = 0.0
        n = data.ncon
        if n == 0:
            return
        contacts = data.contact
        bodies = self._geom_body[contacts.geom[:n]]  # (n, 2)
        hand = self._hand_of[bodies]
        # one hand on one side of the contact, something not of the robot on the other
        touching = (hand >= 0) & ~self._robot[bodies[:, ::-1]] & (contacts.efc_address[:n] >= 0)[:, None]
        rows = np.flatnonzero(touching.any(axis=1))
        if rows.size == 0:
            return
        local = self._local_forces(data, rows)  # (k, 3) normal, tangent, tangent
        on_second = np.einsum("kji,kj->ki", contacts.frame[rows].reshape(-1, 3, 3), local)  # geom1 on geom2, world
        tcp = data.site_xpos[self.index.tcp_site]
        for end, sign in ((1, 1.0), (0, -1.0)):
            mine = touching[rows, end]
            if not mine.any():
                continue
            side = hand[rows[mine], end]
            on_hand = sign * on_second[mine]
            lever = contacts.pos[rows[mine]] - tcp[side]
            np.add.at(self.wrench[:, :3], side, -on_hand)  # views: the sums land in self.wrench
            np.add.at(self.wrench[:, 3:], side, -np.cross(lever, on_hand))
            finger = self._finger_of[bodies[rows[mine], end]]
            on_finger = finger >= 0
            np.add.at(self.finger_force, (side[on_finger], finger[on_finger]), np.abs(local[mine, 0][on_finger]))

    def _local_forces(self, data: mujoco.MjData, rows: np.ndarray) -> np.ndarray:
        """The contact-frame forces of ``rows``: read off ``efc_force`` with elliptic cones (where
        they are its first three rows), from ``mj_contactForce`` with pyramidal ones."""
        contacts = data.contact
        local = np.zeros((len(rows), 3))
        if self.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC:
            adr, dim = contacts.efc_address[rows], contacts.dim[rows]
            local[:, 0] = data.efc_force[adr]
            friction = dim >= 3
            local[friction, 1] = data.efc_force[adr[friction] + 1]
            local[friction, 2] = data.efc_force[adr[friction] + 2]
            return local
        force = np.zeros(6)
        for k, i in enumerate(rows):
            mujoco.mj_contactForce(self.model, data, int(i), force)
            local[k] = force[:3]
        return local


def _descends(model: mujoco.MjModel, body: int, ancestor: int) -> bool:
    """Whether ``body`` is ``ancestor`` or lies in its subtree."""
    while True:
        if body == ancestor:
            return True
        if body == 0:
            return False
        body = int(model.body_parentid[body])
