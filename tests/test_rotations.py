"""The rotation module against scipy (numpy inputs) and for numpy/torch agreement."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from interprior.geometry import rotations as R

rng = np.random.default_rng(0)
SR = Rotation.random(200, random_state=1)
Q = R.xyzw_to_wxyz(SR.as_quat())  # wxyz


def test_order_round_trip():
    np.testing.assert_allclose(R.wxyz_to_xyzw(R.xyzw_to_wxyz(SR.as_quat())), SR.as_quat())


def test_matrix_conversions():
    np.testing.assert_allclose(R.quat_to_matrix(Q), SR.as_matrix(), atol=1e-12)
    q = R.matrix_to_quat(SR.as_matrix())
    np.testing.assert_allclose(R.quat_standardize(Q), q, atol=1e-12)


def test_axis_angle_conversions():
    aa = SR.as_rotvec()
    np.testing.assert_allclose(R.quat_standardize(R.axis_angle_to_quat(aa)), R.quat_standardize(Q), atol=1e-12)
    np.testing.assert_allclose(R.quat_to_axis_angle(Q), aa, atol=1e-10)
    np.testing.assert_allclose(R.axis_angle_to_matrix(aa), SR.as_matrix(), atol=1e-12)
    # zero and tiny rotations are exact
    np.testing.assert_allclose(R.axis_angle_to_quat(np.zeros(3)), [1, 0, 0, 0])
    tiny = np.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(R.quat_to_axis_angle(R.axis_angle_to_quat(tiny)), tiny, atol=1e-18)


def test_mul_and_rotate():
    S2 = Rotation.random(200, random_state=2)
    Q2 = R.xyzw_to_wxyz(S2.as_quat())
    prod = R.quat_mul(Q, Q2)
    np.testing.assert_allclose(R.quat_standardize(prod), R.quat_standardize(R.xyzw_to_wxyz((SR * S2).as_quat())),
                               atol=1e-12)
    v = rng.normal(size=(200, 3))
    np.testing.assert_allclose(R.quat_rotate(Q, v), SR.apply(v), atol=1e-12)
    np.testing.assert_allclose(R.quat_rotate_inverse(Q, v), SR.inv().apply(v), atol=1e-12)
    np.testing.assert_allclose(R.quat_angle_between(Q, Q2), (SR.inv() * S2).magnitude(), atol=1e-9)


def test_sixd_round_trip_both_layouts():
    m = SR.as_matrix()
    for layout in ("rows", "columns"):
        np.testing.assert_allclose(R.sixd_to_matrix(R.matrix_to_sixd(m, layout), layout), m, atol=1e-12)
    np.testing.assert_allclose(R.matrix_to_sixd(m, "rows")[:, :3], m[:, 0, :])


def test_euler_intrinsic_xyz():
    e = R.quat_to_euler(Q, "XYZ")
    np.testing.assert_allclose(e, SR.as_euler("XYZ"), atol=1e-12)
    np.testing.assert_allclose(R.quat_standardize(R.euler_to_quat(e, "XYZ")), R.quat_standardize(Q), atol=1e-12)


def test_slerp_matches_scipy():
    key = Rotation.random(2, random_state=3)
    t = np.linspace(0, 1, 11)
    ref = Slerp([0, 1], key)(t)
    q0, q1 = R.xyzw_to_wxyz(key.as_quat())
    out = R.slerp(np.broadcast_to(q0, (11, 4)), np.broadcast_to(q1, (11, 4)), t)
    np.testing.assert_allclose(R.quat_standardize(out), R.quat_standardize(R.xyzw_to_wxyz(ref.as_quat())), atol=1e-12)


def test_heading():
    yaw = rng.uniform(-np.pi, np.pi, 50)
    tilt = Rotation.from_euler("ZYX", np.stack([yaw, rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.3, 0.3, 50)], 1))
    q = R.xyzw_to_wxyz(tilt.as_quat())
    np.testing.assert_allclose(R.heading_angle(q), yaw, atol=1e-12)
    local = R.quat_mul(R.heading_inverse_quat(q), q)
    np.testing.assert_allclose(R.heading_angle(local), 0.0, atol=1e-12)


def test_velocities():
    fps = 30.0
    t = np.arange(10) / fps
    w = np.array([0.0, 0.0, 2.0])  # rad/s about z
    q = R.axis_angle_to_quat(t[:, None] * w)
    np.testing.assert_allclose(R.angular_velocity(q, fps), np.broadcast_to(w, (10, 3)), atol=1e-9)
    p = t[:, None] * np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(R.linear_velocity(p, fps), np.broadcast_to([1.0, -2.0, 0.5], (10, 3)), atol=1e-9)


@pytest.mark.parametrize("fn", ["quat_to_matrix", "quat_to_axis_angle", "heading_angle", "tan_norm", "quat_normalize"])
def test_torch_matches_numpy_quat_input(fn):
    out_np = getattr(R, fn)(Q)
    out_t = getattr(R, fn)(torch.from_numpy(Q))
    assert isinstance(out_t, torch.Tensor)
    np.testing.assert_allclose(out_t.numpy(), out_np, atol=1e-12)


def test_torch_matrix_to_quat_and_mul():
    m = torch.from_numpy(SR.as_matrix())
    np.testing.assert_allclose(R.matrix_to_quat(m).numpy(), R.matrix_to_quat(SR.as_matrix()), atol=1e-12)
    qt = torch.from_numpy(Q).float()
    assert R.quat_mul(qt, qt).dtype == torch.float32
    aa = torch.from_numpy(SR.as_rotvec())
    np.testing.assert_allclose(R.axis_angle_to_quat(aa).numpy(), R.axis_angle_to_quat(SR.as_rotvec()), atol=1e-12)
    s = R.slerp(torch.from_numpy(Q[:5]), torch.from_numpy(Q[5:10]), torch.full((5,), 0.3, dtype=torch.float64))
    np.testing.assert_allclose(s.numpy(), R.slerp(Q[:5], Q[5:10], np.full(5, 0.3)), atol=1e-12)


def test_bad_shapes_named():
    with pytest.raises(ValueError, match="quat"):
        R.quat_to_matrix(np.zeros((3, 3)))


@pytest.mark.parametrize("shape", [(300, 52, 4), (1, 5000, 4), (2, 4096, 4)])
def test_compiled_angular_velocity_equals_numpy_path(shape):
    """Long numpy tracks take the numba kernel; it must equal the vectorised path (sign flips included)."""
    pytest.importorskip("numba")
    g = np.random.default_rng(5)
    aa = np.cumsum(g.normal(scale=0.05, size=shape[:-1] + (3,)), axis=0)
    q = R.axis_angle_to_quat(aa)
    q[::3] *= -1
    for dtype, tol in ((np.float64, 1e-9), (np.float32, 5e-5)):
        qd = q.astype(dtype)
        fast = R.angular_velocity(qd, 30.0)
        slow = R.angular_velocity(torch.from_numpy(qd), 30.0).numpy()  # torch input: vectorised path
        assert fast.dtype == dtype and fast.shape == shape[:-1] + (3,)
        np.testing.assert_allclose(fast, slow, atol=tol)


def test_compiled_quat_mul_equals_numpy_path():
    pytest.importorskip("numba")
    g = np.random.default_rng(6)
    a = R.quat_normalize(g.normal(size=(200, 51, 4)))
    b = R.quat_normalize(g.normal(size=(200, 51, 4)))
    for dtype in (np.float64, np.float32):
        fast = R.quat_mul(a.astype(dtype), b.astype(dtype))
        slow = R.quat_mul(torch.from_numpy(a.astype(dtype)), torch.from_numpy(b.astype(dtype))).numpy()
        assert fast.dtype == dtype
        np.testing.assert_allclose(fast, slow, atol=1e-6 if dtype == np.float32 else 1e-12)
    # non-contiguous views (the parent gather of a local-rotation computation) work too
    q = a.astype(np.float32)
    np.testing.assert_allclose(R.quat_mul(q[:, ::-1], q), R.quat_mul(torch.from_numpy(q[:, ::-1].copy()),
                                                                      torch.from_numpy(q)).numpy(), atol=1e-6)


def test_compiled_matrix_to_quat_gives_the_numpy_bits():
    """Stacks of >= 4096 values go through one compiled pass: byte for byte the numpy path (run on chunks below
    the threshold), for rotations near identity and near 180 deg about each axis (each candidate branch), float32,
    non-rotations and NaN rows; and scipy's quaternion up to sign."""
    pytest.importorskip("numba")
    g = np.random.default_rng(8)
    flips = np.stack([np.diag(d) for d in ([1.0, 1, 1], [1.0, -1, -1], [-1.0, 1, -1], [-1.0, -1, 1])])
    cases = [Rotation.random(3000, random_state=2).as_matrix(), R.axis_angle_to_matrix(g.normal(scale=1e-6,
             size=(3000, 3))), np.tile(flips, (800, 1, 1)) @ R.axis_angle_to_matrix(g.normal(scale=1e-3,
             size=(3200, 3))), g.normal(size=(3000, 3, 3))]  # fmt: skip
    cases += [cases[0].astype(np.float32), cases[2][:, None].repeat(2, axis=1)]
    nan = cases[2].copy()
    nan[::7, 1, 1] = np.nan
    cases.append(nan)
    for m in cases:
        flat = m.reshape(-1, 3, 3)
        ref = np.concatenate([R.matrix_to_quat(flat[i:i + 400]) for i in range(0, len(flat), 400)])
        got = R.matrix_to_quat(m)
        assert got.dtype == m.dtype and got.shape == m.shape[:-2] + (4,)
        assert got.reshape(-1, 4).tobytes() == ref.tobytes()
    q = R.matrix_to_quat(cases[0])
    ref = R.quat_standardize(R.xyzw_to_wxyz(Rotation.from_matrix(cases[0]).as_quat()))
    np.testing.assert_allclose(q, ref, atol=1e-12)
    assert np.all(q[:, 0] >= 0)


