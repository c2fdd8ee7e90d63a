"""SMPL parameters -> InterMimic humanoid bodies, checked against the real InterMimic .pt fixtures and omomo.xml."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from interprior.body_models import (
    humanoid_pose_from_bodies,
    humanoid_rest_offsets,
    smpl_to_humanoid_bodies,
)
from interprior.body_models import skeleton as sk
from interprior.geometry.rotations import (
    axis_angle_to_quat,
    heading_angle,
    quat_angle_between,
    quat_rotate,
    xyzw_to_wxyz,
)
from tests.conftest import fixture_path

mujoco = pytest.importorskip("mujoco")


def _omomo_rest():
    """omomo.xml body offsets (z-up) -> SMPL-H rest joints (y-up), pelvis at the origin."""
    m = mujoco.MjModel.from_xml_path(str(fixture_path("intermimic", "assets", "smplx", "omomo.xml")))
    pos = sk.offsets_to_positions(m.body_pos[1:].copy(), sk.INTERMIMIC_PARENTS)
    rest = np.zeros((52, 3))
    rest[sk.SMPLH_TO_INTERMIMIC] = sk.zup_to_yup(pos)
    return m, rest


def _load_pt(*parts, skip=0):
    from interprior.safe_load import load_torch

    x = load_torch(fixture_path("intermimic", *parts)).detach().numpy().astype(np.float64)[skip:]
    T = len(x)
    return dict(root_pos=x[:, 0:3], dof=x[:, 9:162].reshape(T, 51, 3), body_pos=x[:, 162:318].reshape(T, 52, 3),
                body_rot=xyzw_to_wxyz(x[:, 383:591].reshape(T, 52, 4)))


def test_rest_pose_alignment_matches_omomo_xml():
    m, rest = _omomo_rest()
    # SMPL standing upright in a z-up world: global orient = U, zero local pose -> identity body frames
    pose = np.zeros((1, 52, 3))
    from interprior.geometry.rotations import quat_to_axis_angle

    pose[0, 0] = quat_to_axis_angle(sk.UPRIGHT_QUAT_WXYZ)
    bp, bq = smpl_to_humanoid_bodies(pose, -rest[None, 0], model_type="smplh", rest_joints=rest)
    np.testing.assert_allclose(np.abs(bq[0, :, 0]), 1.0, atol=1e-12)
    # positions equal MuJoCo's qpos0 body positions (pelvis at the origin)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(bp[0], d.xpos[1:], atol=1e-9)
    names = sk.INTERMIMIC_BODY_NAMES
    assert bp[0, names.index("L_Hip"), 1] > 0 > bp[0, names.index("R_Hip"), 1]  # left = +y
    assert bp[0, names.index("L_Toe"), 0] > bp[0, names.index("L_Ankle"), 0]  # facing +x
    assert bp[0, names.index("Head"), 2] > 0.4  # up = +z
    np.testing.assert_allclose(humanoid_rest_offsets(rest, "smplh")[1:], m.body_pos[2:], atol=1e-12)


@pytest.mark.parametrize("rel,skip", [(("OMOMO_retarget", "sub2_largetable_000.pt"), 1),
                                      (("OMOMO_new", "sub2_woodchair_010.pt"), 0)])
def test_rotation_convention_matches_pt_dof(rel, skip):
    """exp(dof_k) of the real files equals U exp(aa_j) U^-1, i.e. dof_k == yup_to_zup(aa_j)."""
    x = _load_pt(*rel, skip=skip)
    pose = humanoid_pose_from_bodies(x["body_rot"])
    aa = pose[:, sk.SMPLH_TO_INTERMIMIC[1:]]
    lhs = axis_angle_to_quat(x["dof"])
    rhs = axis_angle_to_quat(sk.yup_to_zup(aa))
    assert quat_angle_between(lhs, rhs).max() < 1e-5
    # and the forward map gives back body_rot from the SMPL pose (any skeleton)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, bq = smpl_to_humanoid_bodies(pose, x["root_pos"], model_type="smplh")
    assert quat_angle_between(bq, x["body_rot"]).max() < 1e-6
    # frame-0 heading: the subject faces -y (formats.md §8.2)
    fwd = quat_rotate(bq[0, 0], np.array([1.0, 0, 0]))
    assert fwd[1] < -0.95
    assert abs(np.degrees(heading_angle(bq[0, 0])) + 90) < 1.0


def test_positions_reproduce_simulated_reference():
    """OMOMO_retarget body_pos is FK over omomo.xml: our FK with that skeleton reproduces it to < 1e-5 m."""
    _, rest = _omomo_rest()
    x = _load_pt("OMOMO_retarget", "sub2_largetable_000.pt", skip=1)
    pose = humanoid_pose_from_bodies(x["body_rot"])
    # build the SMPL pose from dof_pos directly (independent of body_rot except the root)
    pose[:, sk.SMPLH_TO_INTERMIMIC[1:]] = sk.zup_to_yup(x["dof"])
    bp, bq = smpl_to_humanoid_bodies(pose, x["root_pos"] - rest[0], model_type="smplh", rest_joints=rest)
    assert np.abs(bp - x["body_pos"]).max() < 1e-5
    assert quat_angle_between(bq, x["body_rot"]).max() < 1e-5
    # the same motion on SMPL-X parameters (jaw/eyes zero) gives the same bodies
    px = np.zeros((len(pose), 55, 3))
    px[:, sk.SMPLH_FROM_SMPLX] = pose
    rx = np.zeros((55, 3))
    rx[sk.SMPLH_FROM_SMPLX] = rest
    rx[22:25] = rest[15]
    bp2, bq2 = smpl_to_humanoid_bodies(px, x["root_pos"] - rest[0], model_type="smplx", rest_joints=rx)
    np.testing.assert_allclose(bp2, bp, atol=1e-12)


def test_mean_shape_is_close_to_subject_shape():
    x = _load_pt("OMOMO_new", "sub2_largetable_000.pt")
    pose = humanoid_pose_from_bodies(x["body_rot"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bp, _ = smpl_to_humanoid_bodies(pose, x["root_pos"] - sk.MEAN_SHAPE_REST_JOINTS["smplh"][0],
                                        model_type="smplh")
    err = np.linalg.norm(bp - x["body_pos"], axis=-1)[:, :17]  # body (fingers of this subject differ more)
    assert err.mean() < 0.06 and err.max() < 0.15
