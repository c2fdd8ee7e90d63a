"""Sequence assembly kernels: hinge angles, rigid changes, heading canonicalisation."""

from __future__ import annotations

import numpy as np
from interprior.datasets.assemble import (
    euler_xyz,
    heading_transform,
    hinge_angles,
    hinge_angles_from_smpl,
    hinge_to_local_quats,
    local_quats,
    rigid_transform,
)

from interprior.geometry import rotations as R


def test_euler_xyz_matches_the_rotation_module():
    q = R.quat_normalize(np.random.default_rng(0).normal(size=(5000, 4)))
    np.testing.assert_allclose(euler_xyz(q), R.quat_to_euler(q, "XYZ"), atol=1e-9)
    # hinge x, then y, then z (MuJoCo's three hinges of a body) recompose the rotation, gimbal lock included
    lock = R.euler_to_quat(np.array([[0.3, np.pi / 2, -0.2], [1.0, -np.pi / 2, 0.5]]), "XYZ")
    back = R.euler_to_quat(euler_xyz(lock), "XYZ")
    assert np.max(R.quat_angle_between(back, lock)) < 1e-6


def test_hinge_angles_from_bodies_and_from_smpl_agree():
    from interprior.datasets.fixtures.motion import procedural

    gt = procedural(20, "smplx", 16, seed=3, hand_pose=True)
    _, body_quat = gt.bodies()
    a = hinge_to_local_quats(hinge_angles(body_quat))
    b = hinge_to_local_quats(hinge_angles_from_smpl(gt.pose, "smplx"))
    assert np.max(R.quat_angle_between(a, local_quats(body_quat))) < 1e-5
    assert np.max(R.quat_angle_between(b, local_quats(body_quat))) < 1e-6


def test_rigid_and_heading_transforms():
    rng = np.random.default_rng(1)
    q = R.quat_normalize(rng.normal(size=(4, 4)))
    p = rng.normal(size=(4, 3))
    G, d = heading_transform(q[0], p[0])
    p2, q2 = rigid_transform(G, d, p, q)
    assert abs(float(R.heading_angle(q2[0]))) < 1e-9 and np.allclose(p2[0, :2], 0) and np.isclose(p2[0, 2], p[0, 2])
    # distances and relative rotations are preserved
    assert np.allclose(np.linalg.norm(p2 - p2[0], axis=1), np.linalg.norm(p - p[0], axis=1))
    assert np.allclose(R.quat_angle_between(q2[1:], q2[:1]), R.quat_angle_between(q[1:], q[:1]))
    p3, q3 = rigid_transform(np.eye(3), np.array([0, 0, 0.5]), p, q)  # a pure floor shift
    assert np.allclose(p3 - p, [0, 0, 0.5]) and np.array_equal(q3, q)
