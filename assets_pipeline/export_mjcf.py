"""MJCF export and the scene helper :func:`add_object_body`, both through ``mujoco.MjSpec``.

One collision geom per convex hull (MuJoCo collides each mesh as its convex hull, so the visual mesh as collider
would put an invisible lid on a mug: docs/measurements.md §12), the visual mesh as a non-colliding geom (group 2),
and explicit inertia from the object's mass properties at the given density (hull masses overlap and would
overestimate the mass by 0-12 %).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from interprior.assets_pipeline.asset import ObjectAsset

VISUAL_GROUP = 2
COLLISION_GROUP = 3


def add_object_body(spec, asset: ObjectAsset, name: str, density: float = 200.0, friction: float = 0.9,
                    free: bool = True, pos=(0.0, 0.0, 0.0), quat=(1.0, 0.0, 0.0, 0.0), parent=None,
                    mesh_root: str | Path | None = None, visual: bool = True):
    """Add the object as a body ``name`` (with a free joint ``name + "_free"`` when ``free``) to ``spec``.

    Args:
        spec: a ``mujoco.MjSpec`` (the scene); meshes are added as ``<name>_hull<i>`` / ``<name>_visual``.
        asset: a built :class:`ObjectAsset`.
        density: kg/m³ (mass and inertia come from the object's own volume, not from overlapping hulls).
        friction: sliding friction of every collision geom (torsional 0.005, rolling 0.0001).
        pos, quat: body pose in the parent frame (m, wxyz).
        parent: parent ``MjsBody``; default the world body.
        mesh_root: when given, mesh files are referenced relative to it (for a portable MJCF next to the asset);
            default absolute paths.
    Returns the new ``MjsBody``.
    """
    import mujoco

    root = Path(mesh_root) if mesh_root is not None else None

    def ref(p: Path) -> str:
        return str(p.relative_to(root)) if root is not None else str(p)

    parent = parent if parent is not None else spec.worldbody
    body = parent.add_body(name=name, pos=list(pos), quat=list(quat))
    mass, com, inertia = asset.mass.at_density(density)
    body.explicitinertial = True
    body.mass = float(mass)
    body.ipos = com.tolist()
    body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    if free:
        body.add_freejoint(name=f"{name}_free")
    for i, hp in enumerate(asset.hull_paths):
        mname = f"{name}_hull{i:03d}"
        spec.add_mesh(name=mname, file=ref(hp))
        body.add_geom(name=mname, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mname, group=COLLISION_GROUP,
                      friction=[friction, 0.005, 0.0001], condim=3, density=0.0, rgba=[0.8, 0.5, 0.3, 0.0])
    if visual:
        vname = f"{name}_visual"
        vm = spec.add_mesh(name=vname, file=ref(asset.visual_mesh_path))
        vm.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # open scans have no valid volume
        body.add_geom(name=vname, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=vname, group=VISUAL_GROUP,
                      contype=0, conaffinity=0, density=0.0, rgba=[0.75, 0.7, 0.6, 1.0])
    return body


def build_object_spec(asset: ObjectAsset, density: float = 200.0, friction: float = 0.9, mesh_root=None):
    """A standalone MjSpec holding just the object (free body named after the object, no floor)."""
    import mujoco

    spec = mujoco.MjSpec()
    spec.modelname = asset.object_id
    spec.option.timestep = 0.002
    add_object_body(spec, asset, asset.object_id, density=density, friction=friction, free=True, mesh_root=mesh_root)
    return spec


def write_mjcf(asset: ObjectAsset, path: str | Path, density: float = 200.0, friction: float = 0.9) -> Path:
    """Write ``<object_id>.xml`` with mesh paths relative to the XML's folder; returns the path."""
    path = Path(path)
    spec = build_object_spec(asset, density, friction, mesh_root=path.parent)
    spec.meshdir = str(path.parent)
    spec.compile()  # fail here, not in the user's scene
    spec.meshdir = ""  # relative mesh files resolve against the XML's own folder when loaded from file
    cwd = os.getcwd()
    os.chdir(path.parent)  # to_xml recompiles; let it find the relative mesh files
    try:
        xml = spec.to_xml()
    finally:
        os.chdir(cwd)
    path.write_text(xml)
    return path


def hull_vertex_heights(model, data, body_name: str) -> np.ndarray:
    """World z (m) of every collision-mesh vertex of ``body_name`` in the current state (for floor checks)."""
    import mujoco

    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    zs = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != bid or model.geom_contype[g] == 0 or model.geom_dataid[g] < 0:
            continue
        mid = model.geom_dataid[g]
        a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        v = model.mesh_vert[a:a + n]
        R = data.geom_xmat[g].reshape(3, 3)
        zs.append((v @ R.T + data.geom_xpos[g])[:, 2])
    return np.concatenate(zs) if zs else np.zeros(0)
