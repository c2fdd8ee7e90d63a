"""Stage 2: convex decomposition (MuJoCo collides every mesh as its convex hull) and its quality report.

CoACD is the default (docs/measurements.md §8: threshold 0.05, decimate, <= 64 vertices per hull, <= 64 hulls:
chair 8 hulls / 2.3 mm in 1 s; its hulls contain the object).  V-HACD through trimesh is the fallback (10-15x
faster on dense scans, but it shrink-wraps inside and drops thin parts).  trimesh flattens faces to the VTK
layout ``[3, a, b, c, ...]`` that ``vhacdx.compute_vhacd`` wants (an (F, 3) array silently gives garbage).

Thin parts: when the hulls stick out of the object by more than ``max_excess_m`` (one hull swallowing a pole and
the air around it), CoACD reruns with a smaller concavity threshold (0.05 -> 0.03 -> 0.02).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from interprior.errors import InputError


@dataclass
class DecomposeConfig:
    method: str = "coacd"  # "coacd" | "vhacd"
    max_hulls: int = 64
    threshold: float = 0.05
    retry_thresholds: tuple = (0.03, 0.02)
    max_excess_m: float = 0.0  # 0: max(10 mm, 1 % of the bounding-box diagonal)
    max_hull_vertices: int = 64
    decimate: bool = True
    preprocess_resolution: int = 50
    vhacd_resolution: int = 1_000_000
    vhacd_depth: int = 14
    quality_samples: int = 20000
    seed: int = 0


@dataclass
class HullQuality:
    method: str = ""
    threshold: float = 0.0
    hull_count: int = 0
    hull_vertices: int = 0
    volume_ratio: float = 0.0  # vol(union of hulls) / vol(mesh)
    coverage: float = float("nan")  # vol(mesh ∩ hulls) / vol(mesh) when the mesh is a manifold
    hausdorff_m: float = 0.0  # max of the two one-sided distances below (sampled)
    uncovered_m: float = 0.0  # max distance of a mesh surface sample outside every hull
    excess_m: float = 0.0  # max distance of a hull surface sample outside the object
    seconds: float = 0.0
    attempts: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def _coacd(mesh, cfg: DecomposeConfig, threshold: float):
    """CoACD in a child process (``_coacd_worker``): CoACD aborts the whole process on some inputs (seen on a
    Minkowski-shrunk mesh), which must become an error here, not a crash (~0.3 s overhead)."""
    import json
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    kwargs = dict(threshold=threshold, max_convex_hull=cfg.max_hulls, preprocess_resolution=cfg.preprocess_resolution,
                  decimate=cfg.decimate, max_ch_vertex=cfg.max_hull_vertices, seed=cfg.seed)
    with tempfile.TemporaryDirectory(prefix="coacd_") as td:
        src, dst = Path(td) / "in.npz", Path(td) / "out.npz"
        np.savez(src, vertices=np.ascontiguousarray(mesh.vertices, np.float64),
                 faces=np.ascontiguousarray(mesh.faces, np.int32), kwargs=json.dumps(kwargs))
        r = subprocess.run([sys.executable, "-m", "interprior.assets_pipeline._coacd_worker", str(src), str(dst)],
                           capture_output=True, text=True)
        if r.returncode != 0 or not dst.is_file():
            tail = (r.stderr or "").strip().splitlines()[-1:] or [f"exit code {r.returncode}"]
            raise RuntimeError(f"CoACD crashed: {tail[0]}")
        with np.load(dst) as z:
            return [z[f"hull_{i}"] for i in range(int(z["count"]))]


def _vhacd(mesh, cfg: DecomposeConfig):
    parts = mesh.convex_decomposition(maxConvexHulls=cfg.max_hulls, resolution=cfg.vhacd_resolution,
                                      maxRecursionDepth=cfg.vhacd_depth, maxNumVerticesPerCH=cfg.max_hull_vertices)
    if isinstance(parts, dict):
        parts = [parts]
    return [np.asarray(p["vertices"] if isinstance(p, dict) else p.vertices, np.float64) for p in parts]


def convex_hulls(point_sets):
    """Convex hull meshes (trimesh, outward faces) of each (n, 3) point set; degenerate sets are dropped."""
    import trimesh

    out = []
    for pts in point_sets:
        if len(pts) < 4:
            continue
        try:
            h = trimesh.convex.convex_hull(pts)
        except Exception:  # qhull on coplanar points
            continue
        if h.volume > 1e-12:
            out.append(h)
    return out


def _inside_any(points: np.ndarray, hulls) -> np.ndarray:
    inside = np.zeros(len(points), bool)
    for h in hulls:
        n = h.face_normals
        d = np.einsum("fk,fk->f", n, h.triangles[:, 0])
        inside |= ((points @ n.T) - d <= 1e-9).all(1)
    return inside


def hull_quality(mesh, hulls, samples: int = 20000, seed: int = 0, watertight: bool | None = None) -> HullQuality:
    """Sampled Hausdorff distance and volume ratio between ``mesh`` and the union of ``hulls`` (metres)."""
    import igl
    import manifold3d as m3d
    import trimesh
    from interprior.assets_pipeline.sdf_grid import _exact

    q = HullQuality(hull_count=len(hulls), hull_vertices=int(sum(len(h.vertices) for h in hulls)))
    if not hulls:
        return q
    merged = trimesh.util.concatenate(hulls)
    ps, _ = trimesh.sample.sample_surface(mesh, samples, seed=seed)
    d = np.sqrt(igl.point_mesh_squared_distance(ps, merged.vertices, merged.faces.astype(np.int64))[0])
    d[_inside_any(ps, hulls)] = 0.0
    q.uncovered_m = float(d.max())
    ph, _ = trimesh.sample.sample_surface(merged, samples, seed=seed + 1)
    wt = bool(mesh.is_watertight) if watertight is None else watertight
    s = _exact(ph, np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64), wt)
    q.excess_m = float(np.maximum(s, 0).max())
    q.hausdorff_m = max(q.uncovered_m, q.excess_m)
    union = m3d.Manifold.batch_boolean([m3d.Manifold.hull_points(np.asarray(h.vertices, np.float64)) for h in hulls],
                                       m3d.OpType.Add)
    vol_mesh = abs(float(mesh.volume))
    vol_union = float(union.volume())
    q.volume_ratio = vol_union / vol_mesh if vol_mesh > 0 else float("inf")
    if wt:
        try:
            mm = m3d.Manifold(m3d.Mesh(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)))
            if mm.status() == m3d.Error.NoError and mm.volume() > 0:
                q.coverage = float((mm ^ union).volume() / mm.volume())
        except Exception:
            pass
    return q


def decompose(mesh, cfg: DecomposeConfig | None = None, watertight: bool | None = None):
    """Convex pieces of ``mesh`` (trimesh, metres) -> ``(hulls: list[trimesh.Trimesh], HullQuality)``."""
    cfg = cfg or DecomposeConfig()
    t0 = time.perf_counter()
    tol = cfg.max_excess_m or max(0.010, 0.01 * float(np.linalg.norm(mesh.extents)))
    if cfg.method == "coacd":
        best, attempts = None, []
        for thr in (cfg.threshold, *cfg.retry_thresholds):
            hulls = convex_hulls(_coacd(mesh, cfg, thr))
            q = hull_quality(mesh, hulls, cfg.quality_samples, cfg.seed, watertight)
            q.method, q.threshold = "coacd", thr
            attempt = {"threshold": thr, "hulls": q.hull_count, "excess_m": q.excess_m, "uncovered_m": q.uncovered_m}
            attempts.append(attempt)
            improved = best is None or q.hausdorff_m < 0.8 * best[1].hausdorff_m
            if best is None or q.hausdorff_m < best[1].hausdorff_m:
                best = (hulls, q)
            if q.hull_count and q.excess_m <= tol and q.uncovered_m <= tol:
                break
            if not improved:  # a finer threshold did not help (measured: large table 24.2 -> 24.4 -> 24.9 mm)
                break
        hulls, q = best
        q.attempts = attempts  # every try, in order (the best one is kept)
    elif cfg.method == "vhacd":
        hulls = convex_hulls(_vhacd(mesh, cfg))
        q = hull_quality(mesh, hulls, cfg.quality_samples, cfg.seed, watertight)
        q.method = "vhacd"
    else:
        raise InputError(None, "decompose.method", f"expected 'coacd' or 'vhacd', got {cfg.method!r}")
    if not hulls:
        raise InputError(None, "hulls", f"{cfg.method} produced no convex piece with volume (flat or empty mesh?)")
    q.seconds = time.perf_counter() - t0
    return hulls, q
