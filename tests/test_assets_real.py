"""Real meshes (../shared/fixtures, used in place): slow, excluded from `make test`."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from tests.conftest import fixture_path

pytestmark = pytest.mark.slow

OBJECTS = ("largebox", "largetable", "plasticbox", "woodchair", "clothesstand")


@pytest.mark.parametrize("obj", OBJECTS)
def test_real_object_sdf_is_zero_on_its_sample_points(obj):
    from interprior.assets_pipeline.repair import load_mesh, repair_mesh
    from interprior.assets_pipeline.sdf_grid import SdfConfig, build_sdf_grid

    from interprior.geometry.sdf import query_sdf

    path = fixture_path("intermimic", "assets", "objects", obj, f"{obj}.obj")
    pts = np.load(fixture_path("intermimic", "assets", "objects", obj, "sample_points.npy"))  # mesh vertices
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh, rep, T = repair_mesh(load_mesh(path))
        grid, info = build_sdf_grid(mesh, SdfConfig(resolution=96, thin_fraction=0.0), watertight=rep.watertight)
    assert np.allclose(T[:3, :3], np.eye(3)) and np.abs(T[:3, 3]).max() < 1e-3  # already metric + centred
    d = query_sdf(grid, torch.from_numpy(pts @ T[:3, :3].T + T[:3, 3]), return_vector=False).numpy()
    assert np.median(np.abs(d)) < 0.5 * info.voxel_m  # vertices lie on the zero level set
    inside = query_sdf(grid, torch.zeros(1, 3), return_vector=False)
    assert np.isfinite(inside).all()


def _drop_rests(asset):
    import mujoco
    from interprior.assets_pipeline.export_mjcf import add_object_body, hull_vertex_heights

    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1])
    lo = min(float(h.bounds[0, 2]) for h in asset.load_hulls())
    add_object_body(spec, asset, "obj", pos=(0, 0, 0.05 - lo))
    m = spec.compile()
    d = mujoco.MjData(m)
    for _ in range(1500):
        mujoco.mj_step(m, d)
    z = hull_vertex_heights(m, d, "obj")
    return np.isfinite(d.qpos).all() and z.min() > -0.01 and np.abs(d.qvel).max() < 0.2


def test_clothes_stand_keeps_its_pole_and_rests(tmp_path):
    from interprior.assets_pipeline.build import AssetConfig, build_object_asset

    path = fixture_path("intermimic", "assets", "objects", "clothesstand", "clothesstand.obj")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = build_object_asset(path, tmp_path, AssetConfig())
    q = a.manifest["hulls_quality"]
    assert q["hull_count"] >= 4
    assert q["uncovered_m"] < 0.012  # every surface sample (the 15 mm pole included) is inside or near a hull
    assert q["excess_m"] < 0.03  # and no hull swallows the pole with the air around it
    s = a.manifest["sdf_info"]
    assert s["voxel_m"] <= 0.006  # thin-part rule: far below the 12 mm voxel of a plain 128^3 grid
    assert _drop_rests(a)


def test_backpack_template_full_asset(tmp_path):
    from interprior.assets_pipeline.build import AssetConfig, build_object_asset
    from interprior.assets_pipeline.export_urdf import load_urdf_spec
    from pxr import Usd, UsdPhysics

    path = fixture_path("behave", "objects", "backpack", "backpack_f1000.ply")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = build_object_asset(path, tmp_path, AssetConfig())
    # the template is not centred (vertex mean (0.5598, 1.0290, 0.1500)): canonicalisation recentres it
    assert np.allclose(a.manifest["repair"]["centroid_offset_m"], [0.5598, 1.0290, 0.1500], atol=2e-4)
    assert np.allclose(sorted(a.manifest["repair"]["extents_m"]), sorted([0.430, 0.538, 0.359]), atol=2e-3)
    assert 1 <= a.manifest["hulls_quality"]["hull_count"] <= 64
    assert _drop_rests(a)
    spec = load_urdf_spec(a.urdf_path)
    assert spec.compile().body_mass.sum() == pytest.approx(a.manifest["mass_kg"], rel=1e-5)
    stage = Usd.Stage.Open(str(a.usd_path))
    assert stage.GetDefaultPrim().HasAPI(UsdPhysics.RigidBodyAPI)
