"""Full-vertex path: linear blend skinning equal to smplx's ``lbs`` (float32), batched over frames.

Two implementations (same maths as ``smplx.lbs.lbs``; tests check both against smplx to 1e-5 m):

* ``lbs_cpu`` — numpy: rigid transforms from our FK kernel, pose correctives as one float32 GEMM, skinning as
  **sparse** (SMPL-family weights have a handful of non-zeros per vertex: smplx's dense ``W @ A`` costs V·J·16
  multiply-adds per frame, the sparse form V·nnz·12), fused with the vertex transform in a numba kernel
  (fallback without numba: scipy CSR product + einsum).
* ``lbs_torch`` — torch, dense like smplx (``batch_rigid_transform``), for CUDA devices.

Inputs: ``pose`` (T, J, 3) axis-angle rad (hand mean already added); ``trans`` (T, 3) m; ``v_shaped`` (V, 3) and
``rest`` (J, 3) m for the subject's betas, model canonical frame. Outputs vertices (T, V, 3) and joints (T, J, 3),
float32 metres, in the parameters' frame.
"""

from __future__ import annotations

import numpy as np

from interprior.body_models.kinematics import forward_kinematics
from interprior.geometry.rotations import axis_angle_to_matrix, quat_to_matrix


class SkinningCache:
    """Per-model constant operands (float32 posedirs, CSR weights, torch copies per device)."""

    def __init__(self, posedirs: np.ndarray, weights: np.ndarray):
        import scipy.sparse

        self.posedirs32 = np.ascontiguousarray(posedirs, dtype=np.float32)  # (P, 3V)
        self.weights = np.asarray(weights, dtype=np.float64)
        self.weights_csr = scipy.sparse.csr_matrix(self.weights.astype(np.float32))  # (V, J)
        self.torch: dict = {}
        self._active: tuple[bytes, np.ndarray] | None = None

    def active(self, feat: np.ndarray, n_joints: int) -> tuple[np.ndarray, np.ndarray]:
        """Drop the pose-feature columns of joints at identity in the whole chunk (exact: their feature is 0).

        Datasets with zero hands/jaw/eyes (OMOMO, most SMPL-X body-only fits) then multiply 189 instead of 486
        columns. The gathered basis is cached for the last mask seen.
        """
        used = np.any(feat.reshape(feat.shape[0], n_joints, 9) != 0, axis=(0, 2))
        if used.all():
            return feat, self.posedirs32
        cols = np.repeat(used, 9)
        key = used.tobytes()
        if self._active is None or self._active[0] != key:
            self._active = (key, np.ascontiguousarray(self.posedirs32[cols]))
        return np.ascontiguousarray(feat[:, cols]), self._active[1]


def _skin_kernel():
    try:
        from interprior.body_models._fk_numba import skin_kernel
    except ImportError:
        return None
    return skin_kernel


def lbs_cpu(cache: SkinningCache, pose, trans, v_shaped, rest, parents, *, pose_correctives=True, chunk=256):
    pose = np.asarray(pose, dtype=np.float64)
    T, J, _ = pose.shape
    V = v_shaped.shape[0]
    tr = np.zeros((T, 3)) if trans is None else np.asarray(trans, dtype=np.float64)
    verts = np.empty((T, V, 3), dtype=np.float32)
    joints_out = np.empty((T, J, 3), dtype=np.float32)
    vs32 = v_shaped.astype(np.float32)
    rest32 = np.asarray(rest, dtype=np.float64)
    eye = np.eye(3, dtype=np.float32)
    for s in range(0, T, chunk):
        p = pose[s:s + chunk]
        n = p.shape[0]
        joints, gq = forward_kinematics(p, rest32, parents, None, dtype=np.float64)
        Rg = quat_to_matrix(gq).astype(np.float32)  # (n, J, 3, 3) global rotations
        tA = joints.astype(np.float32) - np.einsum("njab,jb->nja", Rg, rest32.astype(np.float32))
        A = np.concatenate([Rg, tA[..., None]], axis=-1)  # (n, J, 3, 4): x -> R x + t (rest frame -> posed)
        if pose_correctives:
            feat = (axis_angle_to_matrix(p[:, 1:]).astype(np.float32) - eye).reshape(n, -1)
            feat, basis = cache.active(feat, J - 1)
            vp = vs32[None] + (feat @ basis).reshape(n, V, 3)  # numpy sgemm: 2x torch's here
        else:
            vp = np.broadcast_to(vs32, (n, V, 3))
        off = tr[s:s + n].astype(np.float32)
        kernel = _skin_kernel()
        if kernel is not None:  # fused sparse skinning (numba)
            W = cache.weights_csr
            out = np.empty((n, V, 3), dtype=np.float32)
            kernel(np.ascontiguousarray(A.reshape(n, J, 12)), vp, W.indptr, W.indices, W.data, off, out)
            verts[s:s + n] = out
        else:  # scipy CSR product + per-vertex transform
            A12 = np.ascontiguousarray(A.transpose(1, 0, 2, 3).reshape(J, n * 12))
            Tv = (cache.weights_csr @ A12).reshape(V, n, 3, 4)
            out = np.einsum("vnij,vnj->vni", Tv[..., :3], vp.transpose(1, 0, 2)) + Tv[..., 3]
            verts[s:s + n] = out.transpose(1, 0, 2) + off[:, None]
        joints_out[s:s + n] = joints + off[:, None]
    return verts, joints_out


def lbs_torch(cache: SkinningCache, pose, trans, v_shaped, rest, parents, *, pose_correctives=True, chunk=256,
              device="cpu"):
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
    verts = np.empty((T, vs.shape[0], 3), dtype=np.float32)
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
