"""Object asset pipeline: bad input, repair, decomposition, cache/atomicity, MJCF/URDF/USD reload + drop test."""

from __future__ import annotations

import json
import os
import warnings

import numpy as np
import pytest
import trimesh
from interprior.assets_pipeline.build import AssetConfig, build_object_asset, build_variants
from interprior.assets_pipeline.decompose import DecomposeConfig, decompose
from interprior.assets_pipeline.repair import RepairConfig, load_mesh, repair_mesh
from interprior.assets_pipeline.sdf_grid import SdfConfig

from interprior.errors import InputError

SMALL = AssetConfig(sdf=SdfConfig(resolution=40, max_voxels=150_000, surface_points=512),
                    decompose=DecomposeConfig(quality_samples=4000))


def l_shape() -> trimesh.Trimesh:
    """Two 0.1 m square bars: 0.4 x 0.1 x 0.1 along x, 0.1 x 0.1 x 0.3 standing on its right end.
    Volume 0.004 + 0.003 = 0.007 m³ (hand computed)."""
    a = trimesh.creation.box((0.4, 0.1, 0.1))
    b = trimesh.creation.box((0.1, 0.1, 0.4))
    b.apply_translation((0.15, 0, 0.15))
    return trimesh.boolean.union([a, b], engine="manifold")


@pytest.fixture(scope="module")
def l_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("mesh") / "ell.obj"
    l_shape().export(p)
    return p


@pytest.fixture(scope="module")
def built(l_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("assets")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_object_asset(l_path, out, SMALL), out


# ---------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("name,content,match", [
    ("empty.obj", b"", "empty file"),
    ("garbage.obj", b"this is not a mesh\n\x00\x01\x02", "no triangles|cannot be read"),
    ("points.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no triangles"),
    ("notes.txt", b"v 0 0 0\n", "unsupported mesh type"),
    ("flat.obj", b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "degenerate|no triangles"),
    ("nan.obj", b"v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "non-finite|no triangles|cannot"),
])
def test_bad_input_is_a_clear_error_and_writes_nothing(tmp_path, name, content, match):
    p = tmp_path / name
    p.write_bytes(content)
    out = tmp_path / "out"
    with pytest.raises(InputError, match=match) as ei:
        build_object_asset(p, out, SMALL)
    assert name in str(ei.value)  # the error names the file
    assert not out.exists() or not any(out.iterdir())  # no (half-written) asset folder, no temp leftovers


def test_missing_file_and_huge_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_mesh(tmp_path / "nope.obj")
    p = tmp_path / "big.obj"
    p.write_bytes(b"v 0 0 0\n" * 100)
    with pytest.raises(InputError, match="limit"):
        load_mesh(p, RepairConfig(max_file_bytes=10))


# ---------------------------------------------------------------------------------------------- repair
def test_repair_merges_closes_hole_and_fixes_orientation():
    box = trimesh.creation.box((0.2, 0.2, 0.2))
    soup = trimesh.Trimesh(box.triangles.reshape(-1, 3), np.arange(36).reshape(12, 3), process=False)  # unmerged
    holed = trimesh.Trimesh(soup.vertices, soup.faces[2:][:, ::-1], process=False)  # hole + inverted
    holed = trimesh.Trimesh(np.vstack([holed.vertices, holed.vertices[:3]]),
                            np.vstack([holed.faces, holed.faces[:1]]), process=False)  # + duplicate face
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fixed, rep, T = repair_mesh(holed)
    assert rep.duplicate_vertices_merged == 36 + 3 - 8
    assert rep.degenerate_or_duplicate_faces_removed >= 1
    assert rep.holes_closed_faces_added == 2
    assert rep.watertight and fixed.is_watertight
    assert rep.volume_m3 == pytest.approx(0.008, rel=1e-6) and fixed.volume > 0
    assert np.allclose(T[:3, 3], -holed.vertices.mean(0), atol=1e-12)  # centred on the SOURCE vertex centroid
    assert np.allclose(fixed.bounds, box.bounds - holed.vertices.mean(0), atol=1e-12)


