"""The MuJoCo scene as Rerun entities: every visible geom as a Rerun primitive in its geom's frame
(:func:`geom_shape`), under one entity per body ``world/bodies/BODY/GEOM``, logged once and
static (:func:`log_scene`); the bodies that can move get their transforms over time from the
logger (:class:`~dmpctl.viz.rerun_series.BodyPoses`), the others one static transform.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import mujoco

#: MuJoCo geom groups drawn by default (MuJoCo's viewer shows 0-2; Darias keeps collision geoms in 3).
VISUAL_GROUPS = (0, 1, 2)
#: Half extent (m) drawn for an infinite MuJoCo plane (size 0).
PLANE_EXTENT = 2.0


def xyzw(wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo's (w, x, y, z) quaternions as Rerun's (x, y, z, w)."""
    wxyz = np.asarray(wxyz, dtype=float)
    return np.concatenate((wxyz[..., 1:], wxyz[..., :1]), axis=-1)


def log_scene(rec: Any, model: mujoco.MjModel, data: mujoco.MjData | None = None,
              groups: tuple[int, ...] = VISUAL_GROUPS) -> tuple[list[str], np.ndarray]:
    """Log the model's geoms once (static) to the recording stream ``rec`` under
    ``world/bodies/BODY``; bodies that can move (a joint in their chain, or mocap) get their
    transforms from the logger's samples, the others one static transform (from ``data``, or the
    model's default pose). Returns every body's entity path and the indices of the moving ones."""
    import mujoco
    import rerun as rr

    if data is None:
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    names = [model.body(b).name or f"body_{b}" for b in range(model.nbody)]
    body_paths = [f"world/bodies/{name}" for name in names]
    moving = (model.body_weldid != 0) | (model.body_mocapid >= 0) | (model.body_mocapid[model.body_weldid] >= 0)
    for b in np.flatnonzero(~moving):
        rec.log(body_paths[b], rr.Transform3D(translation=data.xpos[b], quaternion=xyzw(data.xquat[b])), static=True)  # type: ignore[arg-type]  # rerun types quaternion= as Quaternion only; it takes any xyzw array
    for g in range(model.ngeom):
        if model.geom_group[g] not in groups:
            continue
        shape = geom_shape(model, g)
        if shape is None:
            continue
        rgba = model.mat_rgba[model.geom_matid[g]] if model.geom_matid[g] >= 0 else model.geom_rgba[g]
        if rgba[3] <= 0:
            continue
        path = f"{body_paths[model.geom_bodyid[g]]}/{model.geom(g).name or f'geom_{g}'}"
        rec.log(path, rr.Transform3D(translation=model.geom_pos[g], quaternion=xyzw(model.geom_quat[g])), static=True)  # type: ignore[arg-type]  # rerun types quaternion= as Quaternion only; it takes any xyzw array
        shape_kind, fields = shape
        rec.log(path, getattr(rr, shape_kind)(colors=[np.round(rgba * 255).astype(np.uint8)], **fields), static=True)
    return body_paths, np.flatnonzero(moving)


def geom_shape(model: mujoco.MjModel, g: int) -> tuple[str, dict[str, Any]] | None:
    """The Rerun archetype and fields of a MuJoCo geom, in the geom's frame (None: not drawn)."""
    import mujoco

    kind = model.geom_type[g]
    size = model.geom_size[g]
    types = mujoco.mjtGeom
    if kind == types.mjGEOM_BOX:
        return "Boxes3D", {"half_sizes": [size]}
    if kind == types.mjGEOM_SPHERE:
        return "Ellipsoids3D", {"half_sizes": [[size[0]] * 3], "fill_mode": "solid"}
    if kind == types.mjGEOM_ELLIPSOID:
        return "Ellipsoids3D", {"half_sizes": [size], "fill_mode": "solid"}
    if kind == types.mjGEOM_CAPSULE:  # MuJoCo: centred on the geom's z; Rerun: from the origin along +z
        return "Capsules3D", {"lengths": [2 * size[1]], "radii": [size[0]], "translations": [[0.0, 0.0, -size[1]]]}
    if kind == types.mjGEOM_CYLINDER:  # both centred on z
        return "Cylinders3D", {"lengths": [2 * size[1]], "radii": [size[0]], "fill_mode": "solid"}
    if kind == types.mjGEOM_PLANE:
        half = [size[0] or PLANE_EXTENT, size[1] or PLANE_EXTENT, 0.0005]
        return "Boxes3D", {"half_sizes": [half], "centers": [[0.0, 0.0, -0.0005]], "fill_mode": "solid"}
    if kind == types.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        face_start, face_count = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        return "Mesh3D", {"vertex_positions": model.mesh_vert[start:start + count],
                          "triangle_indices": model.mesh_face[face_start:face_start + face_count]}
    return None  # height fields and SDFs are not drawn