@pytest.mark.parametrize("name", ["axis_angle_to_quat", "quat_to_axis_angle", "quat_to_matrix", "axis_angle_to_matrix",
                                  "matrix_to_axis_angle"])
def test_compiled_exp_log_and_matrix_maps_give_the_numpy_bits(name):
    """float64 arrays of >= 4096 values take one compiled pass around numpy's sin/cos/atan2: byte for byte the numpy
    path (chunks below the threshold), zero, tiny (< 1e-7 rad) and NaN rotations and both quaternion signs included."""
    pytest.importorskip("numba")
    g = np.random.default_rng(9)
    aa = g.normal(size=(4000, 3)) * np.repeat([1e-9, 1e-4, 1.0, 10.0], 1000)[:, None]
    aa[::17] = 0.0
    aa[5, 1] = np.nan
    q = R.quat_normalize(g.normal(size=(4000, 4)))
    q[::3] *= -1.0
    q[::11, 1:] *= 1e-9
    x = {"axis_angle_to_quat": aa, "axis_angle_to_matrix": aa, "matrix_to_axis_angle": R.quat_to_matrix(q[:400])}
    x = x.get(name, q)
    if name == "matrix_to_axis_angle":
        x = np.tile(x, (10, 1, 1))
    fn = getattr(R, name)
    ref = np.concatenate([fn(x[i:i + 300]) for i in range(0, len(x), 300)])
    got = fn(x)
    assert got.shape == ref.shape and got.tobytes() == ref.tobytes()
    assert fn(x.reshape((10, -1) + x.shape[1:])).tobytes() == ref.tobytes()  # any leading shape


