"""Stage 3: seeded shape variants (uniform / non-uniform scaling, thickness change), parameters recorded.

* Scaling is applied about the object origin.  An affine map keeps hulls convex, so scaled variants reuse the
  base decomposition by transforming hull vertices (docs/measurements.md §8); their SDF is rebuilt for non-uniform
  scales and rescaled exactly (``SdfGrid.scaled``) for uniform ones.
* Thickness change offsets the whole surface by ``offset_m`` with manifold3d's exact Minkowski sum / difference
  with a small sphere (measured 0.26 s for +5 mm on the chair).  It needs a manifold mesh: on an open mesh the
  variant falls back to pure scaling and says so in its parameters (``offset_applied: false``).
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class AugmentConfig:
    count: int = 0
    seed: int = 0
    uniform_scale: tuple = (0.8, 1.2)
    axis_scale: tuple = (0.85, 1.15)  # extra per-axis factor for non-uniform variants
    offset_m: tuple = (-0.003, 0.006)  # surface offset for thickness variants
    kinds: tuple = ("uniform", "nonuniform", "thickness")


@dataclass
class VariantParams:
    index: int
    kind: str
    scale: list  # (3,) per-axis factors (equal for "uniform")
    offset_m: float = 0.0
    offset_applied: bool = False
    seed: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def sample_variants(cfg: AugmentConfig) -> list[VariantParams]:
    """``cfg.count`` variant parameter sets from ``cfg.seed`` (same seed -> same variants), kinds in rotation."""
    rng = np.random.default_rng(cfg.seed)
    out = []
    for i in range(cfg.count):
        kind = cfg.kinds[i % len(cfg.kinds)]
        s = float(rng.uniform(*cfg.uniform_scale))
        scale = [s, s, s]
        off = 0.0
        if kind == "nonuniform":
            scale = (s * rng.uniform(*cfg.axis_scale, size=3)).tolist()
        elif kind == "thickness":
            off = float(rng.uniform(*cfg.offset_m))
        elif kind != "uniform":
            raise ValueError(f"unknown augmentation kind {kind!r}")
        out.append(VariantParams(i, kind, [float(x) for x in scale], off, False, cfg.seed))
    return out


def offset_surface(mesh, offset_m: float, segments: int = 12):
    """The mesh grown (offset > 0) or shrunk (< 0) by ``|offset_m|`` metres (manifold3d Minkowski with a sphere);
    ``None`` when the mesh is not a manifold."""
    import manifold3d as m3d
    import trimesh

    mm = m3d.Manifold(m3d.Mesh(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)))
    if mm.status() != m3d.Error.NoError or mm.is_empty():
        return None
    ball = m3d.Manifold.sphere(abs(offset_m), segments)
    res = mm.minkowski_sum(ball) if offset_m > 0 else mm.minkowski_difference(ball)
    if res.is_empty() or res.num_tri() == 0:
        return None
    out = res.to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3].astype(np.float64), np.asarray(out.tri_verts),
                           process=False)  # process=True breaks watertightness (measurements §11)


def apply_variant(mesh, params: VariantParams):
    """The variant's mesh (object frame, metres); sets ``params.offset_applied``."""
    import trimesh

    m = mesh
    if params.kind == "thickness" and params.offset_m != 0.0:
        grown = offset_surface(mesh, params.offset_m)
        if grown is None:
            warnings.warn("thickness variant: mesh is not a manifold, offset skipped (scaling only)", stacklevel=2)
        else:
            m = grown
            params.offset_applied = True
    v = np.asarray(m.vertices) * np.asarray(params.scale)
    return trimesh.Trimesh(v, np.asarray(m.faces), process=False)


def scale_hulls(hulls, scale):
    """Hulls of the scaled object: each hull's vertices scaled per axis (an affine map keeps them convex)."""
    import trimesh

    return [trimesh.Trimesh(np.asarray(h.vertices) * np.asarray(scale), h.faces, process=False) for h in hulls]