def test_canonicalise_units_and_up_axis():
    box = trimesh.creation.box((100.0, 300.0, 200.0))  # millimetres, y-up: height 300 mm
    box.apply_translation((50, 50, 50))
    fixed, rep, T = repair_mesh(box, RepairConfig(unit_scale=0.001, up_axis="y"))
    assert np.allclose(np.sort(fixed.extents), [0.1, 0.2, 0.3])
    assert fixed.extents[2] == pytest.approx(0.3)  # y (300 mm) became z
    src = np.array([50.0, 200.0, 50.0, 1.0])
    assert np.allclose((T @ src)[:3], [0, 0, 0.15])  # top-centre of the source box -> +z 0.15 m


# ---------------------------------------------------------------------------------------------- decompose
def test_coacd_splits_the_l_and_reports_quality():
    hulls, q = decompose(l_shape(), DecomposeConfig(quality_samples=4000))
    assert 2 <= q.hull_count <= 4
    assert q.volume_ratio == pytest.approx(1.0, abs=0.02)
    assert q.hausdorff_m < 0.005
    assert [a["threshold"] for a in q.attempts] == [0.05]  # good enough at once: no thin-part retry
    one = trimesh.convex.convex_hull(l_shape().vertices)  # a single hull swallows the corner
    assert one.volume / 0.007 > 1.5


def test_vhacd_fallback_runs():
    hulls, q = decompose(l_shape(), DecomposeConfig(method="vhacd", vhacd_resolution=50_000, quality_samples=2000))
    assert q.method == "vhacd" and q.hull_count >= 2
    assert 0.8 < q.volume_ratio < 1.1  # vhacdx through trimesh (flat VTK faces): not the 1-4 % garbage


# ---------------------------------------------------------------------------------------------- build, cache
def test_asset_folder_contents_and_mass(built):
    asset, out = built
    m = asset.manifest
    for p in [asset.visual_mesh_path, asset.sdf_path, asset.surface_points_path, asset.mjcf_path,
              asset.urdf_path, asset.usd_path, *asset.hull_paths]:
        assert p.is_file(), p
    assert m["mass_properties"]["source"] == "mesh"
    assert m["mass_kg"] == pytest.approx(200.0 * 0.007, rel=1e-6)
    pts, nrm = asset.load_surface_points()
    assert pts.shape == (512, 3) and np.allclose(np.linalg.norm(nrm, axis=1), 1, atol=1e-5)
    g = asset.load_sdf()
    assert g.values.dtype == np.float16
    assert m["config"]["density"] == 200.0 and "sdf" in m["config"]  # resolved config saved beside the output


def test_rerun_does_no_work_and_params_change_the_key(built, l_path):
    asset, out = built
    before = {p: os.stat(p).st_mtime_ns for p in asset.folder.rglob("*")}
    again = build_object_asset(l_path, out, SMALL)
    assert again.manifest["cache_key"] == asset.manifest["cache_key"]
    assert {p: os.stat(p).st_mtime_ns for p in asset.folder.rglob("*")} == before
    from interprior.assets_pipeline.build import cache_key
    other = AssetConfig(sdf=SdfConfig(resolution=41, max_voxels=150_000, surface_points=512),
                        decompose=DecomposeConfig(quality_samples=4000))
    assert cache_key("x", SMALL) != cache_key("x", other)


