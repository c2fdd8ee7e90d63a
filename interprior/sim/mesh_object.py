"""A reference object mesh as a simulated rigid body, for scenes built before its physics asset exists.

:class:`MeshObject` puts one free body with a MuJoCo mesh geom into a scene spec (``build_scene`` calls
:meth:`MeshObject.add_to_spec`) and computes the object's SDF grid with libigl.  MuJoCo collides a mesh geom
through its **convex hull** and, by default, derives mass and inertia from that hull at ``density``; that is exact
for boxes and convex objects and a coarse stand-in for concave ones (a table's hull fills the space under its top).
The proper path for concave objects is the asset pipeline's convex decomposition
(``interprior.assets_pipeline.add_object_body``).  Frames: vertices in the object frame (metres, the frame of the
reference ``object.pos/quat``); MuJoCo keeps the body frame = object frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from interprior.geometry.sdf import SdfGrid


@dataclass(frozen=True, eq=False)
class MeshObject:
    vertices: np.ndarray  # (V, 3) m, object frame
    faces: np.ndarray  # (F, 3) int
    name: str = "object"
    max_hull_vertices: int = 2000  # vertices kept (evenly) for MuJoCo's hull computation

    @classmethod
    def from_reference(cls, mesh) -> MeshObject:
        """From an :class:`interprior.reference.schema.ObjectMesh`."""
        return cls(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32), mesh.object_id)

    def add_to_spec(self, spec, body_name: str, cfg, pos=(1.0, 0.0, 0.5)):
        import mujoco

        v = np.asarray(self.vertices, dtype=np.float64)
        if len(v) > self.max_hull_vertices:  # only the hull matters for collision: thin the point set
            v = v[np.linspace(0, len(v) - 1, self.max_hull_vertices).astype(int)]
            extreme = np.unique(np.concatenate([v.argmin(0), v.argmax(0)]))
            v = np.concatenate([v, np.asarray(self.vertices)[extreme]])
        mesh = spec.add_mesh(name=f"{body_name}_mesh")
        mesh.uservert = v.reshape(-1).tolist()
        body = spec.worldbody.add_body(name=body_name, pos=list(pos))
        body.add_freejoint(name=f"{body_name}_root")
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, density=cfg.object_density)
        g.friction = [cfg.object_friction, 0.005, 0.0001]
        return body

    def sdf_grid(self, resolution: int = 40, pad: float = 0.1) -> SdfGrid:
        """Signed distance (m, negative inside; libigl fast winding number sign) on a padded object-frame grid."""
        import igl

        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces, dtype=np.int64)
        lo, hi = v.min(0) - pad, v.max(0) + pad
        axes = [np.linspace(lo[a], hi[a], resolution) for a in range(3)]
        p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        out = igl.signed_distance(p, v, f, sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER)
        d = np.asarray(out[0]).reshape(resolution, resolution, resolution)
        return SdfGrid(origin=lo, spacing=(hi - lo) / (resolution - 1), values=d.astype(np.float16))
