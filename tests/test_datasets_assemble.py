"""Sequence assembly kernels: hinge angles, rigid changes, heading canonicalisation."""

from __future__ import annotations

import numpy as np
import pytest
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


def test_compiled_smpl_hinge_angles_equal_the_numpy_reference():
    """The blocked SIMD kernel (gather + y-up -> z-up + exp map + Euler) equals the numpy path on random
    axis-angles up to 2.5 pi, across block boundaries, at gimbal lock and at the zero rotation."""
    from interprior.body_models.skeleton import TO_INTERMIMIC, yup_to_zup
    from interprior.geometry import _rotations_numba as K

    g = np.random.default_rng(7)
    for model, J in (("smplh", 52), ("smplx", 55)):
        T = K.EULER_BLOCK // 51 * 2 + 5  # three blocks, the last one partial
        axis = R.quat_normalize(g.normal(size=(T, J, 4)))[..., 1:]
        pose = axis / np.linalg.norm(axis, axis=-1, keepdims=True) * g.uniform(0, 2.5 * np.pi, size=(T, J, 1))
        idx = TO_INTERMIMIC[model][1:]
        locked = R.quat_to_axis_angle(R.euler_to_quat(np.array([[0.3, np.pi / 2, -0.2], [1.0, -np.pi / 2, 0.5]]),
                                                      "XYZ"))  # fmt: skip
        pose[3, idx[4]] = locked[0][[1, 2, 0]]  # z-up (a, b, c) = y-up (b, c, a)
        pose[T - 1, idx[50]] = locked[1][[1, 2, 0]]
        pose[5, idx[7]] = 0.0
        ref = euler_xyz(R.axis_angle_to_quat(yup_to_zup(pose[:, idx]))).reshape(T, -1)
        got = hinge_angles_from_smpl(pose, model)
        assert got.dtype == np.float64 and got.shape == (T, 153)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
        assert got[3, 12:15][2] == 0.0 and got[T - 1, 150:153][2] == 0.0  # lock: all of it in a, c = 0
        got32 = hinge_angles_from_smpl(pose, model, np.float32)
        assert got32.dtype == np.float32
        np.testing.assert_array_equal(got32, got.astype(np.float32))


def test_split_angular_velocity_equals_the_numpy_reference():
    """``angular_velocity_split`` (atan2 as one numpy call) equals the numpy definition: backward differences of
    the log map, frame 0 copies frame 1, a single frame gives zeros; float32 stays float32."""
    from interprior.geometry import _rotations_numba as K

    g = np.random.default_rng(11)
    T, M = 400, 52
    q = R.axis_angle_to_quat(np.cumsum(g.normal(scale=0.08, size=(T, M, 3)), axis=0))
    q[50] = q[49]  # no motion
    q[90] = -q[89]  # the same rotation with the other sign is no motion either
    q[120:] = R.quat_mul(R.axis_angle_to_quat(np.array([0.0, 0.0, 3.0])), q[120:])  # one large jump
    dq = R.quat_mul(q[1:], R.quat_conjugate(q[:-1]))
    ref = np.concatenate([np.zeros((1, M, 3)), R.quat_to_axis_angle(dq) * 30.0])
    ref[0] = ref[1]
    got = K.angular_velocity_split(q, 30.0)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    assert np.abs(got[50]).max() < 1e-9 and np.abs(got[90]).max() < 1e-9
    got32 = K.angular_velocity_split(q.astype(np.float32), 30.0)
    assert got32.dtype == np.float32
    np.testing.assert_allclose(got32, ref, rtol=0, atol=2e-4)
    np.testing.assert_allclose(got32, K.angular_velocity(q.astype(np.float32), 30.0), rtol=1e-6, atol=1e-5)
    assert np.array_equal(K.angular_velocity_split(q[:1], 30.0), np.zeros((1, M, 3)))


def test_one_pass_track_kernels_give_the_same_bits_as_numpy():
    """``linear_velocity`` and ``normalize_continuous_f32`` are the numpy definitions bit for bit: backward
    differences (frame 0 = frame 1, one frame -> zeros); float32 unit quaternions with running hemisphere signs,
    zero-norm quaternions left alone."""
    from interprior.geometry import _rotations_numba as K
    from interprior.reference.schema import _continuous

    g = np.random.default_rng(5)
    p = g.normal(size=(300, 52, 3)).astype(np.float32)
    ref = np.concatenate([(p[1:2] - p[:1]) * 30.0, (p[1:] - p[:-1]) * 30.0])
    np.testing.assert_array_equal(K.linear_velocity(p, 30.0), ref)
    assert K.linear_velocity(p, 30.0).dtype == np.float32
    np.testing.assert_array_equal(K.linear_velocity(p[:1], 30.0), np.zeros((1, 52, 3), np.float32))
    q = R.axis_angle_to_quat(np.cumsum(g.normal(scale=0.4, size=(300, 52, 3)), axis=0))
    q = q * g.uniform(0.5, 2.0, size=(300, 52, 1)) * np.where(g.random((300, 52, 1)) < 0.3, -1.0, 1.0)
    q[40, 3] = 0.0  # a zero quaternion keeps the running sign
    q32 = q.astype(np.float32)
    ref = _continuous(R.quat_normalize(q32))
    got = K.normalize_continuous_f32(q)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, ref)
    assert np.all(np.sum(got[1:] * got[:-1], axis=-1)[41:] >= 0)  # one hemisphere between consecutive frames


def test_compiled_hinge_kernel_refuses_out_of_range_joints():
    from interprior.geometry import _rotations_numba as K

    with pytest.raises(IndexError):
        K.smpl_to_euler_xyz(np.zeros((3, 22, 3)), np.arange(1, 52))
    with pytest.raises(ValueError):
        K.smpl_to_euler_xyz(np.zeros((3, 52)), np.arange(1, 52))
