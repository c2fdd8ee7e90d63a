"""Stage 4: build an object's signed-distance grid and its surface samples.

Exact distances come from libigl (docs/measurements.md §9: ``signed_distance`` with PSEUDONORMAL signs is exact
and the fastest exact choice; the fast generalised winding number gives right signs on open meshes and soups, so
it is used when the repaired mesh is not watertight).  Two things make it fast and accurate enough:

* **resolution from the thinnest part**: isotropic voxels no larger than ``thin_fraction`` (1/4) of the thinnest
  part (estimated by casting rays inward from surface samples), and no larger than the longest padded extent
  divided by ``resolution``; capped by ``max_voxels`` (a warning says when thin parts are then under-resolved);
* **coarse-to-fine narrow band**: the coarsest level (1/8 of the samples per axis) is exact everywhere; each finer
  level evaluates libigl only where the interpolated coarser grid is within 1.25 coarse-cell diagonals of the
  surface (the SDF is 1-Lipschitz, so no surface point can hide further away); far samples keep the interpolated
  value, whose error is below one coarse cell and which only matters far from the object.

Values are float16 metres, negative inside, in the OBJECT frame (see ``interprior.geometry.sdf``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass

import numpy as np
import torch

from interprior.geometry.sdf import SdfGrid, query_sdf


@dataclass
class SdfConfig:
    """SDF grid settings (saved beside every asset)."""

    resolution: int = 128  # samples along the longest padded axis at least
    padding_fraction: float = 0.10  # padding on each side, as a fraction of the largest extent ...
    padding_m: float = 0.02  # ... plus this many metres
    thin_fraction: float = 0.25  # voxel <= thin_fraction * thinnest part (0 disables the thickness rule)
    max_voxels: int = 1 << 24  # 16.8 M samples (32 MiB float16)
    min_thickness_m: float = 0.002  # thickness estimates below this are clamped (scan noise)
    thickness_samples: int = 1000
    thickness_percentile: float = 10.0
    narrow_band: bool = True
    surface_points: int = 4096
    seed: int = 0


@dataclass
class SdfInfo:
    dims: tuple
    voxel_m: float
    thinnest_m: float
    sign_method: str
    exact_fraction: float  # share of fine samples evaluated exactly (1.0 without the narrow band)
    seconds: float
    warnings: list

    def to_dict(self) -> dict:
        return asdict(self)


def estimate_thinnest(mesh, n_samples: int = 2000, percentile: float = 10.0, seed: int = 0,
                      watertight: bool | None = None) -> float:
    """Thinnest part of ``mesh`` (m): a low percentile over surface samples p of the distance along the inward
    normal at which the ray leaves the solid again (first delta with sdf(p - delta * n) > 0; a pole of diameter
    t gives t, also from samples next to an edge).  delta runs geometrically (x 2^(1/4), so <= 19 % over) from
    0.5 mm to the largest extent.  libigl distances: trimesh ray casting without embree was measured 127 s for
    20k rays on a 20k-face sphere; this takes a fraction of a second."""
    import trimesh

    if watertight is None:
        watertight = bool(mesh.is_watertight)
    pts, fid = trimesh.sample.sample_surface(mesh, n_samples, seed=seed)
    nrm = mesh.face_normals[fid]
    deltas = 0.0005 * 2.0 ** (np.arange(0, 80) / 4)
    deltas = deltas[deltas <= 1.05 * float(np.linalg.norm(mesh.extents))]
    q = (pts[None] - deltas[:, None, None] * nrm[None]).reshape(-1, 3)
    s = _exact(q, np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64), watertight)
    s = s.reshape(len(deltas), len(pts))
    inside = np.maximum.accumulate(s < 0, axis=0)  # the ray has entered the solid
    exited = inside & (s > 0)
    has = exited.any(0)
    if not has.any():
        return float(np.min(mesh.extents))
    first = deltas[np.argmax(exited, axis=0)[has]]
    return float(np.percentile(first, percentile))


def choose_grid(bounds: np.ndarray, cfg: SdfConfig, thinnest: float):
    """Origin (3,), isotropic voxel size (m), dims (3,) for a mesh with ``bounds`` (2, 3) m; and warnings."""
    warns = []
    ext = bounds[1] - bounds[0]
    pad = cfg.padding_fraction * float(ext.max()) + cfg.padding_m
    lo, hi = bounds[0] - pad, bounds[1] + pad
    size = hi - lo
    voxel = float(size.max()) / (cfg.resolution - 1)
    if cfg.thin_fraction > 0 and np.isfinite(thinnest):
        voxel = min(voxel, cfg.thin_fraction * max(thinnest, cfg.min_thickness_m))
    dims = np.ceil(size / voxel).astype(np.int64) + 1
    if int(np.prod(dims)) > cfg.max_voxels:
        voxel *= (np.prod(dims) / cfg.max_voxels) ** (1 / 3)
        dims = np.ceil(size / voxel).astype(np.int64) + 1
        while int(np.prod(dims)) > cfg.max_voxels:
            voxel *= 1.01
            dims = np.ceil(size / voxel).astype(np.int64) + 1
        warns.append(f"voxel {voxel * 1e3:.1f} mm exceeds {cfg.thin_fraction:g} x the thinnest part "
                     f"({thinnest * 1e3:.1f} mm): capped at max_voxels={cfg.max_voxels:,}")
    centre = (lo + hi) / 2
    origin = centre - (dims - 1) * voxel / 2
    return origin, voxel, dims, warns


def _exact(points: np.ndarray, V: np.ndarray, F: np.ndarray, watertight: bool) -> np.ndarray:
    import igl

    st = igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL if watertight else igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER
    out = np.empty(len(points))
    step = 1 << 20
    for i in range(0, len(points), step):
        out[i:i + step] = igl.signed_distance(np.ascontiguousarray(points[i:i + step]), V, F, sign_type=st)[0]
    return out


def _samples(origin, voxel, dims, stride):
    return [origin[a] + voxel * np.arange(0, dims[a], stride) for a in range(3)]


def _grid_points(axes) -> np.ndarray:
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)


def build_sdf_grid(mesh, cfg: SdfConfig | None = None, watertight: bool | None = None):
    """Signed-distance grid of ``mesh`` (trimesh.Trimesh, object frame, metres) -> ``(SdfGrid, SdfInfo)``."""
    import time

    cfg = cfg or SdfConfig()
    t0 = time.perf_counter()
    V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    if watertight is None:
        watertight = bool(mesh.is_watertight)
    thin = estimate_thinnest(mesh, cfg.thickness_samples, cfg.thickness_percentile, cfg.seed, watertight) \
        if cfg.thin_fraction > 0 else float("inf")
    origin, voxel, dims, warns = choose_grid(np.asarray(mesh.bounds), cfg, thin)
    n_fine = int(np.prod(dims))
    levels = 0
    if cfg.narrow_band:
        while (1 << (levels + 1)) * 4 <= int(dims.min()) and levels < 3:
            levels += 1
    stride = 1 << levels
    dims = (-(-(dims - 1) // stride)) * stride + 1  # (dims - 1) divisible by the stride: the levels nest
    n_fine = int(np.prod(dims))
    axes = _samples(origin, voxel, dims, stride)
    vals = _exact(_grid_points(axes), V, F, watertight).reshape([len(a) for a in axes])
    n_exact = vals.size
    while stride > 1:
        coarse = SdfGrid(origin.astype(np.float64), np.full(3, voxel * stride), vals.astype(np.float32))
        stride //= 2
        axes = _samples(origin, voxel, dims, stride)
        pts = _grid_points(axes)
        interp = np.concatenate([
            query_sdf(coarse, torch.from_numpy(pts[i:i + (1 << 21)]).float(), return_vector=False).numpy()
            for i in range(0, len(pts), 1 << 21)]).astype(np.float64)
        band = 1.25 * math.sqrt(3) * voxel * stride * 2
        near = np.abs(interp) < band
        interp[near] = _exact(pts[near], V, F, watertight)
        n_exact += int(near.sum())
        vals = interp.reshape([len(a) for a in axes])
    grid = SdfGrid(origin.astype(np.float64), np.full(3, voxel), vals.astype(np.float16))
    for w in warns:
        warnings.warn(w, stacklevel=2)
    info = SdfInfo(tuple(int(d) for d in dims), voxel, thin, "pseudonormal" if watertight else "fast_winding_number",
                   n_exact / n_fine,
                   time.perf_counter() - t0, warns)
    return grid, info


def sample_surface_points(mesh, n: int, seed: int = 0):
    """``n`` area-uniform surface samples (m, object frame) and their face normals, seeded: ``(points, normals)``,
    both (n, 3) float32."""
    import trimesh

    pts, fid = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return pts.astype(np.float32), mesh.face_normals[fid].astype(np.float32)
