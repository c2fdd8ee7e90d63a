"""Resolve the geometry features need: body surfaces per embodiment, distance backends per object.

* Bodies: :func:`surface_for_embodiment` samples ``get_embodiment(name).collision_primitives()`` (exactly the
  geoms the simulator collides with), falling back to the MJCF of a reference's embodiment record when the
  registry does not know the name.
* Objects: :func:`object_geometry` prefers an SDF grid (stored with the object in the reference file under
  ``sdf/*``, or in an ``--assets`` folder built by ``interprior assets build``), and otherwise uses the exact
  mesh through libigl (about 100x slower, same answer up to the grid's interpolation error).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from interprior.features.body_surface import BodySurface, Primitive, surface_from_primitives
from interprior.features.compute import ObjectGeometry, grid_geometry, mesh_geometry

#: Default sampling of collision primitives (chosen in benchmarks/bench_features.py: 3 cm spacing).
SURFACE_SPACING = 0.03
SURFACE_MAX_POINTS = 96


def surface_for_embodiment(
    name: str, body_names: list[str] | None = None, spacing: float = SURFACE_SPACING,
    max_points: int = SURFACE_MAX_POINTS,
) -> BodySurface:
    """Surface samples of embodiment ``name`` from its collision primitives, in ``body_names`` order
    (default: the embodiment's own order).  Raises KeyError for unknown embodiments."""
    from interprior.embodiments import get_embodiment

    spec = get_embodiment(name)
    names = list(body_names) if body_names is not None else list(spec.body_names)
    index = {n: i for i, n in enumerate(names)}
    prims = [Primitive(index[p.body], p.kind, np.asarray(p.size, float), np.asarray(p.pos, float),
                       np.asarray(p.quat, float))
             for p in spec.collision_primitives() if p.body in index]  # fmt: skip
    surface = surface_from_primitives(prims, names, spacing=spacing, max_points=max_points)
    surface.attrs["embodiment"] = name
    return surface


def grid_from_arrays(arrays: dict) -> object | None:
    """An ``SdfGrid`` from ``{"sdf/origin", "sdf/spacing", "sdf/values"}`` (an object's extra arrays in a
    reference file, or the same keys without the ``sdf/`` prefix), else None."""
    from interprior.geometry.sdf import SdfGrid

    for prefix in ("sdf/", ""):
        keys = [prefix + k for k in ("origin", "spacing", "values")]
        if all(k in arrays for k in keys):
            o, s, v = (np.asarray(arrays[k]) for k in keys)
            return SdfGrid(origin=o.astype(np.float64), spacing=s.astype(np.float64), values=v.astype(np.float16))
    return None


def _grid_from_assets(assets_dir: Path, object_id: str):
    """The SDF grid of ``object_id`` in an assets folder (``<assets>/<object_id>/sdf.npz`` with origin,
    spacing, values), else None."""
    for cand in (assets_dir / object_id / "sdf.npz", assets_dir / f"{object_id}.sdf.npz"):
        if cand.is_file():
            with np.load(cand) as z:
                return grid_from_arrays(dict(z))
    return None


def object_geometry(obj, assets_dir: str | Path | None = None, backend: str = "auto") -> ObjectGeometry:
    """Distance geometry of an ``interprior.reference.schema.ObjectMesh``.

    ``backend``: "auto" (grid if one is found, else exact mesh), "grid" (error when none is found) or
    "mesh" (always the exact mesh).
    """
    if backend not in ("auto", "grid", "mesh"):
        raise ValueError(f"backend must be auto, grid or mesh, got {backend!r}")
    grid = None
    if backend != "mesh":
        grid = grid_from_arrays(obj.extra)
        if grid is None and assets_dir is not None:
            grid = _grid_from_assets(Path(assets_dir), obj.object_id)
        if grid is None and backend == "grid":
            raise FileNotFoundError(f"no SDF grid for object {obj.object_id!r} (reference extra 'sdf/*' or "
                                    f"{assets_dir}/<object>/sdf.npz); build one with `interprior assets build`")
    if grid is not None:
        err = grid_surface_error(grid, obj.vertices)
        voxel = float(np.max(np.asarray(grid.spacing)))
        if err > max(0.5 * voxel, 0.002):
            msg = (f"SDF grid of object {obj.object_id!r} does not fit its mesh in the reference (median |sdf| at "
                   f"the mesh vertices {err * 1e3:.1f} mm, voxel {voxel * 1e3:.1f} mm): another frame or mesh?")
            if backend == "grid":
                raise ValueError(msg)
            warnings.warn(msg + " Using the exact mesh instead.", stacklevel=2)
        else:
            geo = grid_geometry(grid, obj.vertices)
            geo.attrs["sdf_surface_error_m"] = err
            return geo
    return mesh_geometry(obj.vertices, obj.faces)


def grid_surface_error(grid, vertices: np.ndarray, max_points: int = 2000) -> float:
    """Median |grid sdf| (m) at (up to ``max_points`` of) the mesh's own vertices ``(V, 3)`` m: about 0 when
    grid and mesh share the object frame, several mm to cm when the grid belongs to a shifted/other mesh."""
    import torch

    from interprior.geometry.sdf import query_sdf

    v = np.asarray(vertices, np.float32)
    v = v[:: max(1, len(v) // max_points)]
    with torch.no_grad():
        d = query_sdf(grid, torch.from_numpy(np.ascontiguousarray(v)), return_vector=False)
    return float(np.median(np.abs(d.numpy())))
