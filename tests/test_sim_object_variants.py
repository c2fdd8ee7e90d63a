"""Object-shape randomisation: scaled variants in one compiled scene, one active per simulation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from interprior.sim.backend import MujocoCBackend
from interprior.sim.object_variants import (
    ShapeRandomization,
    floor_lift,
    scaled_inertia,
    scaled_object,
    variant_scales,
)
from interprior.sim.scene import BoxObject, build_embodiment_scene

BOX = BoxObject((0.2, 0.15, 0.1))
SHAPES = ShapeRandomization(count=3, uniform_scale=(1.3, 1.5), axis_scale=(0.8, 1.2))  # large: easy to tell apart


def box_inertia(h, rho=1.0):
    """Principal inertia of a solid box with half extents ``h`` (m): m/3 (b^2 + c^2), ..."""
    a, b, c = h
    m = rho * 8 * a * b * c
    return m, np.diag([m * (b * b + c * c) / 3, m * (a * a + c * c) / 3, m * (a * a + b * b) / 3])


def box_sdf(p, h):
    q = np.abs(p) - h
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)


@pytest.fixture(scope="module")
def scene():
    return build_embodiment_scene("g1_39", BOX, shapes=SHAPES)


def test_scaled_inertia_matches_the_box_formula():
    h, s = np.array([0.2, 0.15, 0.1]), np.array([1.2, 0.9, 1.5])
    _, i0 = box_inertia(h)
    _, i1 = box_inertia(h * s)
    np.testing.assert_allclose(scaled_inertia(i0, s), i1, rtol=1e-12)


def test_variant_scales_are_seeded_and_start_with_the_original():
    a, b = variant_scales(SHAPES), variant_scales(SHAPES)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (4, 3) and (a[0] == 1).all() and (a[1:] >= 1.3 * 0.8 - 1e-9).all()
    assert not np.allclose(a, variant_scales(ShapeRandomization(count=3, seed=1, uniform_scale=(1.3, 1.5))))
    with pytest.raises(ValueError, match="thickness"):
        variant_scales(ShapeRandomization(count=1, kinds=("thickness",)))


def test_scene_holds_every_shape_and_the_model_is_the_original(scene):
    v, m = scene.variants, scene.model
    plain = build_embodiment_scene("g1_39", BOX)
    ob = scene.object_body_id
    assert v.count == 4 and [len(g) for g in v.geom_ids] == [1, 1, 1, 1]
    assert m.body_mass[ob] == pytest.approx(plain.model.body_mass[plain.object_body_id])
    np.testing.assert_allclose(m.body_inertia[ob], plain.model.body_inertia[plain.object_body_id], rtol=1e-9)
    assert m.geom_contype[v.geom_ids[0]] != 0 and (m.geom_contype[np.concatenate(v.geom_ids[1:])] == 0).all()
    for k in range(4):  # each shape's mass and inertia: the box formula at density 200
        mass, inertia = box_inertia(np.asarray(BOX.half_extents) * v.scales[k], rho=200.0)
        assert v.mass[k] == pytest.approx(mass, rel=1e-9)
        np.testing.assert_allclose(np.sort(v.inertia[k]), np.sort(np.diag(inertia)), rtol=1e-9)


def test_each_simulation_collides_and_weighs_as_its_own_shape(scene):
    v, m, n = scene.variants, scene.model, 8
    b = MujocoCBackend(scene, n, nthread=1)
    var = np.arange(n) % v.count
    b.apply_object_variants(var)
    b.apply_dynamics({"obj_mass_scale": np.full(n, 2.0)})
    q = np.tile(m.qpos0, (n, 1))
    q[:, scene.root_qpos_adr:scene.root_qpos_adr + 3] = [5.0, 5.0, 0.8]  # robot far away
    oa = scene.object_qpos_adr
    q[:, oa:oa + 3], q[:, oa + 3:oa + 7] = [0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]
    b.set_state(np.arange(n), q, np.zeros((n, m.nv)))
    for _ in range(60):
        b.step(np.zeros((n, m.nu)))
    rest_z = b.fields()["qpos"][:, oa + 2]
    np.testing.assert_allclose(rest_z, BOX.half_extents[2] * v.scales[var, 2], atol=1e-3)  # on its own bottom face
    np.testing.assert_allclose(b.batch.expand("body_mass")[:, scene.object_body_id], 2.0 * v.mass[var], rtol=1e-12)
    with pytest.raises(ValueError):
        b.apply_object_variants(np.full(n, 4))


def test_floor_lift_hand_computed():
    support = np.array([[[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]], dtype=float) * 0.1
    support = np.concatenate([support, support * 1.5, support * 0.5])  # shapes 0, 1 (x1.5), 2 (x0.5)
    quat = np.tile([1.0, 0, 0, 0], (4, 1))
    pos = np.array([[0, 0, 0.1], [0, 0, 0.1], [0, 0, 0.5], [0, 0, 0.12]])  # resting, resting, carried, carried low
    lift = floor_lift(support, np.array([1, 2, 1, 1]), pos, quat)
    np.testing.assert_allclose(lift, [0.05, -0.05, 0.0, 0.03], atol=1e-12)
    # a tilted resting cube: its lowest corner stays on the floor
    q45 = np.array([[np.cos(np.pi / 8), np.sin(np.pi / 8), 0.0, 0.0]])
    z0 = 0.1 * np.sqrt(2)
    assert floor_lift(support, np.array([1]), np.array([[0.0, 0.0, z0]]), q45)[0] == pytest.approx(0.5 * z0)


def test_env_reads_each_shape_distance_and_resets_it_onto_the_floor(scene):
    from interprior.sim.env import EnvConfig, HoiVecEnv
    from interprior.sim.playback import record_rollout
    from interprior.sim.reset import MotionLibrary, ResetNoise
    from tests.test_sim_env import standing_qpos

    plain = build_embodiment_scene("g1_39", BOX)
    q = standing_qpos(plain, 1, box_x=0.5)[0]
    q[plain.object_qpos_adr + 2] = BOX.half_extents[2]  # the box rests on the floor throughout
    seq = record_rollout(plain, q, q[plain.actuator_qpos_adr], 12, "g1_hold", "g1_39")
    lib = MotionLibrary.from_sequences([seq], scene, "hinge")
    n = 8
    zero = ResetNoise(0.0, 0.0, 0.0, 0.0, 0.0)
    env = HoiVecEnv(scene, lib, EnvConfig(num_envs=n, nthread=1, reset_noise=zero))
    env.reset(seed=0)
    var = env.variant.numpy()
    assert sorted(np.bincount(var, minlength=4)) == [2, 2, 2, 2]
    f = env.backend.fields()
    oa = scene.object_qpos_adr
    half = np.asarray(BOX.half_extents) * scene.variants.scales[var]
    ref_z = lib.qpos[env.lib.global_index(env.seq, env.t).numpy(), oa + 2]
    np.testing.assert_allclose(f["qpos"][:, oa + 2] - ref_z, half[:, 2] - BOX.half_extents[2], atol=2e-3)
    q = f["qpos"].copy()  # move each object onto the pelvis (no stepping): several body origins fall inside it
    q[:, oa:oa + 3] = q[:, scene.root_qpos_adr:scene.root_qpos_adr + 3]
    env.backend.set_state(np.arange(n), q, f["qvel"].copy())
    st = env.read_state(fused=False)
    local = (st.body_pos - st.obj_pos[:, None]).numpy()  # the box is not rotated in this reference
    exact = np.stack([box_sdf(local[i], half[i]) for i in range(n)])
    inside = (np.abs(local) < half[:, None] + 0.09).all(-1)  # within each shape's grid (exact there; beyond, a bound)
    assert inside.sum() >= 3 * n
    np.testing.assert_allclose(st.body_obj_dist.numpy()[inside], exact[inside], atol=0.01)
    # the reference keeps the original shape's distances
    ref_local = (lib.state.body_pos[0] - lib.state.obj_pos[0]).numpy()
    inside = (np.abs(ref_local) < np.asarray(BOX.half_extents) + 0.09).all(-1)
    np.testing.assert_allclose(lib.state.body_obj_dist[0].numpy()[inside],
                               box_sdf(ref_local, np.asarray(BOX.half_extents))[inside], atol=0.01)
    env.reset(seed=1)
    for _ in range(3):
        obs, rew, *_ = env.step(torch.zeros(n, 29))
        assert torch.isfinite(rew).all() and torch.isfinite(obs["obs"]).all()


def test_scaled_mesh_object_rebuilds_its_sdf_and_mass():
    from interprior.procedural import walk_and_lift
    from interprior.sim.mesh_object import MeshObject
    from interprior.sim.object_variants import mass_properties

    _, mesh, _ = walk_and_lift()
    obj = MeshObject.from_reference(mesh)
    half = (mesh.vertices.max(0) - mesh.vertices.min(0)) / 2
    s = np.array([1.1, 0.9, 1.05])
    v = scaled_object(obj, s, sdf_resolution=48)
    from scipy.spatial.transform import Rotation

    pts = np.random.default_rng(0).uniform(-1.5, 1.5, (200, 3)) * half * s
    from interprior.geometry.sdf import query_sdf

    d, _ = query_sdf(v.sdf_grid(), torch.as_tensor(pts, dtype=torch.float32))
    voxel = float(np.max(v.sdf_grid().spacing))
    np.testing.assert_allclose(d.numpy(), box_sdf(pts, half * s), atol=voxel)
    props = mass_properties(v, type("C", (), {"object_density": 200.0, "object_friction": 0.9})())
    mass, inertia = box_inertia(half * s, rho=200.0)
    assert props["mass"] == pytest.approx(mass, rel=1e-6)
    rot = Rotation.from_quat(props["iquat"][[1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(rot @ np.diag(props["inertia"]) @ rot.T, inertia, rtol=1e-5, atol=1e-9)


def test_fused_state_read_uses_each_envs_grid(scene, monkeypatch):
    """With object variants the env keeps its one-pass numba state read; it equals the torch path, and a reader of
    stacked grids of different sizes (padded) equals ``query_sdf`` with the same object index."""
    from interprior.geometry.sdf import query_sdf, stack_grids
    from interprior.sim._fused_state import FusedStateReader
    from interprior.sim.env import EnvConfig, HoiVecEnv
    from interprior.sim.reset import MotionLibrary
    from tests.test_sim_env import g1_reference
    from tests.test_sim_fused_state import assert_states_close, fake_fields

    lib = MotionLibrary.from_sequences([g1_reference(scene, 12)], scene, "hinge")
    env = HoiVecEnv(scene, lib, EnvConfig(num_envs=8, nthread=1, seed=2))
    assert env._fused_read is not None and env._fused_read.gidx is not None
    f, _ = fake_fields(env, 8, seed=4)
    monkeypatch.setattr(env.backend, "fields", lambda: f)
    assert_states_close(env.read_state(), env.read_state(fused=False))
    # grids of different sizes in one stack: each env reads only its own samples
    grids = [BoxObject((0.2, 0.15, 0.1)).sdf_grid(32), BoxObject((0.3, 0.1, 0.2)).sdf_grid(19)]
    stacked = stack_grids(grids)
    gidx = np.array([0, 1, 1, 0, 1, 0, 0, 1])
    m = scene.model
    read = list(scene.body_ids) + [scene.object_body_id]
    reader = FusedStateReader(read, m.body_rootid[read], scene.num_bodies, m.nbody, m.nsensordata,
                              scene.contact_adr, stacked, gidx)
    st = reader(f)
    from interprior.geometry import rotations as R

    local = R.quat_rotate_inverse(st.obj_quat[:, None], st.body_pos - st.obj_pos[:, None])
    d = torch.stack([query_sdf(grids[g], local[i])[0] for i, g in enumerate(gidx)])  # each grid on its own
    torch.testing.assert_close(st.body_obj_dist, d, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="grid_index"):
        FusedStateReader(read, m.body_rootid[read], scene.num_bodies, m.nbody, m.nsensordata, scene.contact_adr,
                         stacked)
    with pytest.raises(IndexError, match="grid_index"):
        FusedStateReader(read, m.body_rootid[read], scene.num_bodies, m.nbody, m.nsensordata, scene.contact_adr,
                         stacked, np.full(8, 2))


def test_hull_object_with_an_offset_centre_of_mass():
    """A decomposed mesh object whose centre of mass is off its origin: each variant's COM is the scaled COM, its
    mass and inertia follow the box formula, and each simulation gets its own shape's COM."""
    from interprior.procedural import box_mesh
    from interprior.sim.mesh_object import MeshObject

    h, c = np.array([0.2, 0.1, 0.15]), np.array([0.1, -0.05, 0.02])  # a box hull centred at c
    verts, faces = box_mesh(2 * h)
    corners = np.asarray(verts, dtype=np.float64) + c
    m1, i1 = box_inertia(h)
    obj = MeshObject(corners, faces, "offset_box", hulls=(corners,), volume_m3=8 * h.prod(), com=c,
                     inertia_unit_density=i1, sdf=BoxObject(tuple(h)).sdf_grid())
    shapes = ShapeRandomization(count=2, uniform_scale=(1.2, 1.3), axis_scale=(0.8, 1.2))
    sc = build_embodiment_scene("g1_39", obj, shapes=shapes)
    v = sc.variants
    for k in range(3):
        mass, inertia = box_inertia(h * v.scales[k], rho=200.0)
        assert v.mass[k] == pytest.approx(mass, rel=1e-9)
        np.testing.assert_allclose(v.ipos[k], c * v.scales[k], atol=1e-9)
        np.testing.assert_allclose(np.sort(v.inertia[k]), np.sort(np.diag(inertia)), rtol=1e-7)
    b = MujocoCBackend(sc, 3, nthread=1)
    b.apply_object_variants(np.array([2, 0, 1]))
    np.testing.assert_allclose(b.batch.expand("body_ipos")[:, sc.object_body_id], v.ipos[[2, 0, 1]])