def test_failure_mid_build_leaves_old_folder_intact(built, l_path, monkeypatch):
    asset, out = built
    manifest = (asset.folder / "manifest.json").read_text()
    import interprior.assets_pipeline.export_usd as eu

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(eu, "write_usd", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        build_object_asset(l_path, out, SMALL, force=True)
    assert (asset.folder / "manifest.json").read_text() == manifest
    assert sorted(p.name for p in out.iterdir()) == [asset.folder.name]  # no temp folder left behind


# ---------------------------------------------------------------------------------------------- exports
def _drop(model, body: str, seconds: float = 1.5):
    import mujoco
    from interprior.assets_pipeline.export_mjcf import hull_vertex_heights

    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    steps = int(seconds / model.opt.timestep)
    for _ in range(steps):
        mujoco.mj_step(model, d)
    assert np.isfinite(d.qpos).all()
    return d, hull_vertex_heights(model, d, body)


def test_mjcf_compiles_and_dropped_object_rests_on_floor(built):
    import mujoco

    asset, _ = built
    m = mujoco.MjModel.from_xml_path(str(asset.mjcf_path))
    assert m.nbody == 2 and m.body_mass[1] == pytest.approx(1.4, rel=1e-6)
    assert (m.geom_contype > 0).sum() == len(asset.hull_paths)
    from interprior.assets_pipeline.export_mjcf import add_object_body

    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
    add_object_body(spec, asset, "ell", pos=(0, 0, 0.4))
    add_object_body(spec, asset, "ell2", pos=(1.0, 0, 0.6), quat=(0.9238795, 0.3826834, 0, 0), density=500.0)
    model = spec.compile()
    assert model.body("ell2").mass[0] == pytest.approx(500 * 0.007, rel=1e-6)
    d, z = _drop(model, "ell")
    assert abs(z.min()) < 0.004  # resting on the floor: neither sinking nor floating
    assert np.abs(d.qvel).max() < 0.05  # at rest, no explosion


def test_urdf_loads_in_mujoco_with_free_joint(built):
    import mujoco
    from interprior.assets_pipeline.export_urdf import load_urdf_spec

    asset, _ = built
    fused = mujoco.MjModel.from_xml_path(str(asset.urdf_path))
    assert fused.body_mass.sum() == 0  # the known single-link trap: fused into the world
    spec = load_urdf_spec(asset.urdf_path)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
    spec.worldbody.first_body().pos = [0, 0, 0.3]
    model = spec.compile()
    assert model.nq == 7 and model.body_mass.sum() == pytest.approx(1.4, rel=1e-5)
    assert model.ngeom == 1 + len(asset.hull_paths)  # visual discarded, one geom per hull
    d, _ = _drop(model, model.body(1).name)
    assert np.abs(d.qvel).max() < 0.05 and 0.0 < d.qpos[2] < 0.3


def test_usd_has_physics_prims(built):
    from pxr import Usd, UsdGeom, UsdPhysics

    asset, _ = built
    stage = Usd.Stage.Open(str(asset.usd_path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    root = stage.GetDefaultPrim()
    assert root.HasAPI(UsdPhysics.RigidBodyAPI) and root.HasAPI(UsdPhysics.MassAPI)
    assert UsdPhysics.MassAPI(root).GetMassAttr().Get() == pytest.approx(1.4, rel=1e-5)
    cols = [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.CollisionAPI)]
    assert len(cols) == len(asset.hull_paths)
    assert all(UsdPhysics.MeshCollisionAPI(p).GetApproximationAttr().Get() == "convexHull" for p in cols)
    assert any(p.GetPath().name == "physicsScene" and p.IsA(UsdPhysics.Scene) for p in stage.Traverse())


# ---------------------------------------------------------------------------------------------- augment
def test_variants_are_seeded_and_consistent(built):
    from interprior.assets_pipeline.augment import AugmentConfig, sample_variants

    from interprior.geometry.sdf import query_sdf

    asset, out = built
    a1 = [v.to_dict() for v in sample_variants(AugmentConfig(count=3, seed=7))]
    assert a1 == [v.to_dict() for v in sample_variants(AugmentConfig(count=3, seed=7))]
    assert a1 != [v.to_dict() for v in sample_variants(AugmentConfig(count=3, seed=8))]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vs = build_variants(asset, out, AugmentConfig(count=3, seed=7), SMALL)
    uni, non, thick = vs
    s = uni.manifest["variant"]["scale"][0]
    assert uni.manifest["mass_kg"] == pytest.approx(1.4 * s**3, rel=1e-4)
    sx, sy, sz = non.manifest["variant"]["scale"]
    assert non.manifest["mass_kg"] == pytest.approx(1.4 * sx * sy * sz, rel=1e-4)
    assert non.manifest["hulls_quality"]["volume_ratio"] == pytest.approx(1.0, abs=0.03)
    assert thick.manifest["variant"]["offset_applied"]
    off, st = thick.manifest["variant"]["offset_m"], thick.manifest["variant"]["scale"][0]
    # a Minkowski offset of a solid changes its volume by about area * offset (to first order)
    dv = thick.manifest["mass_properties"]["volume_m3"] / st**3 - 0.007
    area = l_shape().area
    assert dv == pytest.approx(area * off, rel=0.25)
    # the uniform variant's grid is the base grid scaled: sdf_s(s p) = s sdf(p)
    p = asset.load_surface_points()[0][:50] * 0.9
    d0 = query_sdf(asset.load_sdf(), p, return_vector=False)
    d1 = query_sdf(uni.load_sdf(), p * s, return_vector=False)
    assert np.allclose(d1.numpy(), s * d0.numpy(), atol=2e-3)
    for v in vs:
        assert json.loads((v.folder / "manifest.json").read_text())["variant"]["seed"] == 7
