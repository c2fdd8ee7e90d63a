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


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _quat_tracks(g, T: int) -> list[np.ndarray]:
    """Quaternion tracks (T, 4) wxyz of the kinds converters see: random, smooth with sign flips, static (delta
    rotations below the 1e-7 small-angle branch), unnormalised with a zero row."""
    smooth = R.axis_angle_to_quat(np.cumsum(g.normal(scale=0.05, size=(T, 3)), axis=0))
    smooth = smooth * np.where(g.random((T, 1)) < 0.3, -1.0, 1.0)
    static = np.tile(R.quat_normalize(g.normal(size=4)), (T, 1)) + g.normal(scale=1e-10, size=(T, 4))
    static[::3] *= -1.0
    raw = g.normal(size=(T, 4)) * 3.0
    raw[T // 2] = 0.0
    return [R.quat_normalize(g.normal(size=(T, 4))), smooth, static, raw]


def test_compiled_object_track_gives_object_from_poses_bits():
    """``assemble.object_track`` (compiled below 1024 frames) = ``schema.object_from_poses`` byte for byte, and the
    velocities are the hand-computed ones for a constant-rate turn about z and a constant-velocity slide."""
    from interprior.datasets._assemble_numba import object_track as compiled
    from interprior.datasets.assemble import object_track

    from interprior.reference.schema import object_from_poses

    g = np.random.default_rng(11)
    for T in (2, 3, 150, 1023):
        pos = g.normal(size=(T, 3))
        for quat in _quat_tracks(g, T):
            ref = object_from_poses(pos, quat, 30.0)
            got = compiled(pos, quat, 30.0)
            for a, b in zip((ref.pos, ref.quat, ref.lin_vel, ref.ang_vel), got, strict=True):
                assert _same_bits(a, b)
            via = object_track(pos.astype(np.float32), quat, 30.0)  # float32 input: converted as the numpy path
            ref32 = object_from_poses(pos.astype(np.float32), quat, 30.0)
            assert _same_bits(via.ang_vel, ref32.ang_vel) and _same_bits(via.pos, ref32.pos)
    T, w = 90, 1.5  # rad/s about +z, 0.2 m/s along x
    t = np.arange(T) / 30.0
    quat = R.axis_angle_to_quat(np.stack([0 * t, 0 * t, w * t], axis=-1))
    pos = np.stack([0.2 * t, 0 * t, 0 * t + 1.0], axis=-1)
    tr = object_track(pos, quat, 30.0)
    np.testing.assert_allclose(tr.ang_vel, np.tile([0.0, 0.0, w], (T, 1)), atol=1e-5)
    np.testing.assert_allclose(tr.lin_vel, np.tile([0.2, 0.0, 0.0], (T, 1)), atol=1e-5)
    assert object_track(pos[:1], quat[:1], 30.0).ang_vel.shape == (1, 3)  # one frame: the numpy path


def test_compiled_rotate_offset_and_positions_give_the_numpy_bits():
    from interprior.datasets import _assemble_numba as K

    from interprior.geometry import _rotations_numba as RK

    g = np.random.default_rng(12)
    pos, quat, c = g.normal(size=(200, 3)), R.quat_normalize(g.normal(size=(200, 4))), g.normal(size=3)
    assert _same_bits(K.rotate_offset(pos, quat, c), pos + R.quat_rotate(quat, np.broadcast_to(c, pos.shape)))
    quarter = R.axis_angle_to_quat(np.array([[0.0, 0.0, np.pi / 2]]))  # 90 deg about z: +x -> +y
    np.testing.assert_allclose(K.rotate_offset(np.zeros((1, 3)), quarter, np.array([1.0, 0, 0])), [[0, 1, 0]],
                               atol=1e-15)
    p = g.normal(size=(120, 52, 3))
    p[0, 0, :2] = -0.0  # numpy's p + [0, 0, dz] turns -0.0 into +0.0 in x and y: so must the kernel
    d = np.array([0.0, 0.0, -0.123])
    shifted = p.copy()
    shifted += d
    ref32 = shifted.astype(np.float32)
    got32, vel = K.positions_f32(p, 30.0, d)
    assert _same_bits(got32, ref32) and _same_bits(vel, RK.linear_velocity(ref32, 30.0))
    assert not np.signbit(got32[0, 0, :2]).any()
    got32, vel = K.positions_f32(p, 30.0)  # no shift: -0.0 stays
    assert _same_bits(got32, p.astype(np.float32)) and np.signbit(got32[0, 0, :2]).all()
    np.testing.assert_allclose(vel[5], (got32[5] - got32[4]) * 30.0, rtol=1e-6)
    assert _same_bits(K.positions_f32(p[:1], 30.0)[1], np.zeros((1, 52, 3), np.float32))


def test_make_sequence_folds_the_position_shift_into_the_float32_pass():
    from interprior.datasets.assemble import make_sequence

    from interprior.reference.schema import SequenceMeta

    g = np.random.default_rng(13)
    for T in (5, 150):  # 5 frames: the numpy path; 150: the compiled one
        bp = g.normal(size=(T, 52, 3))
        bq = R.quat_normalize(g.normal(size=(T, 52, 4)))
        op, oq = g.normal(size=(T, 3)), R.quat_normalize(g.normal(size=(T, 4)))
        d = np.array([0.0, 0.0, 0.37])
        a = make_sequence("a", SequenceMeta(dataset="x"), bp + d, bq, op, oq)
        b = make_sequence("b", SequenceMeta(dataset="x"), bp, bq, op, oq, pos_shift=d)
        for f in ("root_pos", "body_pos", "body_lin_vel", "body_quat", "body_ang_vel", "dof_pos"):
            assert _same_bits(getattr(a.human, f), getattr(b.human, f)), f
        np.testing.assert_allclose(b.human.body_pos[:, :, 2], (bp[:, :, 2] + 0.37).astype(np.float32), rtol=0)


def test_max_det_error_is_the_determinant_check():
    from interprior.datasets.common import max_det_error

    rot = R.quat_to_matrix(R.quat_normalize(np.random.default_rng(14).normal(size=(500, 4))))
    assert max_det_error(rot) < 1e-12
    assert max_det_error(np.zeros((0, 3, 3))) == 0.0
    bad = rot.copy()
    bad[7] *= 2.0  # det 8
    bad[9] = np.diag([1.0, 1.0, -1.0])  # a reflection: det -1
    assert abs(max_det_error(bad) - 7.0) < 1e-12
    assert abs(max_det_error(bad[9:10]) - 2.0) < 1e-15
    np.testing.assert_allclose(max_det_error(bad[:50]), np.abs(np.linalg.det(bad[:50]) - 1).max(), rtol=1e-12)
