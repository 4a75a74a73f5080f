"""A deterministic cutting model for the eggplant (objects.xml).

The eggplant is two bodies joined by the weld ``eggplant_cut``. The blade collides with nothing
of the eggplant but a thin *kerf floor* at the cut plane (collision bits in objects.xml). While
the blade presses on the floor (normal force F_n) and slides along it (speed |v_slide|), the cut
deepens by

    Δdepth = k · max(F_n − F_0, 0) · |v_slide| · dt,

and the floor moves down with it (the block shrinks). At full depth (the eggplant's diameter) the weld is switched
off and the floor stops colliding: the halves are then free to part.

The cut goes in from above: until it starts, the floor is kept on top of the eggplant however the
eggplant has rolled (a roll angle about its axis); once it has started, that direction is fixed in
the eggplant's material.

State: the depth and the direction live in ``data.userdata[0:2]`` and the cut-through in
``data.eq_active``, all part of ``mj_getState(..., mjSTATE_INTEGRATION)``, so a reset or restore
carries them. The kerf floor's pose and collision bits are derived from them (``sync``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

DEPTH_SLOT = 0  # index in data.userdata: cut depth, m
DIRECTION_SLOT = 1  # the cut's direction: roll angle of the floor about the eggplant's axis, rad
#: Ticks between checks of the eggplant's roll before the cut starts (it rolls slowly, if at all).
ROLL_CHECK_PERIOD = 10


@dataclass
class CuttingParameters:
    #: Depth per newton above threshold per metre slid, 1/N.
    rate: float = 0.025
    #: Normal force below which the blade only rubs, N.
    force_threshold: float = 2.0
    #: The cut is through when the floor is this close to the bottom of the eggplant: the blade
    #: cannot go lower than the surface the eggplant lies on, the last skin tears, m.
    skin: float = 0.004


class CuttingModel:
    """Updates the cut once a tick from the blade–kerf contact sensor (after ``mj_step2``)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData,
                 parameters: CuttingParameters | None = None) -> None:
        if model.nuserdata <= DIRECTION_SLOT:
            raise ValueError("the scene needs <size nuserdata> >= 2 for the cut state")
        self.model, self.data = model, data
        self.parameters = parameters or CuttingParameters()
        self.kerf_geom = model.geom("eggplant_kerf").id
        self.kerf_body = model.body("eggplant_kerf").id
        self.weld = model.equality("eggplant_cut").id
        self.kept_body = model.body("eggplant").id
        sensor = model.sensor("blade_on_kerf")
        self._sensor = slice(sensor.adr[0], sensor.adr[0] + sensor.dim[0])
        self._found = int(sensor.adr[0])
        # MuJoCo's arrays as views made once (an attribute of MjData builds a new view each time).
        self._userdata, self._sensordata = data.userdata, data.sensordata
        self._ticks = 0
        self._edge_site = model.site("knife_edge").id
        self._knife_body = model.body("knife").id
        self._kerf_contype = int(model.geom_contype[self.kerf_geom])
        # The floor starts at the top of the eggplant's cross-section and ends at its bottom.
        self.radius = float(model.geom("eggplant_neck").size[0])
        self.full_depth = 2.0 * self.radius - self.parameters.skin
        self._cut_x = float(model.body_pos[self.kerf_body, 0])
        self._synced = (-1.0, 0.0)
        self._velocity = np.zeros(6)
        self._kerf_velocity = np.zeros(6)
        self.last_normal_force = 0.0
        self.last_slide_speed = 0.0
        self.sync()

    @property
    def depth(self) -> float:
        return float(self.data.userdata[DEPTH_SLOT])

    @property
    def cut_through(self) -> bool:
        return not bool(self.data.eq_active[self.weld])

    def sync(self) -> None:
        """Put the kerf floor where the state says (call after restoring a state)."""
        if self.depth == 0.0:
            self._roll_to_top()
        depth = self.depth
        roll = float(self.data.userdata[DIRECTION_SLOT])
        depth = min(depth, self.full_depth)
        # The uncut block reaches from the cut's floor (radius - depth) to the bottom (-radius).
        centre = -0.5 * depth
        m = self.model
        # The block shrinks inside its body's compiled bounding volume; the body moves and turns.
        m.geom_size[self.kerf_geom, 2] = self.radius - 0.5 * depth
        m.body_pos[self.kerf_body] = [self._cut_x, -np.sin(roll) * centre, np.cos(roll) * centre]
        m.body_quat[self.kerf_body] = [np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0]
        m.geom_contype[self.kerf_geom] = 0 if self.cut_through else self._kerf_contype
        self._synced = (self.data.userdata[DEPTH_SLOT], self.data.userdata[DIRECTION_SLOT])

    def _roll_to_top(self) -> None:
        """Before the cut starts, turn the floor to the top of the eggplant (it may have rolled)."""
        up_local = self.data.xmat[self.kept_body].reshape(3, 3)[2]  # world z in the body frame
        roll = float(np.arctan2(-up_local[1], up_local[2]))
        if abs(roll - self.data.userdata[DIRECTION_SLOT]) > 1e-3:
            self.data.userdata[DIRECTION_SLOT] = roll

    def update(self) -> None:
        userdata = self._userdata
        self._ticks += 1
        if userdata[DEPTH_SLOT] == 0.0 and self._ticks % ROLL_CHECK_PERIOD == 0:
            self._roll_to_top()
        synced = self._synced
        if userdata[DEPTH_SLOT] != synced[0] or userdata[DIRECTION_SLOT] != synced[1]:
            self.sync()  # the cut advanced, turned, or the state was restored
        if self._sensordata[self._found] == 0.0:  # no blade on the floor (none at all once through)
            self.last_normal_force = 0.0
            self.last_slide_speed = 0.0
            return
        d = self.data
        reading = d.sensordata[self._sensor]
        m = self.model
        normal = d.geom_xmat[self.kerf_geom].reshape(3, 3)[:, 2]  # the floor's up, world frame
        normal_force = abs(float(reading[1:4] @ normal))
        # Velocity of the blade edge relative to the eggplant point under it, world frame.
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._edge_site, self._velocity, 0)
        point = d.site_xpos[self._edge_site]
        # Velocity of the eggplant's material point under the edge (rigid-body transport).
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, self.kept_body, self._kerf_velocity, 0)
        omega, v_body = self._kerf_velocity[:3], self._kerf_velocity[3:]
        v_point = v_body + _cross(omega, point - d.xpos[self.kept_body])
        relative = self._velocity[3:] - v_point
        slide = relative - (relative @ normal) * normal
        slide_speed = float(np.sqrt(slide @ slide))
        self.last_normal_force = normal_force
        self.last_slide_speed = slide_speed
        p = self.parameters
        growth = p.rate * max(normal_force - p.force_threshold, 0.0) * slide_speed * m.opt.timestep
        if growth > 0.0:
            depth = min(self.depth + growth, self.full_depth)
            d.userdata[DEPTH_SLOT] = depth
            if depth >= self.full_depth:
                d.eq_active[self.weld] = 0
            self.sync()


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors with np.cross's products and differences (the same result to the
    bit), without its generic axis handling: about 50 µs a call, at every tick of a stroke."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
