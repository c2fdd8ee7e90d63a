"""Batched rigid forward kinematics over a kinematic tree (the joints-only body-model path).

Kernel used by :class:`interprior.body_models.BodyModel`: rest joints are computed once per sequence (from betas, or
the β = 0 table), then every frame is posed by pure rigid FK, exactly what SMPL/SMPL-H/SMPL-X do to their joints
(posed joints do not depend on blend shapes, only on the rest joints ``J(β)``).

Backends (measured with ``benchmarks/bench_body_models.py``, 52 joints, one core): the default is a numba kernel
(``_fk_numba.fk_kernel``: one fused pass per frame, series sin/cos) at ~1M frames/s; the numpy fallback (used
when numba is missing or ``INTERPRIOR_NO_NUMBA=1``) keeps quaternions component-major and walks the tree level by
level (all joints of one depth in one vectorised step, ~12 steps for 52 joints) at ~0.1M frames/s — numpy's
one-pass-per-operation style cannot fuse the ~60 operations per joint. Both agree to 1e-12 m.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=32)
def _levels(parents: tuple[int, ...]) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Group joints by depth: ((children_idx, parent_idx), ...) for depth 1, 2, ..."""
    depth = np.zeros(len(parents), dtype=np.int64)
    for j, p in enumerate(parents):
        if p >= 0:
            if p >= j:
                raise ValueError(f"parents must precede children (joint {j} has parent {p})")
            depth[j] = depth[p] + 1
    out = []
    for d in range(1, int(depth.max()) + 1 if len(parents) else 1):
        idx = np.nonzero(depth == d)[0]
        out.append((idx, np.asarray(parents, dtype=np.int64)[idx]))
    return tuple(out)


def _aa_to_quat_planes(aa: np.ndarray, dtype) -> tuple[np.ndarray, ...]:
    """Axis-angle (T, J, 3) -> four (T, J) planes w, x, y, z (exact at zero)."""
    ax = np.ascontiguousarray(np.moveaxis(np.asarray(aa, dtype=dtype), -1, 0))  # (3, T, J)
    ang = np.sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2])
    half = 0.5 * ang
    w = np.cos(half)
    # sin(half)/ang, with the limit 0.5 near zero (1 - ang²/48 is exact to float64 rounding below 1e-4)
    small = ang < 1e-4
    safe = np.where(small, 1.0, ang)
    k = np.where(small, 0.5 - ang * ang / 48.0, np.sin(half) / safe)
    return w, ax[0] * k, ax[1] * k, ax[2] * k


