"""Objects' footprints on the table: the rectangle each object resting on the table covers (the
box its geoms span, seen from above, in its gravity-aligned frame), and whether two of them come
closer than :data:`CLEARANCE` (a separating-axis test)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dmpctl.maths import matrix_from_quat
from dmpctl.task.frames import Pose
from dmpctl.task.schema import Task

if TYPE_CHECKING:
    from dmpctl.sim import Simulation

#: m between the footprints of two objects on the table.
CLEARANCE = 0.01
#: An object whose lowest point is this close to the table top rests on it (the knife in the hand does not).
ON_TABLE = 0.02


@dataclass(frozen=True)
class Footprint:
    """The rectangle an object covers on the table, in its gravity-aligned frame: x and y bounds (m)."""

    low: np.ndarray  # (2,)
    high: np.ndarray  # (2,)

    def corners(self, pose: Pose) -> np.ndarray:
        """(4, 2) world xy corners when the object is at ``pose``."""
        from dmpctl.task.frames import gravity_aligned

        frame = gravity_aligned(pose)
        rotation = matrix_from_quat(frame.quaternion)[:2, :2]
        (x0, y0), (x1, y1) = self.low, self.high
        local = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        return frame.position[:2] + local @ rotation.T


def _separated(a: np.ndarray, b: np.ndarray, clearance: float) -> bool:
    """Separating-axis test of two convex polygons (corner arrays), grown by ``clearance``."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for edge in edges:
            axis = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
            pa, pb = a @ axis, b @ axis
            if pa.max() + clearance <= pb.min() or pb.max() + clearance <= pa.min():
                return True
    return False


def overlaps(poses: Mapping[str, Pose], footprints: Mapping[str, Footprint],
             clearance: float = CLEARANCE) -> tuple[str, str] | None:
    """The first pair of table objects (those with a footprint) whose footprints at ``poses``
    (world poses, e.g. after a placement) come closer than ``clearance``, else None."""
    names = [name for name in poses if name in footprints]
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if not _separated(footprints[a].corners(poses[a]), footprints[b].corners(poses[b]), clearance):
                return a, b
    return None


def footprints(task: Task, sim: Simulation) -> dict[str, Footprint]:
    """The table footprint of every object that rests on the table now (the held knife does not)."""
    from dmpctl.task.frames import gravity_aligned, to_frame

    m, d = sim.model, sim.data
    unit_box = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    result = {}
    for name, obj in task.scene.objects.items():
        corners = []
        for body in sim.welded_bodies(obj.body):
            for g in range(m.body_geomadr[body], m.body_geomadr[body] + m.body_geomnum[body]):
                if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                    continue  # visual only
                centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
                local = centre + unit_box * half
                corners.append(d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T)
        if not corners:
            continue
        world = np.concatenate(corners)
        if world[:, 2].min() > task.scene.table_height + ON_TABLE:
            continue
        frame = gravity_aligned((d.xpos[m.body(obj.body).id], d.xquat[m.body(obj.body).id]))
        local = to_frame((world, np.tile([1.0, 0, 0, 0], (len(world), 1))), frame).position
        result[name] = Footprint(local[:, :2].min(axis=0), local[:, :2].max(axis=0))
    return result
