"""Skeleton tables: trees, mean-shape rest joints, InterMimic order (checked against the real MJCF fixtures)."""

from __future__ import annotations

import numpy as np
import pytest

from interprior.body_models import skeleton as sk
from interprior.geometry.rotations import quat_rotate
from tests.conftest import fixture_path


def test_tree_sizes_and_parents_precede_children():
    for kind, n in (("smpl", 24), ("smplh", 52), ("smplx", 55)):
        par = sk.PARENTS[kind]
        assert len(sk.JOINT_NAMES[kind]) == n == len(par) == len(sk.MEAN_SHAPE_REST_JOINTS[kind])
        assert par[0] == -1 and all(0 <= par[j] < j for j in range(1, n))
    # published SMPL parents (embodiments.md §2.1)
    assert sk.SMPL_PARENTS.tolist() == [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
                                        20, 21]
    assert sk.SMPLH_PARENTS[22:25].tolist() == [20, 22, 23] and sk.SMPLH_PARENTS[37:40].tolist() == [21, 37, 38]
    assert sk.SMPLX_PARENTS[22:25].tolist() == [15, 15, 15] and sk.SMPLX_PARENTS[25] == 20
    assert sk.SMPLX_PARENTS[40] == 21
    assert [sk.SMPLX_JOINT_NAMES[i] for i in sk.SMPLH_FROM_SMPLX] == list(sk.SMPLH_JOINT_NAMES)


def test_mean_shape_dimensions_hand_computed():
    j = sk.MEAN_SHAPE_REST_JOINTS["smpl"]
    # pelvis absolute, left hip = pelvis + offset (table row 1)
    np.testing.assert_allclose(j[0], [-0.0018, -0.2233, 0.0282])
    np.testing.assert_allclose(j[1], [-0.0018 + 0.0695, -0.2233 - 0.0914, 0.0282 - 0.0068])
    # head-to-toe ~1.50 m and wrist span ~1.37 m (embodiments.md §2.2)
    assert abs((j[15, 1] - j[10, 1]) - 1.50) < 0.02
    assert abs(np.linalg.norm(j[20] - j[21]) - 1.37) < 0.02
    # left is +x, forward is +z in the SMPL canonical frame
    assert j[1, 0] > 0 > j[2, 0] and j[10, 2] > j[7, 2]
    for kind in ("smplh", "smplx"):
        jj = sk.MEAN_SHAPE_REST_JOINTS[kind]
        lw = sk.JOINT_NAMES[kind].index("left_wrist")
        li = sk.JOINT_NAMES[kind].index("left_index1")
        assert 0.08 < np.linalg.norm(jj[li] - jj[lw]) < 0.13


def test_upright_quat_maps_smpl_frame_to_zup():
    r = quat_rotate(np.broadcast_to(sk.UPRIGHT_QUAT_WXYZ, (3, 4)), np.eye(3))
    np.testing.assert_allclose(r, [[0, 1, 0], [0, 0, 1], [1, 0, 0]], atol=1e-12)  # left->+y, up->+z, fwd->+x
    v = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(sk.yup_to_zup(v), quat_rotate(np.broadcast_to(sk.UPRIGHT_QUAT_WXYZ, (5, 4)), v))
    np.testing.assert_allclose(sk.zup_to_yup(sk.yup_to_zup(v)), v)


def test_intermimic_order_matches_omomo_xml():
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_path(str(fixture_path("intermimic", "assets", "smplx", "omomo.xml")))
    names = [m.body(i).name for i in range(1, m.nbody)]
    assert names == list(sk.INTERMIMIC_BODY_NAMES)
    assert [int(m.body_parentid[i]) - 1 for i in range(1, m.nbody)] == sk.INTERMIMIC_PARENTS.tolist()
    # the maps send SMPL-H/SMPL-X joints to the same-named InterMimic body
    body = {"Pelvis": "pelvis", "Hip": "hip", "Knee": "knee", "Ankle": "ankle", "Toe": "foot", "Torso": "spine1",
            "Spine": "spine2", "Chest": "spine3", "Neck": "neck", "Head": "head", "Thorax": "collar",
            "Shoulder": "shoulder", "Elbow": "elbow", "Wrist": "wrist"}
    for k, name in enumerate(sk.INTERMIMIC_BODY_NAMES):
        side, _, part = name.rpartition("_")
        expect = body.get(part, part.lower())
        if side:
            expect = {"L": "left_", "R": "right_"}[side] + expect
        assert sk.SMPLH_JOINT_NAMES[sk.SMPLH_TO_INTERMIMIC[k]] == expect, name
        assert sk.SMPLX_JOINT_NAMES[sk.SMPLX_TO_INTERMIMIC[k]] == expect, name
    assert sk.SMPLH_JOINT_NAMES[sk.SMPLH_TO_INTERMIMIC[18]] == "left_index1"
    assert sk.SMPLH_JOINT_NAMES[sk.SMPLH_TO_INTERMIMIC[14]] == "left_collar"


def test_mean_shape_matches_public_mjcfs():
    mujoco = pytest.importorskip("mujoco")
    # SMPL-X table vs ProtoMotions z-up MJCF (4-decimal rounding)
    m = mujoco.MjModel.from_xml_path(str(fixture_path("humanoids", "smplx_humanoid_protomotions.xml")))
    names = [m.body(i).name for i in range(1, m.nbody)]
    idx = [names.index(n) for n in sk.INTERMIMIC_BODY_NAMES]
    off = sk.yup_to_zup(sk.MEAN_SHAPE_OFFSETS["smplx"][sk.SMPLX_TO_INTERMIMIC])
    np.testing.assert_allclose(m.body_pos[1:][idx][1:], off[1:], atol=1.5e-4)
    # SMPL table vs PHC y-up MJCF
    m = mujoco.MjModel.from_xml_path(str(fixture_path("humanoids", "smpl_humanoid_phc.xml")))
    names = [m.body(i).name for i in range(1, m.nbody)]
    phc = ["Pelvis", "L_Hip", "R_Hip", "Torso", "L_Knee", "R_Knee", "Spine", "L_Ankle", "R_Ankle", "Chest",
           "L_Toe", "R_Toe", "Neck", "L_Thorax", "R_Thorax", "Head", "L_Shoulder", "R_Shoulder", "L_Elbow",
           "R_Elbow", "L_Wrist", "R_Wrist", "L_Hand", "R_Hand"]
    pos = np.array([m.body_pos[1 + names.index(n)] for n in phc])
    np.testing.assert_allclose(pos[1:], sk.MEAN_SHAPE_OFFSETS["smpl"][1:], atol=1.5e-4)
