"""USD export with UsdPhysics (usd-core): a rigid body with mass properties and convex-hull colliders.

Layout (docs/measurements.md §12): ``/physicsScene`` (UsdPhysics.Scene, gravity -z), ``/<id>`` Xform with
RigidBodyAPI + MassAPI (mass, centre of mass, principal inertia + axes), ``/<id>/visual`` mesh, and per hull
``/<id>/collision/hull_###`` (purpose ``guide``) with CollisionAPI + MeshCollisionAPI approximation
``convexHull``.  Stage: z-up, metres.  usd-core has no PhysxSchema; Isaac-specific attributes are not written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from interprior.assets_pipeline.asset import ObjectAsset

from interprior.geometry.rotations import matrix_to_quat


def _mesh_prim(stage, path: str, V: np.ndarray, F: np.ndarray):
    from pxr import UsdGeom, Vt

    m = UsdGeom.Mesh.Define(stage, path)
    m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(V, np.float32)))
    m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(F), 3, np.int32)))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(F, np.int32).ravel()))
    m.CreateSubdivisionSchemeAttr("none")
    return m


def write_usd(asset: ObjectAsset, path: str | Path, density: float = 200.0, friction: float = 0.9) -> Path:
    from pxr import Gf, Usd, UsdGeom, UsdPhysics, UsdShade

    path = Path(path)
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    scene = UsdPhysics.Scene.Define(stage, "/physicsScene")
    scene.CreateGravityDirectionAttr(Gf.Vec3f(0, 0, -1))
    scene.CreateGravityMagnitudeAttr(9.81)
    name = asset.object_id if asset.object_id[:1].isalpha() else f"obj_{asset.object_id}"
    name = "".join(c if c.isalnum() or c == "_" else "_" for c in name)
    root = UsdGeom.Xform.Define(stage, f"/{name}")
    stage.SetDefaultPrim(root.GetPrim())
    UsdPhysics.RigidBodyAPI.Apply(root.GetPrim())
    mass, com, inertia = asset.mass.at_density(density)
    evals, evecs = np.linalg.eigh(inertia)
    if np.linalg.det(evecs) < 0:
        evecs[:, 0] *= -1
    q = matrix_to_quat(evecs)  # wxyz
    mapi = UsdPhysics.MassAPI.Apply(root.GetPrim())
    mapi.CreateMassAttr(float(mass))
    mapi.CreateCenterOfMassAttr(Gf.Vec3f(*map(float, com)))
    mapi.CreateDiagonalInertiaAttr(Gf.Vec3f(*map(float, evals)))
    mapi.CreatePrincipalAxesAttr(Gf.Quatf(float(q[0]), float(q[1]), float(q[2]), float(q[3])))
    mat = UsdShade.Material.Define(stage, f"/{name}/physicsMaterial")
    mapi_mat = UsdPhysics.MaterialAPI.Apply(mat.GetPrim())
    mapi_mat.CreateStaticFrictionAttr(float(friction))
    mapi_mat.CreateDynamicFrictionAttr(float(friction))
    vis = asset.load_visual()
    _mesh_prim(stage, f"/{name}/visual", vis.vertices, vis.faces)
    UsdGeom.Scope.Define(stage, f"/{name}/collision")
    for i, h in enumerate(asset.load_hulls()):
        m = _mesh_prim(stage, f"/{name}/collision/hull_{i:03d}", h.vertices, h.faces)
        m.CreatePurposeAttr(UsdGeom.Tokens.guide)
        UsdPhysics.CollisionAPI.Apply(m.GetPrim())
        UsdPhysics.MeshCollisionAPI.Apply(m.GetPrim()).CreateApproximationAttr(UsdPhysics.Tokens.convexHull)
        UsdShade.MaterialBindingAPI.Apply(m.GetPrim()).Bind(mat, UsdShade.Tokens.weakerThanDescendants, "physics")
    stage.GetRootLayer().customLayerData = {"interprior_object_id": asset.object_id}
    stage.GetRootLayer().Save()
    return path
