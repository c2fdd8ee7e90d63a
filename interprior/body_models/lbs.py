"""Full-vertex path: linear blend skinning equal to smplx's ``lbs``, batched over frames.

Two implementations (same maths as ``smplx.lbs.lbs``; tests check both against smplx):

* ``lbs_cpu`` — rigid transforms from our FK kernel, pose correctives as one GEMM per chunk of frames, then a numba
  kernel that skins **block-sparsely** and adds the correctives and the translation in the same pass (fallback
  without numba: scipy CSR product + einsum). Vertices are taken in blocks of 32; per block only the union of the
  joints that skin it (~2 on SMPL-X) is blended, SIMD across the block's vertices (smplx's dense ``W @ A`` costs
  V·J·16 multiply-adds per frame). ~33 µs per SMPL-X frame on one core (the previous per-vertex scalar kernel:
  ~100 µs; a frames-innermost layout vectorised too, but transposing its output back to (T, V, 3) cost as much).
* ``lbs_torch`` — torch, dense like smplx (``batch_rigid_transform``), for CUDA devices.

Pose-corrective precision (``corrective_precision``). Measured on one core of this project's 2-core AMD EPYC
(Zen 4: avx512_bf16, no AMX); SMPL-X full pose is a 486 × 31,425 GEMM per frame (30.5 MFLOP):

* ``"fp32"`` — exact float32 (numpy sgemm, ~300 µs per frame, ~100 GFLOP/s; torch's fp32 matmul, MKL on this
  CPU, was 1.5x slower). With it full-pose SMPL-X cannot reach 5k frames/s on one core.
* ``"bf16"`` — posedirs and pose features rounded to bfloat16, products accumulated in float32 by oneDNN
  (``torch.mm`` on bfloat16 tensors: ``vdpbf16ps``/AMX), the result rounded to bfloat16 on output (torch's CPU
  matmul has no float32-output variant for bfloat16 inputs; MKL's ``cblas_gemm_bf16bf16f32`` has one but ran
  3.5x slower than oneDNN here), widened and added to the float32 rest shape in the skinning kernel. ~150 µs per
  frame (~205 GFLOP/s, the core's bf16 peak; padding K or N does not help). Error: bfloat16 keeps 8 significant
  bits (unit roundoff 2^-8), inputs and output are rounded once each, so per coordinate
  |Δc| <= ~2^-7·Σ_k|f_k·P_k| + 2^-8·|c| (``tests/test_body_models_lbs.py`` checks this bound per vertex against
  smplx in float64); the blend of rotations does not amplify it. Measured: ~0.4 % of the largest corrective
  offset — 40 µm max on the synthetic SMPL-X (correctives up to 1 cm, every joint at 0.4 rad std), and with
  posedirs scaled to 3 cm correctives (bent knees/elbows of the real models) 0.12 mm max, 99.9 % of vertices
  < 0.06 mm. The rigid part of LBS stays float32. Use ``"fp32"`` where 0.1 mm matters.
  On an AMX CPU (Intel Xeon VM, 2026-12-13) oneDNN runs the same ``torch.mm`` on the AMX tiles: ~26-33 µs per
  frame, so full-pose SMPL-X vertices reach 9.4-10.9k frames/s on one core (docs/body_models.md).
* ``"auto"`` (default) — ``"bf16"`` where the CPU reports native bfloat16 dot products (avx512_bf16 or AMX), else
  ``"fp32"`` (not measured on such CPUs: there oneDNN has no native bf16 kernel to gain from). The torch (CUDA)
  path is always float32.

Dropping identity joints from the GEMM (``SkinningCache.active``) is exact and applies to both precisions.

Inputs: ``pose`` (T, J, 3) axis-angle rad (hand mean already added); ``trans`` (T, 3) m; ``v_shaped`` (V, 3) and
``rest`` (J, 3) m for the subject's betas, model canonical frame. Outputs vertices (T, V, 3) and joints (T, J, 3),
float32 metres, in the parameters' frame.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from interprior.body_models.kinematics import forward_kinematics
from interprior.geometry.rotations import axis_angle_to_matrix, quat_to_matrix

PRECISIONS = ("auto", "fp32", "bf16")

try:  # the fused kernel needs numba; without it lbs_cpu uses scipy + einsum
    import numba
except ImportError:  # pragma: no cover - exercised by monkeypatching _skin_kernel
    numba = None


@lru_cache(maxsize=1)
def native_bf16() -> bool:
    """True when this CPU has native bfloat16 dot products (avx512_bf16 or AMX) usable by torch/oneDNN."""
    try:
        import torch

        return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
    except Exception:  # noqa: BLE001 - no torch, or a torch without these probes
        return False


def resolve_precision(precision: str) -> str:
    """``"auto"`` -> ``"bf16"`` on CPUs with native bfloat16, else ``"fp32"``; validates the name."""
    if precision not in PRECISIONS:
        raise ValueError(f"corrective_precision must be one of {PRECISIONS}, got {precision!r}")
    if precision == "auto":
        return "bf16" if native_bf16() else "fp32"
    return precision


BLOCK = 32  # vertices per skinning block; kernel µs/frame on SMPL-X: 8: 47, 16: 37, 32: 33, 48: 34, 64: 36


class SkinningCache:
    """Per-model constant operands: posedirs (float32, and block-planar float32/bfloat16 copies for the CPU
    kernel), CSR weights, per-block joint lists, torch copies per device.

    Block-planar layout: vertices in blocks of ``BLOCK`` (32); block ``b`` holds the x of its vertices, then the y,
    then the z (96 values; the last block zero-padded). The corrective GEMM writes its output in this layout (its
    columns are permuted once here), so the kernel loads contiguous vectors per coordinate.
    """

    def __init__(self, posedirs: np.ndarray, weights: np.ndarray):
        import scipy.sparse

        self.posedirs32 = np.ascontiguousarray(posedirs, dtype=np.float32)  # (P, 3V), smplx layout
        self.weights = np.asarray(weights, dtype=np.float64)
        self.weights_csr = scipy.sparse.csr_matrix(self.weights.astype(np.float32))  # (V, J)
        self.torch: dict = {}
        V = self.weights.shape[0]
        self.n_blocks = -(-V // BLOCK)
        pos = np.arange(self.n_blocks * 3 * BLOCK)
        v = (pos // (3 * BLOCK)) * BLOCK + pos % BLOCK
        self.planar_cols = np.where(v < V, 3 * v + (pos // BLOCK) % 3, -1)  # planar position -> smplx column
        self.planar_pos = np.argsort(np.where(self.planar_cols < 0, np.iinfo(np.int64).max, self.planar_cols),
                                     kind="stable")[:3 * V]  # smplx column -> planar position
        self._bases: dict[str, object] = {}
        self._active: dict[str, tuple[bytes, object]] = {}
        # per block: the union of the joints that skin its vertices, with dense (BLOCK,) weight rows (0 = unused)
        Wp = np.zeros((self.n_blocks * BLOCK, self.weights.shape[1]), np.float32)
        Wp[:V] = self.weights
        Wb = Wp.reshape(self.n_blocks, BLOCK, -1)
        used = np.any(Wb != 0, axis=1)  # (n_blocks, J)
        self.block_ptr = np.concatenate([[0], np.cumsum(used.sum(1))]).astype(np.int64)
        blk, joint = np.nonzero(used)
        self.block_joints = joint.astype(np.int64)
        self.block_weights = np.ascontiguousarray(Wb[blk, :, joint]).reshape(-1)  # (n_pairs * BLOCK,)

    def planar(self, x: np.ndarray) -> np.ndarray:
        """(..., 3V) smplx-interleaved -> (..., n_blocks·3·BLOCK) block-planar (zero padding)."""
        out = np.zeros(x.shape[:-1] + (self.planar_cols.size,), x.dtype)
        valid = self.planar_cols >= 0
        out[..., valid] = x[..., self.planar_cols[valid]]
        return out

    def basis(self, precision: str):
        """The full corrective basis (P, n_blocks·3·BLOCK) block-planar: numpy float32 or torch bfloat16."""
        if precision not in self._bases:
            b = self.planar(self.posedirs32)
            if precision == "bf16":
                import torch

                b = torch.from_numpy(b).to(torch.bfloat16)
            self._bases[precision] = b
        return self._bases[precision]

    def active(self, feat: np.ndarray, n_joints: int, precision: str = "fp32") -> tuple[np.ndarray, object]:
        """Drop the pose-feature columns of joints at identity in the whole chunk (exact: their feature is 0).

        Datasets with zero hands/jaw/eyes (OMOMO, most SMPL-X body-only fits) then multiply 189 instead of 486
        columns. The gathered basis is cached per precision for the last mask seen.
        """
        used = np.any(feat.reshape(feat.shape[0], n_joints, 9) != 0, axis=(0, 2))
        full = self.basis(precision)
        if used.all():
            return feat, full
        cols = np.repeat(used, 9)
        key = used.tobytes()
        hit = self._active.get(precision)
        if hit is None or hit[0] != key:
            sub = np.ascontiguousarray(full[cols]) if precision == "fp32" else full[np.nonzero(cols)[0]].contiguous()
            hit = self._active[precision] = (key, sub)
        return np.ascontiguousarray(feat[:, cols]), hit[1]


def corrective_offsets(cache: SkinningCache, feat: np.ndarray, n_joints: int, precision: str) -> np.ndarray:
    """Pose-blend-shape offsets ``feat (n, 9·n_joints) @ posedirs`` -> (n, 3·BLOCK·n_blocks) block-planar, m.

    ``"fp32"``: float32. ``"bf16"``: the raw bfloat16 bits as uint16 (the skinning kernel widens them;
    :func:`bf16_to_f32` for other uses). ``feat`` is ``R_j - I`` of the non-root joints, row-major, float32.
    """
    feat, basis = cache.active(feat, n_joints, precision)
    return _corrective_gemm(feat, basis, precision)


def _corrective_gemm(feat, basis, precision: str) -> np.ndarray:
    if precision == "fp32":
        return feat @ basis  # numpy sgemm: 1.5x torch's (MKL) fp32 matmul on this CPU
    import torch

    out = torch.mm(torch.from_numpy(feat).to(torch.bfloat16), basis)  # oneDNN bf16, fp32 accumulation
    return out.view(torch.int16).numpy().view(np.uint16)


def bf16_to_f32(bits: np.ndarray) -> np.ndarray:
    """bfloat16 bit patterns (uint16) -> float32 (exact widening: the upper half of the float32 word)."""
    return (bits.astype(np.uint32) << 16).view(np.float32)


if numba is not None:
    @numba.njit(cache=True, fastmath=True, nogil=True)
    def _skin_blocks(A, vsb, corr32, corr16, mode, bptr, bjoints, bw, trans, out3, nbw):  # pragma: no cover
        """Sparse LBS with the correctives added: out[t, v] = sum_k w_vk (R_k (vs_v + c_tv) + t_k) + trans[t].

        Per frame and block of BLOCK vertices: the blended (3, 4) transform of each vertex, SIMD across the block,
        over the union of the block's joints (A entries broadcast, no gathers; ~2 joints per block on SMPL-X);
        then the vertex transform. ``A`` (n, J, 12) float32 rows of the rest->posed transforms; ``vsb``
        block-planar shaped rest vertices; correctives per ``mode``: 0 none, 1 ``corr32`` (n, n_blocks·3·BLOCK)
        float32, 2 ``corr16`` the same as bfloat16 bits; blocks: ``bptr`` (n_blocks+1,), ``bjoints``, ``bw``
        (flat, BLOCK weights per (block, joint)); ``trans`` (n, 3); ``out3`` (n, V, 3) float32. ``nbw`` must equal
        ``BLOCK``: passed at run time because LLVM's loop vectoriser handles these loops, while with a constant
        trip count they are unrolled first and then left scalar (measured: 2.5x slower).
        """
        n = A.shape[0]
        V = out3.shape[1]
        nblk = bptr.shape[0] - 1
        out = out3.reshape(n, 3 * V)
        M = np.empty(12 * BLOCK, np.float32)
        xb = np.empty(3 * BLOCK, np.uint32)
        X = xb.view(np.float32)
        for t in range(n):
            At = A[t]  # row views once per frame, not per block
            ot = out[t]
            ct = corr16[t if mode == 2 else 0]
            c32 = corr32[t if mode == 1 else 0]
            tx = trans[t, 0]
            ty = trans[t, 1]
            tz = trans[t, 2]
            for blk in range(nblk):  # (a range(b0, b1) here measured 2.5x slower: keep whole-model calls)
                q0 = bptr[blk]
                for q in range(q0, bptr[blk + 1]):
                    j = bjoints[q]
                    a0 = At[j, 0]
                    a1 = At[j, 1]
                    a2 = At[j, 2]
                    a3 = At[j, 3]
                    a4 = At[j, 4]
                    a5 = At[j, 5]
                    a6 = At[j, 6]
                    a7 = At[j, 7]
                    a8 = At[j, 8]
                    a9 = At[j, 9]
                    a10 = At[j, 10]
                    a11 = At[j, 11]
                    wo = q * BLOCK
                    if q == q0:  # the first joint initialises the blend (saves zeroing M: ~10 %)
                        for i in range(nbw):
                            w = bw[wo + i]
                            M[i] = w * a0
                            M[BLOCK + i] = w * a1
                            M[2 * BLOCK + i] = w * a2
                            M[3 * BLOCK + i] = w * a3
                            M[4 * BLOCK + i] = w * a4
                            M[5 * BLOCK + i] = w * a5
                            M[6 * BLOCK + i] = w * a6
                            M[7 * BLOCK + i] = w * a7
                            M[8 * BLOCK + i] = w * a8
                            M[9 * BLOCK + i] = w * a9
                            M[10 * BLOCK + i] = w * a10
                            M[11 * BLOCK + i] = w * a11
                        continue
                    for i in range(nbw):
                        w = bw[wo + i]
                        M[i] += w * a0
                        M[BLOCK + i] += w * a1
                        M[2 * BLOCK + i] += w * a2
                        M[3 * BLOCK + i] += w * a3
                        M[4 * BLOCK + i] += w * a4
                        M[5 * BLOCK + i] += w * a5
                        M[6 * BLOCK + i] += w * a6
                        M[7 * BLOCK + i] += w * a7
                        M[8 * BLOCK + i] += w * a8
                        M[9 * BLOCK + i] += w * a9
                        M[10 * BLOCK + i] += w * a10
                        M[11 * BLOCK + i] += w * a11
                base = blk * 3 * BLOCK
                if mode == 2:
                    for i in range(3 * nbw):
                        xb[i] = np.uint32(ct[base + i]) << 16
                    for i in range(3 * nbw):
                        X[i] += vsb[base + i]
                elif mode == 1:
                    for i in range(3 * nbw):
                        X[i] = vsb[base + i] + c32[base + i]
                else:
                    for i in range(3 * nbw):
                        X[i] = vsb[base + i]
                o3 = 3 * blk * BLOCK
                for i in range(min(nbw, V - blk * BLOCK)):  # straight into the interleaved (V, 3) output row
                    px = X[i]
                    py = X[BLOCK + i]
                    pz = X[2 * BLOCK + i]
                    ot[o3 + 3 * i] = M[i] * px + M[BLOCK + i] * py + M[2 * BLOCK + i] * pz + M[3 * BLOCK + i] + tx
                    ot[o3 + 3 * i + 1] = (M[4 * BLOCK + i] * px + M[5 * BLOCK + i] * py + M[6 * BLOCK + i] * pz
                                          + M[7 * BLOCK + i] + ty)
                    ot[o3 + 3 * i + 2] = (M[8 * BLOCK + i] * px + M[9 * BLOCK + i] * py + M[10 * BLOCK + i] * pz
                                          + M[11 * BLOCK + i] + tz)


def _skin_kernel():
    return None if numba is None else _skin_blocks


def lbs_cpu(cache: SkinningCache, pose, trans, v_shaped, rest, parents, *, pose_correctives=True, chunk=512,
            corrective_precision="auto", out: np.ndarray | None = None):
    """CPU LBS (see module docstring): vertices (T, V, 3), joints (T, J, 3), float32 m.

    ``chunk`` frames per GEMM (512: ~3 % faster than 256 on SMPL-X, 32 MB of bf16 correctives per chunk).
    ``out``: an optional C-contiguous float32 (T, V, 3) array to write the vertices into (returned). Reusing one
    across calls saves the first-touch page faults of a fresh array: 17 µs per SMPL-X frame with transparent huge
    pages, 55 µs without, and up to ~200 µs when the kernel has to compact memory for them (measured here).
    """
    precision = resolve_precision(corrective_precision)
    pose = np.asarray(pose, dtype=np.float64)
    T, J, _ = pose.shape
    V = v_shaped.shape[0]
    tr = np.zeros((T, 3)) if trans is None else np.asarray(trans, dtype=np.float64)
    verts = _check_out(out, (T, V, 3))
    joints_out = np.empty((T, J, 3), dtype=np.float32)
    vs32 = np.ascontiguousarray(v_shaped, dtype=np.float32)
    vsb = cache.planar(vs32.reshape(-1))
    rest64 = np.asarray(rest, dtype=np.float64)
    rest32 = rest64.astype(np.float32)
    eye = np.eye(3, dtype=np.float32)
    kernel = _skin_kernel()
    empty32, empty16 = np.zeros((1, 1), np.float32), np.zeros((1, 1), np.uint16)
    for s in range(0, T, chunk):
        p = pose[s:s + chunk]
        n = p.shape[0]
        joints, gq = forward_kinematics(p, rest64, parents, None, dtype=np.float64)
        A = np.empty((n, J, 3, 4), np.float32)  # x -> R x + t (rest frame -> posed), R the global rotation
        Rg = A[..., :3]
        Rg[...] = quat_to_matrix(gq.astype(np.float32))
        A[..., 3] = joints - (Rg[..., 0] * rest32[:, 0, None] + Rg[..., 1] * rest32[:, 1, None]
                              + Rg[..., 2] * rest32[:, 2, None])  # t = J - R J_rest (3x faster than einsum)
        feat = basis = None
        if pose_correctives:
            # bf16: float32 Rodrigues (its 1e-7 error is far below the bf16 rounding; 1.5x faster than float64)
            aa = p[:, 1:] if precision == "fp32" else p[:, 1:].astype(np.float32)
            feat = np.ascontiguousarray((axis_angle_to_matrix(aa).astype(np.float32) - eye).reshape(n, -1))
            feat, basis = cache.active(feat, J - 1, precision)
        off = np.ascontiguousarray(tr[s:s + n], dtype=np.float32)
        corr = None if feat is None else _corrective_gemm(feat, basis, precision)
        if kernel is not None:  # fused block-sparse skinning + corrective add (numba)
            mode = 0 if corr is None else (1 if precision == "fp32" else 2)
            kernel(A.reshape(n, J, 12), vsb, corr if mode == 1 else empty32,
                   corr if mode == 2 else empty16, mode, cache.block_ptr, cache.block_joints, cache.block_weights,
                   off, verts[s:s + n], BLOCK)
        else:  # scipy CSR product + per-vertex transform
            if corr is None:
                vp = np.broadcast_to(vs32, (n, V, 3))
            else:
                c = corr if corr.dtype == np.float32 else bf16_to_f32(corr)
                vp = vs32[None] + c[:, cache.planar_pos].reshape(n, V, 3)
            A12 = np.ascontiguousarray(A.transpose(1, 0, 2, 3).reshape(J, n * 12))
            Tv = (cache.weights_csr @ A12).reshape(V, n, 3, 4)
            out = np.einsum("vnij,vnj->vni", Tv[..., :3], vp.transpose(1, 0, 2)) + Tv[..., 3]
            verts[s:s + n] = out.transpose(1, 0, 2) + off[:, None]
        joints_out[s:s + n] = joints + off[:, None]
    return verts, joints_out


def _check_out(out, shape) -> np.ndarray:
    if out is None:
        return np.empty(shape, dtype=np.float32)
    if out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous or not out.flags.writeable:
        raise ValueError(f"out must be a writeable C-contiguous float32 array of shape {shape}, got "
                         f"{out.dtype} {out.shape}")
    return out


def lbs_torch(cache: SkinningCache, pose, trans, v_shaped, rest, parents, *, pose_correctives=True, chunk=256,
              device="cpu", out: np.ndarray | None = None):
    import torch
    from smplx.lbs import batch_rigid_transform, batch_rodrigues

    if device not in cache.torch:
        f = dict(dtype=torch.float32, device=device)
        cache.torch[device] = (torch.as_tensor(cache.posedirs32, **f), torch.as_tensor(cache.weights, **f))
    posedirs, weights = cache.torch[device]
    pose = np.asarray(pose, dtype=np.float64)
    T, J, _ = pose.shape
    tr = np.zeros((T, 3)) if trans is None else np.asarray(trans, dtype=np.float64)
    vs = torch.as_tensor(v_shaped, dtype=torch.float32, device=device)
    Jt = torch.as_tensor(rest, dtype=torch.float32, device=device)
    par = torch.as_tensor(np.asarray(parents), device=device)
    eye = torch.eye(3, device=device)
    verts = _check_out(out, (T, vs.shape[0], 3))
    joints = np.empty((T, J, 3), dtype=np.float32)
    with torch.no_grad():
        for s in range(0, T, chunk):
            p = torch.as_tensor(pose[s:s + chunk], dtype=torch.float32, device=device)
            n = p.shape[0]
            rot = batch_rodrigues(p.reshape(-1, 3)).reshape(n, -1, 3, 3)
            vp = vs.expand(n, -1, -1)
            if pose_correctives:
                vp = vp + ((rot[:, 1:] - eye).reshape(n, -1) @ posedirs).reshape(n, -1, 3)
            jt, A = batch_rigid_transform(rot, Jt.expand(n, -1, -1), par, dtype=torch.float32)
            Tm = (weights @ A.reshape(n, J, 16)).reshape(n, -1, 4, 4)
            v = torch.einsum("nvij,nvj->nvi", Tm[..., :3, :3], vp) + Tm[..., :3, 3]
            off = torch.as_tensor(tr[s:s + n], dtype=torch.float32, device=device)[:, None]
            verts[s:s + n] = (v + off).cpu().numpy()
            joints[s:s + n] = (jt + off).cpu().numpy()
    return verts, joints