def test_compiled_unit_continuous_equals_numpy_path():
    """Normalise + hemisphere continuity in one compiled pass = ``_continuous(quat_normalize(q))``: scaled,
    sign-flipped tracks and a zero quaternion."""
    pytest.importorskip("numba")
    from interprior.reference.schema import _continuous, unit_continuous

    g = np.random.default_rng(7)
    q = R.axis_angle_to_quat(np.cumsum(g.normal(scale=0.2, size=(400, 52, 3)), axis=0))
    q *= g.uniform(0.5, 2.0, size=q.shape[:-1] + (1,))
    q[g.random(q.shape[:2]) < 0.3] *= -1
    q[7, 3] = 0.0
    for dtype, tol in ((np.float64, 1e-12), (np.float32, 1e-6)):
        qd = q.astype(dtype)
        fast, slow = unit_continuous(qd), _continuous(R.quat_normalize(qd))
        assert fast.dtype == dtype and fast.shape == q.shape
        np.testing.assert_allclose(fast, slow, atol=tol)
    out = unit_continuous(q)
    assert np.all(np.sum(out[1:] * out[:-1], axis=-1) >= -1e-12)  # one hemisphere frame to frame
    np.testing.assert_allclose(np.linalg.norm(out[8:], axis=-1), 1.0, atol=1e-12)


def test_compiled_axis_angle_to_euler_equals_scipy():
    """The fused exp map + XYZ Euler kernel against scipy (intrinsic XYZ), gimbal lock and zero rotation included."""
    pytest.importorskip("numba")
    from scipy.spatial.transform import Rotation

    from interprior.geometry._rotations_numba import axis_angle_to_euler_xyz

    g = np.random.default_rng(8)
    aa = g.normal(scale=1.0, size=(5000, 3))
    aa[0] = 0.0
    aa[1] = [0.0, np.pi / 2, 0.0]  # b = 90 deg exactly: gimbal lock
    eul = axis_angle_to_euler_xyz(aa)
    np.testing.assert_allclose(Rotation.from_euler("XYZ", eul).as_matrix(), Rotation.from_rotvec(aa).as_matrix(),
                               atol=1e-9)
    np.testing.assert_allclose(eul[2:], Rotation.from_rotvec(aa[2:]).as_euler("XYZ"), atol=1e-7)
    assert np.all(eul[0] == 0.0) and eul[1, 2] == 0.0