def forward_kinematics(
    local_aa: np.ndarray,
    rest_joints: np.ndarray,
    parents,
    trans: np.ndarray | None = None,
    *,
    dtype=np.float64,
    backend: str = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """Rigid FK of an SMPL-style tree.

    Args:
        local_aa: (T, J, 3) axis-angle (radians) of each joint's rotation relative to its parent, in the model's
            own frame (row 0 = global orient).
        rest_joints: (J, 3) rest-pose joint positions (metres, model frame, e.g. SMPL canonical y-up); (T, J, 3)
            per-frame rest skeletons are accepted by the numpy backend.
        parents: (J,) parent indices, -1 for the root, parents before children.
        trans: (T, 3) translation (metres) added to every joint (smplx ``transl``: root = J0 + trans), or None.
        dtype: compute dtype (np.float32 or np.float64).
        backend: "numba" (compiled kernel, the fast path), "numpy" (level-by-level vectorised fallback) or
            "auto" (numba when importable and ``INTERPRIOR_NO_NUMBA`` is unset).

    Returns:
        joints (T, J, 3) metres and global joint rotations (T, J, 4) wxyz (joint frame -> model/world frame),
        both in the frame of the parameters.
    """
    if backend == "auto":
        per_frame_rest = np.ndim(rest_joints) == 3
        backend = "numba" if _numba_kernel() is not None and not per_frame_rest else "numpy"
    if backend == "numba":
        return _fk_numba(local_aa, rest_joints, parents, trans, dtype)
    if backend != "numpy":
        raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
    return _fk_numpy(local_aa, rest_joints, parents, trans, dtype)


def _check(local_aa, rest_joints, parents, trans, dtype):
    local_aa = np.asarray(local_aa)
    if local_aa.ndim != 3 or local_aa.shape[-1] != 3:
        raise ValueError(f"local_aa must be (T, J, 3), got {local_aa.shape}")
    T, J, _ = local_aa.shape
    par = np.asarray(parents, dtype=np.int64).reshape(-1)
    if len(par) != J:
        raise ValueError(f"parents has {len(par)} entries for {J} joints")
    _levels(tuple(par.tolist()))  # validates the ordering
    rest = np.asarray(rest_joints, dtype=dtype)
    if rest.shape != (J, 3):
        raise ValueError(f"rest_joints must be (J, 3) with J={J}, got {rest.shape}")
    if trans is None:
        trans = np.zeros((T, 3), dtype=dtype)
    trans = np.ascontiguousarray(trans, dtype=dtype)
    if trans.shape != (T, 3):
        raise ValueError(f"trans must be (T, 3) = ({T}, 3), got {trans.shape}")
    off = rest.copy()
    off[1:] = rest[1:] - rest[par[1:]]
    return np.ascontiguousarray(local_aa, dtype=dtype), off, par, trans


def _numba_kernel():
    """The compiled kernel, or None when numba is unavailable or disabled (``INTERPRIOR_NO_NUMBA=1``)."""
    from interprior._numba import optional_module

    mod = optional_module("interprior.body_models._fk_numba")
    return None if mod is None else mod.fk_kernel


def _fk_numba(local_aa, rest_joints, parents, trans, dtype):
    kernel = _numba_kernel()
    if kernel is None:
        raise RuntimeError("numba backend requested but numba is not available")
    a, off, par, tr = _check(local_aa, rest_joints, parents, trans, dtype)
    T, J, _ = a.shape
    joints = np.empty((T, J, 3), dtype=dtype)
    quats = np.empty((T, J, 4), dtype=dtype)
    kernel(a, np.ascontiguousarray(off), par, tr, joints, quats)
    return joints, quats


def _fk_numpy(local_aa, rest_joints, parents, trans, dtype):
    local_aa = np.asarray(local_aa)
    if local_aa.ndim != 3 or local_aa.shape[-1] != 3:
        raise ValueError(f"local_aa must be (T, J, 3), got {local_aa.shape}")
    T, J, _ = local_aa.shape
    par = tuple(int(p) for p in np.asarray(parents).tolist())
    if len(par) != J:
        raise ValueError(f"parents has {len(par)} entries for {J} joints")
    rest = np.asarray(rest_joints, dtype=dtype)
    if rest.shape[-2:] != (J, 3):
        raise ValueError(f"rest_joints must be (J, 3) or (T, J, 3) with J={J}, got {rest.shape}")
    par_arr = np.asarray(par)
    off = rest.copy()
    off[..., 1:, :] = rest[..., 1:, :] - rest[..., par_arr[1:], :]  # parent-relative offsets
    off = np.moveaxis(off, -1, 0)  # (3, [T,] J)

    lw, lx, ly, lz = _aa_to_quat_planes(local_aa, dtype)
    gw, gx, gy, gz = (np.empty((T, J), dtype=dtype) for _ in range(4))
    px, py, pz = (np.empty((T, J), dtype=dtype) for _ in range(3))
    gw[:, 0], gx[:, 0], gy[:, 0], gz[:, 0] = lw[:, 0], lx[:, 0], ly[:, 0], lz[:, 0]
    px[:, 0], py[:, 0], pz[:, 0] = off[0][..., 0], off[1][..., 0], off[2][..., 0]

    for idx, pidx in _levels(par):
        aw, ax, ay, az = gw[:, pidx], gx[:, pidx], gy[:, pidx], gz[:, pidx]
        bw, bx, by, bz = lw[:, idx], lx[:, idx], ly[:, idx], lz[:, idx]
        # child global rotation = parent global * local
        gw[:, idx] = aw * bw - ax * bx - ay * by - az * bz
        gx[:, idx] = aw * bx + ax * bw + ay * bz - az * by
        gy[:, idx] = aw * by - ax * bz + ay * bw + az * bx
        gz[:, idx] = aw * bz + ax * by - ay * bx + az * bw
        # child position = parent position + parent global rotation applied to the rest offset
        vx, vy, vz = off[0][..., idx], off[1][..., idx], off[2][..., idx]
        tx = 2.0 * (ay * vz - az * vy)
        ty = 2.0 * (az * vx - ax * vz)
        tz = 2.0 * (ax * vy - ay * vx)
        px[:, idx] = px[:, pidx] + vx + aw * tx + (ay * tz - az * ty)
        py[:, idx] = py[:, pidx] + vy + aw * ty + (az * tx - ax * tz)
        pz[:, idx] = pz[:, pidx] + vz + aw * tz + (ax * ty - ay * tx)

    joints = np.stack([px, py, pz], axis=-1)
    if trans is not None:
        trans = np.asarray(trans, dtype=dtype)
        if trans.shape != (T, 3):
            raise ValueError(f"trans must be (T, 3) = ({T}, 3), got {trans.shape}")
        joints += trans[:, None, :]
    return joints, np.stack([gw, gx, gy, gz], axis=-1)


def global_to_local_rotations(global_quat: np.ndarray, parents) -> np.ndarray:
    """Inverse of the rotation part of FK: global joint rotations (T, J, 4) wxyz -> local (T, J, 4) wxyz."""
    from interprior.geometry.rotations import quat_conjugate, quat_mul

    g = np.asarray(global_quat, dtype=np.float64)
    par = np.asarray(parents)
    loc = g.copy()
    loc[..., 1:, :] = quat_mul(quat_conjugate(g[..., par[1:], :]), g[..., 1:, :])
    return loc
