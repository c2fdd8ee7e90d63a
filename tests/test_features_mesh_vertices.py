"""Vertex path: SMPL-X vertices segmented per body (on the synthetic body-model files) against a brute-force
world-frame oracle."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from interprior.body_models import skeleton as sk
from interprior.features.distances import MeshBackend
from interprior.features.mesh_vertices import joint_to_body, vertex_object_distances, vertex_segmentation
from interprior.geometry import rotations as R

NAMES = list(sk.INTERMIMIC_BODY_NAMES)


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    from interprior.body_models.body_model import BodyModel
    from interprior.body_models.synthetic import write_synthetic_model

    d = tmp_path_factory.mktemp("bm")
    write_synthetic_model(d, "smplx", "neutral")
    return BodyModel.load("smplx", "neutral", d)


def test_joint_to_body_maps_jaw_and_eyes_to_head():
    jb = joint_to_body("smplx", NAMES)
    head = NAMES.index("Head")
    for j in (22, 23, 24):  # jaw, eyes
        assert jb[j] == head
    assert jb[20] == NAMES.index("L_Wrist") and jb[0] == 0
    assert sorted(set(jb.tolist())) == list(range(52))  # every body has a joint


def test_segmentation_is_spatially_right(model):
    ids, off = vertex_segmentation(model.arrays.weights, joint_to_body("smplx", NAMES), 52, max_per_body=10_000)
    rest = model.arrays.v_template
    joints = model.rest_joints()
    for name, joint in (("L_Wrist", 20), ("R_Knee", 5), ("Head", 15)):
        b = NAMES.index(name)
        v = rest[ids[off[b]:off[b + 1]]]
        # the body's vertices surround its own joint, not another one
        assert np.linalg.norm(v.mean(0) - joints[joint]) < np.linalg.norm(v.mean(0) - joints[0]) + 1e-9
        assert np.linalg.norm(v - joints[joint], axis=1).min() < 0.1


def test_vertex_distances_match_world_oracle(model):
    rng = np.random.default_rng(0)
    T = 4
    pose = rng.normal(scale=0.2, size=(T, model.num_joints, 3))
    trans = rng.normal(scale=0.05, size=(T, 3))
    verts, _ = model.vertices(pose, trans)
    ids, off = vertex_segmentation(model.arrays.weights, joint_to_body("smplx", NAMES), 52, max_per_body=64)
    box = trimesh.creation.box(extents=(0.3, 0.2, 0.25))
    obj_pos = verts[:, ids[off[NAMES.index("L_Wrist")]]] + np.array([0.1, 0.05, 0.0])  # next to the left hand
    obj_quat = R.quat_normalize(rng.normal(size=(T, 4)))
    sd, vec, low = vertex_object_distances(verts, ids, off, obj_pos, obj_quat, MeshBackend(box.vertices, box.faces))
    for t in range(T):
        posed = R.quat_rotate(np.broadcast_to(obj_quat[t], (8, 4)), box.vertices) + obj_pos[t]
        world = MeshBackend(posed, box.faces)
        for b in (0, NAMES.index("L_Wrist"), NAMES.index("R_Toe")):
            v = verts[t, ids[off[b]:off[b + 1]]]
            d, dv = world(v)
            k = int(np.argmin(d))
            assert sd[t, b] == pytest.approx(d[k], abs=1e-5)
            np.testing.assert_allclose(vec[t, b], dv[k], atol=1e-5)
            assert low[t, b] == pytest.approx(v[:, 2].min(), abs=1e-6)
    assert sd[:, NAMES.index("L_Wrist")].max() < 0.05  # the box was put at the hand


def test_corpus_uses_vertices_when_model_files_exist(model, tmp_path):
    from interprior.features.corpus import compute_corpus_features
    from interprior.procedural import demo_corpus, embodiment
    from interprior.reference import schema as S
    from interprior.reference.io import open_reference, write_corpus

    rng = np.random.default_rng(1)
    T = 20
    pose = rng.normal(scale=0.15, size=(T, model.num_joints, 3))
    trans = np.cumsum(rng.normal(scale=0.01, size=(T, 3)), axis=0) + [0, 0, 1.0]
    joints, rots = model.forward(pose, trans)
    table = sk.SMPLX_TO_INTERMIMIC
    human = S.human_from_poses(joints[:, table], rots[:, table], 30.0, smpl_pose=pose.astype(np.float32),
                               smpl_trans=trans.astype(np.float32), betas=np.zeros(10, np.float32))
    base = demo_corpus(1)
    mesh = next(iter(base.objects.values()))
    obj = S.object_from_poses(joints[:, 20] + [0.0, 0.0, -0.3], np.tile([1.0, 0, 0, 0], (T, 1)), 30.0)
    meta = S.SequenceMeta(dataset="test", object_id=mesh.object_id, embodiment="smplx_humanoid", gender="neutral",
                          extra={"smpl_model": "smplx"})
    base.sequences["with_smpl"] = S.Sequence("with_smpl", meta, human, obj)
    path = tmp_path / "c.h5"
    write_corpus(path, S.Corpus(embodiments={"smplx_humanoid": embodiment()}, objects=base.objects,
                                sequences=base.sequences))
    rep = compute_corpus_features(path, progress=False, body_models_dir=model.source.parents[1])
    assert rep.ok
    assert rep.surfaces["with_smpl"] == "mesh vertices"
    assert rep.surfaces["procedural_walk_lift_000"] == "no SMPL parameters"
    with open_reference(path) as rf:
        ct = rf.read_sequence("with_smpl").contact
        other = rf.read_sequence("procedural_walk_lift_000").contact
    assert ct.attrs["body_surface"] == "mesh_vertices" and other.attrs["body_surface"] == "collision_primitives"
    verts, _ = model.vertices(pose, trans)
    ids, off = vertex_segmentation(model.arrays.weights, joint_to_body("smplx", NAMES), 52)
    sd, _, _ = vertex_object_distances(verts, ids, off, obj.pos, obj.quat, MeshBackend(mesh.vertices, mesh.faces))
    np.testing.assert_allclose(ct.signed_distance, sd, atol=1e-5)
