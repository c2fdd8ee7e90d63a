"""Stage 1: load an object mesh, repair it, canonicalise it (metres, z-up, centred) and simplify for collision.

Repair uses pymeshlab (measured in docs/measurements.md §11: remove duplicates + null faces + non-manifold edges +
close holes closed a 4.4 cm hole in 24 ms, where ``trimesh.repair`` could not).  Every step is counted in a
:class:`RepairReport`; a mesh that stays open is kept with a warning (the SDF stage then signs distances by the
generalised winding number, the decomposition stage lets CoACD remesh it).  Bad files raise
:class:`interprior.errors.InputError` naming the file and the field, never a library traceback.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from interprior.errors import InputError

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")


@dataclass
class RepairConfig:
    """Repair and canonicalisation settings (saved beside every asset)."""

    unit_scale: float = 1.0  # multiply source coordinates by this to get metres (0.001 for mm files)
    up_axis: str = "z"  # the source's up axis: "z" (kept) or "y" (rotated to z-up, (x, y, z) -> (x, -z, y))
    center: str = "vertex_centroid"  # "vertex_centroid" | "none"
    max_hole_size: int = 1000  # pymeshlab close_holes maxholesize (edges)
    collision_max_faces: int = 5000  # simplify the collision mesh above this (CoACD over ~20k faces is minutes)
    max_faces: int = 5_000_000  # refuse bigger meshes (memory)
    max_file_bytes: int = 2_000_000_000


@dataclass
class RepairReport:
    """What the repair changed; ``warnings`` are human-readable and also emitted via ``warnings.warn``."""

    vertices_in: int = 0
    faces_in: int = 0
    vertices_out: int = 0
    faces_out: int = 0
    duplicate_vertices_merged: int = 0
    degenerate_or_duplicate_faces_removed: int = 0
    non_manifold_faces_removed: int = 0
    holes_closed_faces_added: int = 0
    flipped_orientation: bool = False
    reoriented: bool = False
    watertight: bool = False
    components: int = 0
    self_intersecting_faces: int = 0
    volume_m3: float = 0.0
    area_m2: float = 0.0
    extents_m: list = field(default_factory=list)
    centroid_offset_m: list = field(default_factory=list)
    collision_faces: int = 0
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def load_mesh(path: str | Path, cfg: RepairConfig | None = None):
    """Read a triangle mesh (obj, ply, stl, glb/gltf, off) as ``trimesh.Trimesh`` (vertices as in the file).

    Raises InputError for a missing, empty, oversized, unreadable or non-mesh file.
    """
    import trimesh

    cfg = cfg or RepairConfig()
    path = Path(path)
    if not path.is_file():
        raise InputError(path, None, "mesh file not found")
    size = path.stat().st_size
    if size == 0:
        raise InputError(path, None, "empty file")
    if size > cfg.max_file_bytes:
        raise InputError(path, None, f"file is {size / 1e9:.1f} GB, over the {cfg.max_file_bytes / 1e9:.1f} GB limit")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(path, None, f"unsupported mesh type {path.suffix!r}; expected one of {MESH_SUFFIXES}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on garbage input
        raise InputError(path, "mesh", f"cannot be read as a {path.suffix} mesh: {type(exc).__name__}: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(getattr(mesh, "faces", [])) == 0:
        raise InputError(path, "faces", "no triangles in the file (empty mesh, point cloud or non-mesh content)")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.isfinite(v).all():
        raise InputError(path, "vertices", "non-finite vertex coordinates (NaN/inf)")
    if len(mesh.faces) > cfg.max_faces:
        raise InputError(path, "faces", f"{len(mesh.faces):,} faces, over the {cfg.max_faces:,} limit; simplify first")
    return trimesh.Trimesh(v, np.asarray(mesh.faces, dtype=np.int64), process=False)


def _trimesh(ms):
    import trimesh

    m = ms.current_mesh()
    return trimesh.Trimesh(m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64), process=False)


def repair_mesh(mesh, cfg: RepairConfig | None = None, source: str | Path | None = None):
    """Clean and canonicalise ``mesh`` (trimesh.Trimesh, source units/axes).

    Returns ``(mesh, report, transform)``: the repaired mesh in metres, z-up, centred as configured; the
    :class:`RepairReport`; and the 4x4 ``transform`` with ``x_canonical = transform @ x_source`` (homogeneous).
    """
    import pymeshlab
    import trimesh

    cfg = cfg or RepairConfig()
    rep = RepairReport(vertices_in=len(mesh.vertices), faces_in=len(mesh.faces))

    def warn(msg: str) -> None:
        rep.warnings.append(msg)
        warnings.warn(f"{source or '<mesh>'}: {msg}", stacklevel=3)

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32)))
    ms.meshing_remove_duplicate_vertices()
    nv = ms.current_mesh().vertex_number()
    rep.duplicate_vertices_merged = rep.vertices_in - nv
    nf0 = ms.current_mesh().face_number()
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    nf1 = ms.current_mesh().face_number()
    rep.degenerate_or_duplicate_faces_removed = nf0 - nf1
    ms.meshing_remove_unreferenced_vertices()
    if nf1 == 0:
        raise InputError(source, "faces", "every face is degenerate (zero area) or duplicated")
    ms.meshing_repair_non_manifold_edges()  # "Split Vertices" was measured worse: shattered scans into millions of parts
    ms.meshing_repair_non_manifold_vertices()
    nf2 = ms.current_mesh().face_number()
    rep.non_manifold_faces_removed = max(nf1 - nf2, 0)
    try:
        ms.meshing_close_holes(maxholesize=cfg.max_hole_size)
    except pymeshlab.PyMeshLabException as exc:
        warn(f"hole closing skipped: {exc}")
    rep.holes_closed_faces_added = max(ms.current_mesh().face_number() - nf2, 0)
    try:
        ms.meshing_re_orient_faces_coherently()
        rep.reoriented = True
    except pymeshlab.PyMeshLabException as exc:
        warn(f"faces not re-oriented (mesh not 2-manifold): {str(exc).splitlines()[-1]}")
    try:
        ms.compute_selection_by_self_intersections_per_face()
        rep.self_intersecting_faces = int(ms.current_mesh().selected_face_number())
        ms.set_selection_none()
    except pymeshlab.PyMeshLabException:
        pass
    out = _trimesh(ms)
    if len(out.faces) == 0 or out.area <= 0:
        raise InputError(source, "faces", "nothing left after removing degenerate faces")
    # canonical frame: metres, z-up, centred
    T = np.eye(4)
    T[:3, :3] *= cfg.unit_scale
    if cfg.up_axis == "y":
        R = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
        T = R @ T
    elif cfg.up_axis != "z":
        raise InputError(source, "up_axis", f"expected 'z' or 'y', got {cfg.up_axis!r}")
    v = out.vertices @ T[:3, :3].T
    if cfg.center == "vertex_centroid":
        # the centroid of the SOURCE vertices (the datasets' convention, e.g. InterAct), not of the repaired ones:
        # repair may drop faces/vertices, and the object frame must stay the one the motion poses refer to
        c = np.asarray(mesh.vertices, np.float64).mean(0) @ T[:3, :3].T
        v = v - c
        T[:3, 3] = -c
    elif cfg.center != "none":
        raise InputError(source, "center", f"expected 'vertex_centroid' or 'none', got {cfg.center!r}")
    rep.centroid_offset_m = (-T[:3, 3]).tolist()
    out = trimesh.Trimesh(v, out.faces, process=False)
    ext = out.extents
    if ext.max() <= 1e-9:
        raise InputError(source, "vertices", "degenerate mesh: all vertices coincide")
    if np.sort(ext)[0] < 1e-6 * ext.max():
        warn("flat mesh (zero thickness along one axis): it has no volume; simulation treats it as a thin shell")
    if ext.max() > 20.0:
        warn(f"largest extent {ext.max():.1f} m: is the file in millimetres? set unit_scale=0.001")
    rep.watertight = bool(out.is_watertight)
    vol = float(out.volume)
    if vol < 0:
        out.invert()
        rep.flipped_orientation = True
        vol = -vol
    rep.volume_m3 = vol
    rep.area_m2 = float(out.area)
    rep.extents_m = ext.tolist()
    rep.components = int(out.body_count)
    if not rep.watertight:
        warn("mesh is not watertight after repair: SDF signs use the generalised winding number, mass uses the hulls")
    if rep.self_intersecting_faces:
        warn(f"{rep.self_intersecting_faces} self-intersecting faces (kept; winding-number signs tolerate them)")
    rep.vertices_out, rep.faces_out = len(out.vertices), len(out.faces)
    return out, rep, T


def collision_mesh(mesh, max_faces: int):
    """A simplified copy for decomposition (pymeshlab quadric collapse, measured 0.47 s / 0.87 mm on a 56k bunny),
    or ``mesh`` itself when it already has at most ``max_faces`` faces."""
    import pymeshlab

    if len(mesh.faces) <= max_faces:
        return mesh
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(max_faces), preservenormal=True,
                                                preservetopology=False, qualitythr=0.3)
    ms.meshing_remove_unreferenced_vertices()
    return _trimesh(ms)
