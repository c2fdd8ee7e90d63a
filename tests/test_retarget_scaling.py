"""Keypoint map and human -> robot scaling: hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from interprior.retarget import scaling as S
from interprior.retarget.keypoints import G1_KEYPOINTS, keypoint_map

from interprior.body_models.skeleton import INTERMIMIC_BODY_NAMES
from interprior.errors import InputError
from interprior.geometry import rotations as R


def test_keypoint_map_resolves_intermimic_and_smpl_names():
    km = keypoint_map("g1")
    idx = km.resolve_human(list(INTERMIMIC_BODY_NAMES))
    names = [INTERMIMIC_BODY_NAMES[i] for i in idx]
    assert names[:5] == ["Pelvis", "L_Hip", "L_Knee", "L_Ankle", "L_Toe"]
    assert names[km.index("left_wrist")] == "L_Wrist" and names[km.index("head")] == "Head"
    smpl = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
            "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
            "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"]
    assert km.resolve_human(smpl)[km.index("torso")] == smpl.index("spine3")
    with pytest.raises(InputError, match="head"):
        km.resolve_human([n for n in INTERMIMIC_BODY_NAMES if n != "Head"], "x.h5")
    par = km.parents
    assert par[0] == -1 and np.all(par[1:] < np.arange(1, len(par)))


def test_scale_about_and_object_xy():
    p = np.array([[1.0, 2.0, 1.0], [3.0, 2.0, 0.0]])
    out = S.scale_about(p, np.array([1.0, 2.0]), 0.5)
    np.testing.assert_allclose(out, [[1.0, 2.0, 0.5], [2.0, 2.0, 0.0]])
    obj = S.scale_object_xy(np.array([[3.0, 4.0, 0.7]]), np.array([1.0, 2.0]), 0.5)
    np.testing.assert_allclose(obj, [[2.0, 3.0, 0.7]])  # height (and size) unchanged


def test_bone_targets_lengths_directions_and_rigid_bones():
    parents = np.array([-1, 0, 1, 0])
    rigid = np.array([False, False, False, True])
    robot = np.array([[0, 0, 0], [0, 0, -0.3], [0, 0, -0.6], [0.0, 0.1, 0.0]])
    human = np.array([[[0, 0, 1.0], [0.4, 0, 1.0], [0.4, 0, 0.2], [0, 0.5, 1.0]]])
    rot = R.quat_to_matrix(R.axis_angle_to_quat(np.array([[0, 0, np.pi / 2]] * 4)))[None]
    out = S.bone_targets(human, parents, robot, np.array([[5.0, 0, 1.0]]), rigid, rot)
    np.testing.assert_allclose(out[0, 0], [5, 0, 1])
    np.testing.assert_allclose(out[0, 1], [5.3, 0, 1])  # robot length 0.3 along the human bone (+x)
    np.testing.assert_allclose(out[0, 2], [5.3, 0, 0.7])  # 0.3 along -z
    np.testing.assert_allclose(out[0, 3], [4.9, 0, 1.0], atol=1e-12)  # rest offset (0,0.1,0) turned 90 deg about z


def test_subject_scale_rules():
    km = G1_KEYPOINTS
    rng = np.random.default_rng(0)
    robot = rng.normal(size=(len(km.keypoints), 3))
    human = robot * 1.25
    s, info = S.subject_scale(human[None], robot, km, S.ScalingConfig(mode="skeleton"))
    assert s == pytest.approx(0.8) and info["rule"] == "skeleton"
    s, info = S.subject_scale(human[None], robot, km, S.ScalingConfig(mode="height", subject_height=1.76))
    assert s == pytest.approx(1.32 / 1.76) and info["rule"] == "config_height"
    s, info = S.subject_scale(human[None], robot, km, S.ScalingConfig(), meta_height=1.65)
    assert s == pytest.approx(0.8) and info["rule"] == "sequence_height"
    s, info = S.subject_scale(human[None], robot, km, S.ScalingConfig())  # measured: chains 1.25x the robot's
    assert info["rule"] == "measured_height" and info["human_height_m"] == pytest.approx(1.32 * 1.25)
    s, _ = S.subject_scale(human[None], robot, km, S.ScalingConfig(mode="fixed", fixed_scale=3.0))
    assert s == 1.2  # clipped to max_scale
