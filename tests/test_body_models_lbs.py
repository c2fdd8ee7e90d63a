"""Full-vertex path, pose-corrective precision: the bfloat16 GEMM against smplx's LBS in float64.

The bf16 path rounds posedirs and pose features to bfloat16 (8-bit significand: unit roundoff u = 2^-8), accumulates in float32 and
rounds the corrective once more to bfloat16. Per vertex coordinate, with C = feat @ posedirs and
S = |feat| @ |posedirs| (float64, computed here from the inputs, not from the code under test):

    |c_bf16 - C| <= e·S + u·(|C| + e·S),   e = 2u + u² + K·2^-24 (products, then float32 accumulation of K terms)

and the vertex error is M·Δc with M = Σ_k w_k R_k, ||M||₂ <= 1 (non-negative weights summing to 1), so
||Δv|| <= ||Δc||. The float32 rigid part adds < 5e-6 m.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from interprior.body_models import BodyModel, lbs, write_synthetic_model
from interprior.geometry.rotations import axis_angle_to_matrix

torch = pytest.importorskip("torch")
smplx_lbs = pytest.importorskip("smplx.lbs")

U = 2.0 ** -8  # bfloat16 unit roundoff (round to nearest even)


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    root = tmp_path_factory.mktemp("bm_lbs")
    write_synthetic_model(root, "smplx", "neutral", "npz", num_shape_dirs=20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return BodyModel.load("smplx", "neutral", root, num_betas=10, flat_hand_mean=True)


def _scaled(bm: BodyModel, scale: float) -> BodyModel:
    return BodyModel("smplx", "neutral", arrays=dataclasses.replace(bm.arrays, posedirs=bm.arrays.posedirs * scale),
                     source=bm.source, flat_hand_mean=True)


def _reference(bm: BodyModel, pose, trans, betas):
    """smplx.lbs.lbs in float64: vertices (T, V, 3), and the corrective C and its magnitude sum S (T, 3V)."""
    a = bm.arrays
    T = pose.shape[0]

    def d(x):
        return torch.as_tensor(np.ascontiguousarray(x), dtype=torch.float64)

    with torch.no_grad():
        v, _ = smplx_lbs.lbs(d(np.broadcast_to(betas, (T, betas.size))), d(pose.reshape(T, -1)), d(a.v_template),
                             d(a.shapedirs), d(a.posedirs), d(a.J_regressor), torch.as_tensor(bm.parents),
                             d(a.weights))
    feat = (axis_angle_to_matrix(pose[:, 1:]) - np.eye(3)).reshape(T, -1)
    return v.numpy() + trans[:, None], feat @ a.posedirs, np.abs(feat) @ np.abs(a.posedirs)


def _bound(C, S, K):
    e = 2 * U + U * U + K * 2.0 ** -24
    per_coord = e * S + U * (np.abs(C) + e * S)
    T = C.shape[0]
    return np.linalg.norm(per_coord.reshape(T, -1, 3), axis=-1) + 5e-6


@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_bf16_correctives_within_the_rounding_bound_of_smplx(model, scale):
    """scale 1: the synthetic model (correctives up to ~1 cm); scale 3: cm-scale posedirs as in the real models."""
    bm = model if scale == 1.0 else _scaled(model, scale)
    w = bm.arrays.weights
    assert w.min() >= 0 and np.allclose(w.sum(1), 1.0)  # premise of ||M|| <= 1
    rng = np.random.default_rng(5)
    T = 48
    pose = rng.normal(0, 0.4, (T, 55, 3))  # every joint bent, hands included: all 486 features active
    trans = rng.normal(0, 1, (T, 3))
    betas = rng.normal(0, 1, 10)
    ref, C, S = _reference(bm, pose, trans, betas)
    exact, _ = bm.vertices(pose, trans, betas, corrective_precision="fp32")
    fast, joints = bm.vertices(pose, trans, betas, corrective_precision="bf16", chunk=20)
    assert np.abs(exact - ref).max() < 5e-6  # the float32 path is exact to float32 rounding
    err = np.linalg.norm(fast - ref, axis=-1)
    assert np.all(err <= _bound(C, S, bm.arrays.posedirs.shape[0]))
    assert err.max() > 1e-7  # the bf16 path really ran (it is not the fp32 one)
    corr = np.linalg.norm(C.reshape(T, -1, 3), axis=-1)
    assert err.max() < 0.006 * corr.max()  # < 0.6 % of the largest corrective offset (measured 0.4 %)
    if scale == 1.0:
        assert err.max() < 1e-4  # <= 0.1 mm on the synthetic model
    else:
        assert np.quantile(err, 0.999) < 1e-4  # 3 cm correctives: the tail can pass 0.1 mm (docs/body_models.md)
    np.testing.assert_allclose(joints, bm.forward(pose, trans, betas)[0], atol=1e-5)


def test_bf16_with_identity_joints_and_no_correctives(model):
    """Zero hands/face drop their features from the GEMM on the bf16 path too; correctives off is unaffected."""
    rng = np.random.default_rng(6)
    T = 16
    pose = rng.normal(0, 0.4, (T, 55, 3))
    pose[:, 22:] = 0.0
    trans = rng.normal(0, 1, (T, 3))
    ref, C, S = _reference(model, pose, trans, np.zeros(10))
    fast, _ = model.vertices(pose, trans, corrective_precision="bf16")
    assert model._skin._active["bf16"][1].shape[0] == 21 * 9
    err = np.linalg.norm(fast - ref, axis=-1)
    assert np.all(err <= _bound(C, S, 21 * 9))
    off, _ = model.vertices(pose, trans, pose_correctives=False, corrective_precision="bf16")
    off32, _ = model.vertices(pose, trans, pose_correctives=False, corrective_precision="fp32")
    np.testing.assert_array_equal(off, off32)


def test_precision_names():
    assert lbs.resolve_precision("fp32") == "fp32" and lbs.resolve_precision("bf16") == "bf16"
    assert lbs.resolve_precision("auto") == ("bf16" if lbs.native_bf16() else "fp32")
    with pytest.raises(ValueError, match="corrective_precision"):
        lbs.resolve_precision("fp16")
    bits = np.array([0x3F80, 0xC000, 0x0000], np.uint16)  # 1.0, -2.0, 0.0 in bfloat16
    np.testing.assert_array_equal(lbs.bf16_to_f32(bits), [1.0, -2.0, 0.0])


def test_block_layout_round_trip():
    """The block-planar column permutation and its inverse (V not a multiple of the block size)."""
    rng = np.random.default_rng(7)
    V, J = 2 * lbs.BLOCK + 5, 5  # the last of the 3 blocks is padded
    w = rng.uniform(size=(V, J)) * (rng.uniform(size=(V, J)) < 0.4)
    w[:, 0] += 1e-3
    w /= w.sum(1, keepdims=True)
    cache = lbs.SkinningCache(np.zeros((9, 3 * V)), w)
    x = rng.normal(size=(2, 3 * V))
    p = cache.planar(x)
    assert cache.n_blocks == 3 and p.shape == (2, 3 * 3 * lbs.BLOCK)
    np.testing.assert_array_equal(p[:, cache.planar_pos], x)
    # block 1 = [x of its BLOCK vertices, y ..., z ...]: the y of its 3rd vertex is vertex BLOCK + 2's y
    assert p[0, 3 * lbs.BLOCK + lbs.BLOCK + 2] == x[0, 3 * (lbs.BLOCK + 2) + 1]
    assert np.all(p[:, 2 * 3 * lbs.BLOCK + 5:2 * 3 * lbs.BLOCK + lbs.BLOCK] == 0)  # padding of block 2 (x)
    # per-block joint lists: exactly the joints with a non-zero weight in the block, weights in vertex order
    for b in range(cache.n_blocks):
        js = cache.block_joints[cache.block_ptr[b]:cache.block_ptr[b + 1]]
        rows = w[b * lbs.BLOCK:(b + 1) * lbs.BLOCK]
        np.testing.assert_array_equal(js, np.nonzero(rows.any(0))[0])
        for q, j in enumerate(js):
            wq = cache.block_weights[(cache.block_ptr[b] + q) * lbs.BLOCK:][:rows.shape[0]]
            np.testing.assert_allclose(wq, rows[:, j], rtol=1e-7)


def test_out_buffer_is_filled_and_validated(model):
    rng = np.random.default_rng(8)
    pose = rng.normal(0, 0.3, (5, 55, 3))
    ref, _ = model.vertices(pose, corrective_precision="fp32")
    buf = np.full((5, ref.shape[1], 3), np.nan, np.float32)
    got, _ = model.vertices(pose, corrective_precision="fp32", out=buf)
    assert got is buf
    np.testing.assert_array_equal(buf, ref)
    with pytest.raises(ValueError, match="out must be"):
        model.vertices(pose, out=np.empty((4, ref.shape[1], 3), np.float32))


def test_corrective_offsets_in_smplx_column_order(model):
    """The GEMM output, mapped back through ``planar_pos``, is feat @ posedirs in smplx's (3V,) column order."""
    rng = np.random.default_rng(9)
    pose = rng.normal(0, 0.5, (6, 54, 3))
    feat = (axis_angle_to_matrix(pose) - np.eye(3)).reshape(6, -1)
    P = model.arrays.posedirs
    C, S = feat @ P, np.abs(feat) @ np.abs(P)
    model.vertices(np.zeros((1, 55, 3)))  # builds the cache
    cache = model._skin
    c32 = lbs.corrective_offsets(cache, feat.astype(np.float32), 54, "fp32")[:, cache.planar_pos]
    np.testing.assert_allclose(c32, C, atol=1e-7)
    c16 = lbs.bf16_to_f32(lbs.corrective_offsets(cache, feat.astype(np.float32), 54, "bf16"))[:, cache.planar_pos]
    e = 2 * U + U * U + 486 * 2.0 ** -24
    assert np.all(np.abs(c16 - C) <= e * S + U * (np.abs(C) + e * S) + 1e-12)
