"""The on-disk object asset folder and its in-memory handle :class:`ObjectAsset`.

Layout of ``<out>/<object_id>/`` (written as a whole by ``interprior.atomic.atomic_dir``)::

    manifest.json        cache key, resolved config, repair report, hull quality, SDF info, mass properties
    visual.obj           repaired canonical mesh (metres, z-up, object frame)
    collision.obj        simplified mesh the decomposition ran on
    hulls/hull_000.obj   convex pieces (object frame)
    sdf.npz              origin (3,) m, spacing (3,) m, values (Nx,Ny,Nz) float16 m (negative inside)
    surface_points.npz   points (N,3) m, normals (N,3), seeded, area-uniform
    <object_id>.xml / .urdf / .usda   simulator exports
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from interprior.errors import InputError
from interprior.geometry.sdf import SdfGrid


@dataclass
class MassProperties:
    """Rigid-body properties at unit density (1 kg/m³), object frame: scale ``mass`` and ``inertia`` by density."""

    volume_m3: float
    com: list  # (3,) m
    inertia_unit_density: list  # (3, 3) kg m² per kg/m³, about the COM, object axes
    source: str  # "mesh" (watertight) or "hull_union"

    def at_density(self, density: float) -> tuple[float, np.ndarray, np.ndarray]:
        """``(mass kg, com (3,) m, inertia (3,3) kg m² about the COM)``."""
        return density * self.volume_m3, np.asarray(self.com), density * np.asarray(self.inertia_unit_density)


def mass_properties(mesh, hulls, watertight: bool) -> MassProperties:
    """Volume, centre of mass and inertia of the object: of the mesh when watertight, else of the hull union."""
    import manifold3d as m3d
    import trimesh

    src = "mesh"
    solid = mesh
    if not watertight or mesh.volume <= 0:
        union = m3d.Manifold.batch_boolean([m3d.Manifold.hull_points(np.asarray(h.vertices, np.float64))
                                            for h in hulls], m3d.OpType.Add)
        um = union.to_mesh()
        solid = trimesh.Trimesh(np.asarray(um.vert_properties)[:, :3], np.asarray(um.tri_verts), process=False)
        src = "hull_union"
    solid.density = 1.0
    return MassProperties(float(solid.volume), np.asarray(solid.center_mass).tolist(),
                          np.asarray(solid.moment_inertia).tolist(), src)


@dataclass
class ObjectAsset:
    """Handle on a built asset folder (paths absolute).  ``manifest`` holds every report and the config."""

    object_id: str
    folder: Path
    manifest: dict = field(default_factory=dict)

    # paths ------------------------------------------------------------------------------------------------
    @property
    def visual_mesh_path(self) -> Path:
        return self.folder / "visual.obj"

    @property
    def collision_mesh_path(self) -> Path:
        return self.folder / "collision.obj"

    @property
    def hull_paths(self) -> list[Path]:
        return [self.folder / p for p in self.manifest["files"]["hulls"]]

    @property
    def sdf_path(self) -> Path:
        return self.folder / "sdf.npz"

    @property
    def surface_points_path(self) -> Path:
        return self.folder / "surface_points.npz"

    @property
    def mjcf_path(self) -> Path:
        return self.folder / f"{self.object_id}.xml"

    @property
    def urdf_path(self) -> Path:
        return self.folder / f"{self.object_id}.urdf"

    @property
    def usd_path(self) -> Path:
        return self.folder / f"{self.object_id}.usda"

    @property
    def quality(self) -> dict:
        return {k: self.manifest[k] for k in ("repair", "hulls_quality", "sdf_info") if k in self.manifest}

    @property
    def mass(self) -> MassProperties:
        return MassProperties(**self.manifest["mass_properties"])

    # loaders ----------------------------------------------------------------------------------------------
    def load_visual(self):
        import trimesh

        return trimesh.load(self.visual_mesh_path, force="mesh", process=False)

    def load_hulls(self) -> list:
        import trimesh

        return [trimesh.load(p, force="mesh", process=False) for p in self.hull_paths]

    def load_sdf(self) -> SdfGrid:
        with np.load(self.sdf_path) as z:
            return SdfGrid(z["origin"], z["spacing"], z["values"])

    def load_surface_points(self) -> tuple[np.ndarray, np.ndarray]:
        with np.load(self.surface_points_path) as z:
            return z["points"], z["normals"]

    @classmethod
    def open(cls, folder: str | Path) -> ObjectAsset:
        folder = Path(folder).resolve()
        mpath = folder / "manifest.json"
        if not mpath.is_file():
            raise InputError(folder, "manifest.json", "not an object asset folder (no manifest.json)")
        try:
            manifest = json.loads(mpath.read_text())
        except json.JSONDecodeError as exc:
            raise InputError(mpath, None, f"corrupt manifest: {exc}") from exc
        return cls(manifest["object_id"], folder, manifest)
