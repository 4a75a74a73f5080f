"""A deterministic cutting model: a tool's edge presses and slides on an object and cuts it.

A scene with a cuttable object names its parts in a :class:`CuttingSpec` (MJCF names; the
task file's ``scene.cutting``): the object is two bodies, the part kept and the end piece,
joined by a weld. The tool's blade collides with nothing of the object but a *kerf* block of
the uncut flesh under the cut, a geom in a body of its own whose parent is the kept part (the
shipped scene: the eggplant, ``robots/darias/objects.xml``). While the blade presses on the
kerf (normal force F_n, read from a contact sensor between the two) and its edge slides along it
(speed |v_slide|), the cut deepens by

    Δdepth = k · max(F_n − F_0, 0) · |v_slide| · dt,

and the kerf's top moves down with it (the block shrinks). At full depth (the diameter of the
object's cross-section less a skin) the weld is switched off and the kerf stops colliding: the
halves are then free to part.

The cut goes in from above, across the kept part's local x axis at the kerf body's x: until it
starts, the kerf is kept on top of the object however the object has rolled (a roll angle about
its x axis); once it has started, that direction is fixed in the object's material.

State: the depth and the direction live in ``data.userdata[0:2]`` (the scene needs
``<size nuserdata="2"/>`` or more) and the cut-through in ``data.eq_active``, all part of
``mj_getState(..., mjSTATE_INTEGRATION)``, so a reset or restore carries them. The kerf's pose
and collision bits are derived from them (``sync``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

DEPTH_SLOT = 0  # index in data.userdata: cut depth, m
DIRECTION_SLOT = 1  # the cut's direction: roll angle of the kerf about the kept part's x, rad
#: Ticks between checks of the object's roll before the cut starts (it rolls slowly, if at all).
ROLL_CHECK_PERIOD = 10


@dataclass
class CuttingParameters:
    #: Depth per newton above threshold per metre slid, 1/N.
    rate: float = 0.025
    #: Normal force below which the blade only rubs, N.
    force_threshold: float = 2.0
    #: The cut is through when the kerf's top is this close to the bottom of the object: the
    #: blade cannot go lower than the surface the object lies on, the last skin tears, m.
    skin: float = 0.004


@dataclass(frozen=True)
class CuttingSpec:
    """The parts of a scene the cutting model reads and moves, by MJCF name, and its parameters.

    The shipped task's (``tasks/cut_eggplant.yaml``, ``scene.cutting``): kept ``eggplant``, end
    piece ``eggplant_end``, weld ``eggplant_cut``, kerf ``eggplant_kerf``, sensor
    ``blade_on_kerf``, tool ``knife`` with edge site ``knife_edge``, section ``eggplant_neck``.
    """

    #: Body of the part the cut keeps; the cut is across its local x axis.
    kept_body: str
    #: Body of the piece cut off, welded to the kept part until the cut is through.
    end_body: str
    #: The weld (an equality) between the two, switched off at full depth.
    weld: str
    #: Geom (a box) of the uncut flesh the blade presses on, in a body of its own whose parent is
    #: ``kept_body``; that body's x is where the cut is. The model shrinks the box and moves the body.
    kerf_geom: str
    #: Contact sensor between the blade and the kerf, ``data="found force"`` (4 values).
    sensor: str
    #: Body of the tool and the site on its edge whose sliding cuts.
    tool_body: str
    edge_site: str
    #: Geom whose radius (``size[0]``) is the object's at the cut: full depth = 2 r − skin.
    radius_geom: str
    parameters: CuttingParameters = field(default_factory=CuttingParameters)


def _lookup(model: mujoco.MjModel, kind: str, name: str, role: str) -> int:
    """The id of a named element of the scene, or a ValueError naming the role it plays."""
    try:
        return int(getattr(model, kind)(name).id)
    except KeyError:
        raise ValueError(f"the cutting model's {role}: the scene has no {kind} {name!r}") from None


def sliding_speed(relative_velocity: np.ndarray, normal: np.ndarray) -> float:
    """|v_slide|: the speed of the edge along the kerf's surface (unit ``normal``): the relative
    velocity with its normal component removed. Pressing straight in slides nothing, so it cuts
    nothing however hard it presses; only sawing along the surface cuts."""
    slide = relative_velocity - (relative_velocity @ normal) * normal
    return float(np.sqrt(slide @ slide))


class CuttingModel:
    """Updates the cut once a tick from the blade–kerf contact sensor (after ``mj_step2``).

    ``kept_body``, ``end_body``, ``tool_body``, ``kerf_body``, ``kerf_geom``, ``weld`` and
    ``edge_site`` are the ids of the spec's parts; ``spec`` is the spec itself."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, spec: CuttingSpec) -> None:
        if model.nuserdata <= DIRECTION_SLOT:
            raise ValueError("the cutting model keeps its state in userdata[0:2]: the scene needs <size nuserdata=\"2\"/> or more")
        self.model, self.data, self.spec = model, data, spec
        self.parameters = spec.parameters
        self.kept_body = _lookup(model, "body", spec.kept_body, "kept part")
        self.end_body = _lookup(model, "body", spec.end_body, "end piece")
        self.weld = _lookup(model, "equality", spec.weld, "weld")
        self.kerf_geom = _lookup(model, "geom", spec.kerf_geom, "kerf")
        self.kerf_body = int(model.geom_bodyid[self.kerf_geom])
        if self.kerf_body == self.kept_body or model.body_parentid[self.kerf_body] != self.kept_body:
            raise ValueError(f"the cutting model's kerf {spec.kerf_geom!r} must be in a body of its own, a child of {spec.kept_body!r}")
        sensor = model.sensor(_lookup(model, "sensor", spec.sensor, "contact sensor"))
        if sensor.type[0] != mujoco.mjtSensor.mjSENS_CONTACT or sensor.dim[0] != 4:
            raise ValueError(f"the cutting model's sensor {spec.sensor!r} must be a contact sensor with data=\"found force\"")
        self._sensor = slice(sensor.adr[0], sensor.adr[0] + sensor.dim[0])
        self._found = int(sensor.adr[0])
        # MuJoCo's arrays as views made once (an attribute of MjData builds a new view each time).
        self._userdata, self._sensordata = data.userdata, data.sensordata
        self._ticks = 0
        self.tool_body = _lookup(model, "body", spec.tool_body, "tool")
        self.edge_site = self._edge_site = _lookup(model, "site", spec.edge_site, "edge")
        self._kerf_contype = int(model.geom_contype[self.kerf_geom])
        # The kerf's top starts at the top of the object's cross-section and ends at its bottom.
        self.radius = float(model.geom_size[_lookup(model, "geom", spec.radius_geom, "section"), 0])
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
        """Put the kerf where the state says (call after restoring a state)."""
        if self.depth == 0.0:
            self._roll_to_top()
        depth = self.depth
        roll = float(self.data.userdata[DIRECTION_SLOT])
        depth = min(depth, self.full_depth)
        # The uncut block reaches from the cut's bottom (radius - depth) to the bottom (-radius).
        centre = -0.5 * depth
        m = self.model
        # The block shrinks inside its body's compiled bounding volume; the body moves and turns.
        m.geom_size[self.kerf_geom, 2] = self.radius - 0.5 * depth
        m.body_pos[self.kerf_body] = [self._cut_x, -np.sin(roll) * centre, np.cos(roll) * centre]
        m.body_quat[self.kerf_body] = [np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0]
        m.geom_contype[self.kerf_geom] = 0 if self.cut_through else self._kerf_contype
        self._synced = (self.data.userdata[DEPTH_SLOT], self.data.userdata[DIRECTION_SLOT])

    def _roll_to_top(self) -> None:
        """Before the cut starts, turn the kerf to the top of the object (it may have rolled)."""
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
        if self._sensordata[self._found] == 0.0:  # no blade on the kerf (none at all once through)
            self.last_normal_force = 0.0
            self.last_slide_speed = 0.0
            return
        d = self.data
        reading = d.sensordata[self._sensor]
        m = self.model
        normal = d.geom_xmat[self.kerf_geom].reshape(3, 3)[:, 2]  # the kerf's up, world frame
        normal_force = abs(float(reading[1:4] @ normal))
        # Velocity of the blade edge relative to the object's point under it, world frame.
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._edge_site, self._velocity, 0)
        point = d.site_xpos[self._edge_site]
        # Velocity of the object's material point under the edge (rigid-body transport).
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, self.kept_body, self._kerf_velocity, 0)
        omega, v_body = self._kerf_velocity[:3], self._kerf_velocity[3:]
        v_point = v_body + _cross(omega, point - d.xpos[self.kept_body])
        slide_speed = sliding_speed(self._velocity[3:] - v_point, normal)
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
