"""A reference object mesh as a simulated rigid body.

:class:`MeshObject` puts one free body into a scene spec (``build_scene`` calls :meth:`MeshObject.add_to_spec`).
Two cases, chosen by what the reference file holds under ``/objects/<id>``:

* **with the asset pipeline's additions** (``interprior assets build --corpus corpus.h5`` stored ``hulls/``,
  ``sdf/`` and the mass properties): one convex mesh geom per hull (CoACD, <= 64), mass, centre of mass and inertia
  of the object's own volume at the scene's density (not of overlapping hulls), and the stored SDF grid;
* **the bare mesh**: MuJoCo collides a mesh geom through its **convex hull** and derives mass and inertia from that
  hull, and the SDF grid is computed here with libigl.  Exact for boxes and convex objects, a coarse stand-in for
  concave ones: a table's hull fills the space under its top (hands cannot reach under it) and weighs 5x the table
  (measured on the InterMimic large table: 28.9 kg vs 5.6 kg at density 200).  :func:`hull_status` says which case
  applies, and training warns about the second.

Frames: vertices in the object frame (metres, the frame of the reference ``object.pos/quat``); MuJoCo keeps the body
frame = object frame.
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
    hulls: tuple = ()  # convex pieces, each (Vi, 3) m object frame; empty: collide through the mesh's hull
    volume_m3: float | None = None  # the object's own volume (mass = density x volume) when hulls are given
    com: np.ndarray | None = None  # (3,) m object frame
    inertia_unit_density: np.ndarray | None = None  # (3, 3) kg m^2 per kg/m^3 about the COM, object axes
    sdf: SdfGrid | None = None  # stored grid (object frame); None: computed by :meth:`sdf_grid`

    @classmethod
    def from_reference(cls, mesh) -> MeshObject:
        """From an :class:`interprior.reference.schema.ObjectMesh`, with its hulls, mass properties and SDF grid
        when the asset pipeline stored them."""
        ex, at = mesh.extra, mesh.attrs
        keys = sorted(k for k in ex if k.startswith("hulls/") and k.endswith("/vertices"))
        hulls = tuple(np.asarray(ex[k], dtype=np.float64) for k in keys)
        mass_ok = hulls and all(k in at for k in ("volume_m3", "com", "inertia_unit_density"))
        sdf = None
        if all(f"sdf/{k}" in ex for k in ("values", "origin", "spacing")):
            sdf = SdfGrid(origin=np.asarray(ex["sdf/origin"]), spacing=np.asarray(ex["sdf/spacing"]),
                          values=np.asarray(ex["sdf/values"]))
        return cls(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int32), mesh.object_id,
                   hulls=hulls if mass_ok else (),
                   volume_m3=float(at["volume_m3"]) if mass_ok else None,
                   com=np.asarray(at["com"], dtype=np.float64).reshape(3) if mass_ok else None,
                   inertia_unit_density=np.asarray(at["inertia_unit_density"], dtype=np.float64).reshape(3, 3)
                   if mass_ok else None, sdf=sdf)

    def add_to_spec(self, spec, body_name: str, cfg, pos=(1.0, 0.0, 0.5)):
        body = spec.worldbody.add_body(name=body_name, pos=list(pos))
        body.add_freejoint(name=f"{body_name}_root")
        if self.hulls:
            rho = float(cfg.object_density)
            inertia = rho * self.inertia_unit_density
            body.explicitinertial = True
            body.mass = rho * self.volume_m3
            body.ipos = self.com.tolist()
            body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                                inertia[1, 2]]
        self.add_geoms(spec, body, cfg, prefix=f"{body_name}_")
        return body

    def add_geoms(self, spec, body, cfg, prefix: str) -> list:
        """Add the collision geoms (and their meshes, named ``<prefix>hull<i>`` / ``<prefix>mesh``) to ``body``;
        returns them.  Hull geoms carry no density (the body's explicit inertial holds the mass); the bare-mesh
        geom has ``cfg.object_density``."""
        import mujoco

        geoms = []
        if self.hulls:
            for i, h in enumerate(self.hulls):
                mesh = spec.add_mesh(name=f"{prefix}hull{i:03d}")
                mesh.uservert = h.reshape(-1).tolist()
                g = body.add_geom(name=f"{prefix}hull{i:03d}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name,
                                  density=0.0)
                g.friction = [cfg.object_friction, 0.005, 0.0001]
                geoms.append(g)
            return geoms
        v = self.collision_vertices()
        mesh = spec.add_mesh(name=f"{prefix}mesh")
        mesh.uservert = v.reshape(-1).tolist()
        g = body.add_geom(name=f"{prefix}mesh", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name,
                          density=cfg.object_density)
        g.friction = [cfg.object_friction, 0.005, 0.0001]
        return [g]

    def collision_vertices(self) -> np.ndarray:
        """(V, 3) m object frame: the points MuJoCo builds its convex collision shapes from (hull vertices, or the
        mesh vertices thinned to ``max_hull_vertices`` keeping each axis' extremes)."""
        if self.hulls:
            return np.concatenate([np.asarray(h, dtype=np.float64).reshape(-1, 3) for h in self.hulls])
        full = np.asarray(self.vertices, dtype=np.float64)
        if len(full) <= self.max_hull_vertices:
            return full
        # only the hull matters for collision: thin the point set, keeping the extremes along each axis
        thin = full[np.linspace(0, len(full) - 1, self.max_hull_vertices).astype(int)]
        extreme = np.unique(np.concatenate([full.argmin(0), full.argmax(0)]))
        return np.concatenate([thin, full[extreme]])

    def sdf_grid(self, resolution: int = 40, pad: float = 0.1) -> SdfGrid:
        """The stored grid, else signed distance (m, negative inside; libigl fast winding number sign) on a padded
        object-frame grid."""
        if self.sdf is not None:
            return self.sdf
        import igl

        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces, dtype=np.int64)
        lo, hi = v.min(0) - pad, v.max(0) + pad
        axes = [np.linspace(lo[a], hi[a], resolution) for a in range(3)]
        p = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        out = igl.signed_distance(p, v, f, sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER)
        d = np.asarray(out[0]).reshape(resolution, resolution, resolution)
        return SdfGrid(origin=lo, spacing=(hi - lo) / (resolution - 1), values=d.astype(np.float16))


def hull_status(mesh) -> str:
    """``"decomposed"`` when ``mesh`` (an ``ObjectMesh``) carries the asset pipeline's hulls and mass properties,
    ``"mesh_hull"`` when it will be simulated through its single convex hull."""
    obj = MeshObject.from_reference(mesh)
    return "decomposed" if obj.hulls else "mesh_hull"
