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


def _table_mesh():
    """A 1.0 x 0.6 x 0.04 m top on one 0.1 x 0.1 x 0.7 m leg (object frame = top centre), with the two boxes as its
    'hulls' and the exact mass properties of the union (the boxes touch, no overlap)."""
    import trimesh

    from interprior.reference.schema import ObjectMesh

    top = trimesh.creation.box((1.0, 0.6, 0.04))
    leg = trimesh.creation.box((0.1, 0.1, 0.7))
    leg.apply_translation((0.0, 0.0, -0.37))
    whole = trimesh.util.concatenate([top, leg])
    whole.density = 1.0
    extra = {"hulls/000/vertices": np.asarray(top.vertices, np.float32), "hulls/000/faces": np.asarray(top.faces, np.int32),
             "hulls/001/vertices": np.asarray(leg.vertices, np.float32), "hulls/001/faces": np.asarray(leg.faces, np.int32)}
    attrs = {"volume_m3": float(top.volume + leg.volume), "com": np.asarray(whole.center_mass),
             "inertia_unit_density": np.asarray(whole.moment_inertia)}
    return ObjectMesh("table", np.asarray(whole.vertices, np.float32), np.asarray(whole.faces, np.int32),
                      extra=extra, attrs=attrs), top, leg


def test_decomposed_object_from_the_corpus_gets_its_hulls_mass_and_sdf():
    """An object that carries the asset pipeline's hulls is simulated as those convex pieces with the mass of its own
    volume (0.024 + 0.007 m^3 at 200 kg/m^3 = 6.2 kg); the bare mesh falls back to its single convex hull, which
    fills the space under the top and weighs that hull's volume x 200 kg/m^3."""
    import mujoco

    from interprior.geometry.sdf import SdfGrid
    from interprior.reference.schema import ObjectMesh
    from interprior.sim.mesh_object import MeshObject, hull_status
    from interprior.sim.scene import SceneConfig, build_scene

    om, top, leg = _table_mesh()
    grid = SdfGrid(origin=np.zeros(3), spacing=np.full(3, 0.1), values=np.ones((4, 4, 4), np.float16))
    om.extra.update({"sdf/values": grid.values, "sdf/origin": grid.origin, "sdf/spacing": grid.spacing})
    bare = ObjectMesh("table", om.vertices, om.faces)
    assert hull_status(om) == "decomposed" and hull_status(bare) == "mesh_hull"
    cfg = SceneConfig()
    masses, contacts = {}, {}
    for name, mesh in (("hulls", om), ("bare", bare)):
        spec = mujoco.MjSpec()
        # a 2 cm sphere under the top beside the leg, (0.2, 0, -0.3) m in the object frame (the object body sits at
        # (1, 0, 0.5)): free space of the table, inside its convex hull
        root = spec.worldbody.add_body(name="Pelvis", pos=[1.2, 0.0, 0.2])
        root.add_freejoint(name="root")
        root.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0])
        sc = build_scene(spec, ["Pelvis"], MeshObject.from_reference(mesh), cfg)
        m, b = sc.model, sc.object_body_id
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        masses[name] = m.body_mass[b]
        contacts[name] = sum(1 for c in d.contact[:d.ncon] if b in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2])
                             and 1 in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]))
        if name == "hulls":
            assert int((m.geom_bodyid == b).sum()) == 2 and np.all(np.asarray(sc.sdf.values) == 1)
            np.testing.assert_allclose(m.body_ipos[b], om.attrs["com"], atol=1e-6)
    assert contacts == {"hulls": 0, "bare": contacts["bare"]} and contacts["bare"] >= 1
    assert masses["hulls"] == pytest.approx(200.0 * (0.024 + 0.007), rel=1e-6)
    import trimesh

    hull = trimesh.Trimesh(om.vertices, om.faces).convex_hull
    assert masses["bare"] == pytest.approx(200.0 * hull.volume, rel=1e-3) and masses["bare"] > 5 * masses["hulls"]
