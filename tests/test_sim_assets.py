"""A scene with a real object asset (BEHAVE backpack template -> CoACD hulls + SDF grid): slow, builds the asset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.conftest import fixture_path

pytestmark = pytest.mark.slow


def test_real_asset_scene_drop_rests_and_sdf(tmp_path):
    from interprior.assets_pipeline import AssetConfig, DecomposeConfig, SdfConfig, build_object_asset

    from interprior.sim.backend import MujocoCBackend
    from interprior.sim.reset import interaction_from_sdf
    from interprior.sim.scene import build_embodiment_scene
    from interprior.sim.state import HoiState

    mesh = fixture_path("behave", "objects", "backpack", "backpack_f1000.ply")
    # a quick build (V-HACD, 16 hulls, coarse SDF, MJCF only): this test is about the scene, not asset quality
    cfg = AssetConfig(decompose=DecomposeConfig(method="vhacd", max_hulls=16, vhacd_resolution=100_000,
                                                retry_thresholds=()),
                      sdf=SdfConfig(resolution=48, thin_fraction=0.0), exports=("mjcf",))
    asset = build_object_asset(mesh, tmp_path, cfg)
    sc = build_embodiment_scene("g1_39", asset)
    m = sc.model
    assert sc.sdf is not None and m.body_mass[sc.object_body_id] == pytest.approx(asset.mass.at_density(200.0)[0])
    be = MujocoCBackend(sc, 1, nthread=1)
    q = m.qpos0.copy()
    q[sc.root_qpos_adr + 2] = 0.79
    oa, od = sc.object_qpos_adr, sc.object_dof_adr
    q[oa:oa + 3] = [2.0, 0.0, 0.6]
    be.set_state([0], q[None], np.zeros((1, m.nv)))
    hold = q[sc.actuator_qpos_adr][None]
    for _ in range(120):
        be.step(hold)
    z1 = be.fields()["qpos"][0, oa + 2].copy()
    for _ in range(30):
        be.step(hold)
    f = be.fields()
    assert abs(f["qpos"][0, oa + 2] - z1) < 1e-4 and np.abs(f["qvel"][0, od:od + 6]).max() < 1e-2
    assert 0.02 < z1 < 0.6  # came down and rests on the floor
    st = HoiState.zeros((1,), sc.num_bodies)
    st.obj_pos = torch.tensor(f["qpos"][:, oa:oa + 3], dtype=torch.float32)
    st.obj_quat = torch.tensor(f["qpos"][:, oa + 3:oa + 7], dtype=torch.float32)
    st.body_pos = st.obj_pos[:, None].repeat(1, sc.num_bodies, 1)
    st.body_pos[:, 1, 2] += 2.0  # 2 m above the object
    st = interaction_from_sdf(st, sc.sdf)
    assert st.body_obj_dist[0, 0] < 0  # the object frame origin (vertex centroid) lies inside the backpack
    assert 1.7 < st.body_obj_dist[0, 1] < 2.0 and st.body_obj_vec[0, 1, 2] < -1.7  # nearest surface is below
