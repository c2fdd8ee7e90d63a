"""SDF grid builder vs analytic signed distances (box, sphere, torus), thickness rule, open meshes."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
import trimesh
from interprior.assets_pipeline.sdf_grid import SdfConfig, build_sdf_grid, choose_grid, estimate_thinnest

from interprior.geometry.sdf import query_sdf


def box_sdf(p, h):
    q = np.abs(p) - h
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


def torus_sdf(p, R, r):
    return np.hypot(np.hypot(p[:, 0], p[:, 1]) - R, p[:, 2]) - r


CASES = {
    # analytic SDF of the *mesh's* shape; tessellation error of the curved meshes is far below 0.1 voxel
    "box": (lambda: trimesh.creation.box((0.4, 0.3, 0.2)), lambda p: box_sdf(p, np.array([0.2, 0.15, 0.1]))),
    "sphere": (lambda: trimesh.creation.icosphere(4, 0.2), lambda p: np.linalg.norm(p, axis=1) - 0.2),
    "torus": (lambda: trimesh.creation.torus(0.2, 0.06, major_sections=96, minor_sections=48),
              lambda p: torus_sdf(p, 0.2, 0.06)),
}


@pytest.mark.parametrize("name", list(CASES))
def test_near_surface_error_below_half_voxel(name):
    make, exact = CASES[name]
    mesh = make()
    cfg = SdfConfig(resolution=48, thin_fraction=0.0)
    grid, info = build_sdf_grid(mesh, cfg)
    h = info.voxel_m
    assert info.sign_method == "pseudonormal" and info.exact_fraction < 0.8  # the narrow band skipped work
    rng = np.random.default_rng(0)
    p = rng.uniform(mesh.bounds[0] - 0.02, mesh.bounds[1] + 0.02, (40000, 3))
    d = query_sdf(grid, torch.from_numpy(p), return_vector=False).numpy()
    e = exact(p)
    near = np.abs(e) < 2 * h
    assert near.sum() > 1000
    assert np.abs(d - e)[near].max() <= 0.5 * h  # the accuracy target
    assert (np.sign(d[np.abs(e) > 0.5 * h]) == np.sign(e[np.abs(e) > 0.5 * h])).all()  # no sign errors
    assert np.abs(d - e).max() <= 3 * h  # far field: interpolated from coarse levels, still bounded


def test_narrow_band_equals_dense_near_surface():
    mesh = trimesh.creation.torus(0.2, 0.06, major_sections=48, minor_sections=24)
    g1, i1 = build_sdf_grid(mesh, SdfConfig(resolution=40, thin_fraction=0.0))
    g2, i2 = build_sdf_grid(mesh, SdfConfig(resolution=40, thin_fraction=0.0, narrow_band=False))
    assert i2.exact_fraction == 1.0 and np.allclose(g1.origin, g2.origin) and i1.voxel_m == i2.voxel_m
    nx, ny, nz = i2.dims  # the narrow-band grid may extend a few samples on the high side (nesting levels)
    v1, v2 = np.asarray(g1.values, np.float32)[:nx, :ny, :nz], np.asarray(g2.values, np.float32)
    near = np.abs(v2) < 2 * i2.voxel_m
    assert np.array_equal(v1[near], v2[near])


def test_thinnest_part_and_resolution_rule():
    rod = trimesh.creation.cylinder(radius=0.01, height=0.6, sections=32)  # a 20 mm pole, 0.6 m long
    t = estimate_thinnest(rod)
    assert 0.018 < t < 0.025
    origin, voxel, dims, warns = choose_grid(np.asarray(rod.bounds), SdfConfig(resolution=64), t)
    assert voxel <= 0.25 * t + 1e-12 and not warns  # at least 4 voxels across the pole
    _, voxel2, dims2, warns2 = choose_grid(np.asarray(rod.bounds), SdfConfig(resolution=64, max_voxels=20000), t)
    assert np.prod(dims2) <= 20000 and warns2 and voxel2 > voxel


def test_open_mesh_signs_by_winding_number():
    sphere = trimesh.creation.icosphere(3, 0.2)
    keep = sphere.triangles_center[:, 2] < 0.19  # cut a small cap off: an open mesh
    open_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=False)
    assert not open_mesh.is_watertight
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid, info = build_sdf_grid(open_mesh, SdfConfig(resolution=32, thin_fraction=0.0))
    assert info.sign_method == "fast_winding_number"
    d = query_sdf(grid, torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.3, 0.0, 0.0]]), return_vector=False)
    assert d[0] < -0.15 and d[1] < 0 and d[2] > 0.05
