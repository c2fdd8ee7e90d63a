"""Compiled kernels (numba) behind :mod:`interprior.datasets.intermimic`: the checks and the column split of one
(T, 591) float32 InterMimic tensor in two passes instead of ~35 small numpy reductions (a 150-frame file spent
~2 ms in them).

Imported lazily; ``intermimic`` / ``intermimic_fingers`` keep the numpy path (``split_tensor``,
``_finger_defect_numpy``) as the fallback where numba is missing and as the reference the tests compare these
kernels against.  Column blocks are those of ``intermimic`` (formats.md §5): root pos 0:3, root quat xyzw 3:7,
zeros 7:9, 51 exp-maps 9:162, 52 body positions 162:318, object pos 318:321 and quat xyzw 321:325, zeros 325:330,
contact_obj 330, contact_human 331:383, 52 body quats xyzw 383:591.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ._assemble_numba import quat_rotate
from .intermimic_layout import (
    BODY_POS_START,
    BODY_ROT_START,
    CONTACT_HUMAN_START,
    CONTACT_OBJ_COL,
    DOF_START,
    NUM_BODIES,
    NUM_COLS,
    NUM_DOF_BODIES,
    OBJ_POS_START,
    OBJ_ROT_START,
    PAD_A,
    PAD_B,
    ROOT_POS_START,
    ROOT_ROT_START,
)

_NQ = 4 * NUM_BODIES  # body-quaternion values per frame
_NP = 3 * NUM_BODIES  # body-position values per frame
_ND = 3 * NUM_DOF_BODIES  # exp-map values per frame

#: Slots of the per-file statistics written by :func:`split_kernel` (read by ``intermimic._split_compiled``).
STAT_INNER_ZERO_ROW, STAT_PAD_7_9, STAT_PAD_325_330 = 0, 1, 2  # first all-zero pose row (-1: none); 0/1 flags
STAT_ROOT_NORM, STAT_OBJ_NORM, STAT_BODY_NORM = 3, 4, 5  # max |norm - 1| of each quaternion block
STAT_CONTACT_HUMAN, STAT_CONTACT_OBJ = 6, 7  # 1: a label outside {-1, 0, 1} / {0, 1}
STAT_ROOT_MISMATCH = 8  # max |root_pos - body_pos[:, 0]| (m)
STAT_REACH, STAT_BONE_STD = 9, 10  # finger_defect: max finger-wrist distance (m), max bone-length std (m)
NUM_STATS = 11


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _pose_row_is_zero(a, t):  # pragma: no cover - compiled
    """Whether row ``t`` of ``a`` (T, 591) is zero in every pose and object column (0:331 and 383:591)."""
    for j in range(CONTACT_HUMAN_START):
        if a[t, j] != 0.0:
            return False
    for j in range(BODY_ROT_START, NUM_COLS):
        if a[t, j] != 0.0:
            return False
    return True


@numba.njit(cache=True, fastmath=False, nogil=True)
def scan_kernel(a):  # pragma: no cover - compiled
    """``(number of NaN/Inf values, number of leading all-zero pose rows)`` of a (T, 591) float32 tensor."""
    bad = 0
    for t in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[t, j]):
                bad += 1
    skip = 0
    while skip < a.shape[0] and _pose_row_is_zero(a, skip):
        skip += 1
    return bad, skip


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _unit_wxyz(a, t, c, out, i):  # pragma: no cover - compiled
    """The xyzw quaternion at columns c..c+3 of row ``t`` as float64 wxyz into ``out[i]``, divided by its norm
    (norms <= 1e-8 left alone, as ``rotations.quat_normalize``, whose norm sums w, x, y, z in that order: the
    same bits).  Returns ``|norm - 1|`` (``np.linalg.norm`` sums x, y, z, w: at most an ulp apart)."""
    x, y, z, w = np.float64(a[t, c]), np.float64(a[t, c + 1]), np.float64(a[t, c + 2]), np.float64(a[t, c + 3])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    d = n if n > 1e-8 else 1.0
    out[i, 0] = w / d
    out[i, 1] = x / d
    out[i, 2] = y / d
    out[i, 3] = z / d
    return abs(n - 1.0)


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _wxyz_and_norm(a, t, c, out, o, div, b):  # pragma: no cover - compiled
    """:func:`_unit_wxyz` without the division: the float64 wxyz components into ``out[o:o + 4]`` (1-D) and their
    divisor (norm, or 1 for norms <= 1e-8) into ``div[b:b + 4]``.  Returns ``|norm - 1|``."""
    x, y, z, w = np.float64(a[t, c]), np.float64(a[t, c + 1]), np.float64(a[t, c + 2]), np.float64(a[t, c + 3])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    d = n if n > 1e-8 else 1.0
    out[o] = w
    out[o + 1] = x
    out[o + 2] = y
    out[o + 3] = z
    for k in range(4):
        div[b + k] = d
    return abs(n - 1.0)


@numba.njit(cache=True, fastmath=False, nogil=True, inline="never")
def _divide(x, d):  # pragma: no cover - compiled
    """``x /= d`` for two 1-D float64 arrays of one length: a function of its own, so LLVM vectorises it (inlined
    into the split pass the divisions stayed scalar, 60 % of that pass); the same correctly rounded quotients."""
    x /= d


@numba.njit(cache=True, fastmath=False, nogil=True, inline="never")
def _copy(dst, src):  # pragma: no cover - compiled
    """``dst[:] = src`` (1-D, one length; converting to dst's dtype), vectorised for the same reason."""
    for j in range(dst.shape[0]):
        dst[j] = src[j]


@numba.njit(cache=True, fastmath=False, nogil=True)
def finger_stats(body_pos, fingers, wrists, parents):  # pragma: no cover - compiled
    """``intermimic_fingers.finger_defect``'s measures of body positions (T, 52, 3) m (float32 or float64): the largest
    distance of a finger body ``fingers[f]`` from its wrist ``wrists[f]`` (max of squares, one sqrt: sqrt is
    monotonic) and the largest population std over time of a finger bone length (to ``parents[f]``; 0 for T = 1).
    """
    n = body_pos.shape[0]
    reach2, bone_std = 0.0, 0.0
    length = np.empty(n)
    for f in range(fingers.shape[0]):
        fb, wb, pb = fingers[f], wrists[f], parents[f]
        total = 0.0
        for i in range(n):
            r2, l2 = 0.0, 0.0
            for k in range(3):
                p = np.float64(body_pos[i, fb, k])
                dr = p - np.float64(body_pos[i, wb, k])
                dl = p - np.float64(body_pos[i, pb, k])
                r2 += dr * dr
                l2 += dl * dl
            reach2 = max(reach2, r2)
            length[i] = math.sqrt(l2)
            total += length[i]
        if n > 1:
            mean = total / n
            var = 0.0
            for i in range(n):
                var += (length[i] - mean) * (length[i] - mean)
            bone_std = max(bone_std, math.sqrt(var / n))
    return math.sqrt(reach2), bone_std


@numba.njit(cache=True, fastmath=False, nogil=True)
def split_kernel(a, skip, fingers, wrists, parents, body_pos, body_quat, root_quat, obj_pos, obj_quat, dof_exp,
                 contact_h, contact_o, stats):  # pragma: no cover - compiled
    """Rows ``skip:`` of ``a`` (T, 591) float32 -> the named blocks (row ``t - skip``), plus the checks.

    Outputs (C-contiguous): ``body_pos`` (n, 52, 3) float32 m (as stored), ``body_quat`` (n, 52, 4),
    ``root_quat`` (n, 4), ``obj_quat`` (n, 4) float64 unit wxyz, ``obj_pos`` (n, 3) float64 m, ``dof_exp``
    (n, 51, 3) float64 exp-maps, ``contact_h`` (n, 52) / ``contact_o`` (n,) int8; ``stats`` (NUM_STATS,) float64 as the ``STAT_*`` slots.
    ``fingers``/``wrists``/``parents`` (F,): body indices of the finger bodies, their wrists and their parents.
    """
    n = a.shape[0] - skip
    bq, bp, dx = body_quat.reshape(-1), body_pos.reshape(-1), dof_exp.reshape(-1)  # flat views
    div = np.empty(_NQ)  # the 52 quaternions' divisors of one frame, 4 each
    inner_zero, pad_a, pad_b, bad_h, bad_o = -1, False, False, False, False
    err_root, err_obj, err_body, mismatch = 0.0, 0.0, 0.0, 0.0
    for i in range(n):
        t = i + skip
        if inner_zero < 0 and _pose_row_is_zero(a, t):
            inner_zero = i
        for j in range(PAD_A[0], PAD_A[1]):
            pad_a |= a[t, j] != 0.0
        for j in range(PAD_B[0], PAD_B[1]):
            pad_b |= a[t, j] != 0.0
        err_root = max(err_root, _unit_wxyz(a, t, ROOT_ROT_START, root_quat, i))
        err_obj = max(err_obj, _unit_wxyz(a, t, OBJ_ROT_START, obj_quat, i))
        for b in range(NUM_BODIES):
            err_body = max(err_body, _wxyz_and_norm(a, t, BODY_ROT_START + 4 * b, bq, _NQ * i + 4 * b, div, 4 * b))
        _divide(bq[_NQ * i:_NQ * i + _NQ], div)
        _copy(bp[_NP * i:_NP * i + _NP], a[t, BODY_POS_START:OBJ_POS_START])
        for k in range(3):
            obj_pos[i, k] = a[t, OBJ_POS_START + k]
            mismatch = max(mismatch, abs(np.float64(a[t, ROOT_POS_START + k]) - np.float64(a[t, BODY_POS_START + k])))
        _copy(dx[_ND * i:_ND * i + _ND], a[t, DOF_START:BODY_POS_START])
        c = a[t, CONTACT_OBJ_COL]
        bad_o |= c != 0.0 and c != 1.0
        contact_o[i] = np.int8(c)
        for b in range(NUM_BODIES):
            c = a[t, CONTACT_HUMAN_START + b]
            bad_h |= c != -1.0 and c != 0.0 and c != 1.0
            contact_h[i, b] = np.int8(c)
    reach, bone_std = finger_stats(body_pos, fingers, wrists, parents)
    stats[STAT_INNER_ZERO_ROW] = inner_zero
    stats[STAT_PAD_7_9], stats[STAT_PAD_325_330] = pad_a, pad_b
    stats[STAT_ROOT_NORM], stats[STAT_OBJ_NORM], stats[STAT_BODY_NORM] = err_root, err_obj, err_body
    stats[STAT_CONTACT_HUMAN], stats[STAT_CONTACT_OBJ] = bad_h, bad_o
    stats[STAT_ROOT_MISMATCH], stats[STAT_REACH], stats[STAT_BONE_STD] = mismatch, reach, bone_std


def split(a: np.ndarray, skip: int, fingers: np.ndarray, wrists: np.ndarray, parents: np.ndarray) -> tuple:
    """Allocate the outputs of :func:`split_kernel` for rows ``skip:`` of a C-contiguous (T, 591) float32 tensor
    ``a`` and run it; returns ``(body_pos, body_quat, root_quat, obj_pos, obj_quat, dof_exp, contact_h, contact_o,
    stats)``."""
    if a.dtype != np.float32 or a.ndim != 2 or a.shape[1] != NUM_COLS or not a.flags.c_contiguous:
        raise ValueError(f"expected a C-contiguous (T, {NUM_COLS}) float32 tensor, got {a.dtype} {a.shape}")
    if not 0 <= int(skip) < a.shape[0]:  # the kernel does not bounds-check (numba wraps negative indices)
        raise ValueError(f"skip must lie in [0, {a.shape[0]}), got {skip}")
    n, nb = a.shape[0] - int(skip), NUM_BODIES
    out = (np.empty((n, nb, 3), np.float32), np.empty((n, nb, 4)), np.empty((n, 4)), np.empty((n, 3)),
           np.empty((n, 4)), np.empty((n, NUM_DOF_BODIES, 3)), np.empty((n, nb), np.int8), np.empty(n, np.int8),
           np.empty(NUM_STATS))  # fmt: skip
    split_kernel(a, int(skip), fingers, wrists, parents, *out)
    return out


@numba.njit(cache=True, fastmath=False, nogil=True)
def repair_fingers_kernel(body_pos, body_quat, src, mirror, mirror_parent, lost, lost_parent,
                          fixed):  # pragma: no cover - compiled
    """``intermimic_fingers.repair_fingers`` (the numpy reference) into ``fixed`` (T, 52, 3), float64 throughout,
    in its operation order: the slot gather (``src[b]`` < 0: body kept), the mirrored left-thumb offsets in their
    parents' frames averaged over frames (summed frame by frame, as numpy reduces axis 0, then divided by T), and
    the lost right-thumb bodies rebuilt parent first."""
    T, B = body_pos.shape[0], body_pos.shape[1]
    for t in range(T):
        for b in range(B):
            s = src[b] if src[b] >= 0 else b
            for k in range(3):
                fixed[t, b, k] = body_pos[t, s, k]
    J = mirror.shape[0]
    off = np.zeros((J, 3))
    for t in range(T):
        for j in range(J):
            p, c = mirror_parent[j], mirror[j]
            q = body_quat[t, p]
            r = quat_rotate(q[0], -q[1], -q[2], -q[3], fixed[t, c, 0] - fixed[t, p, 0], fixed[t, c, 1] - fixed[t, p, 1],
                            fixed[t, c, 2] - fixed[t, p, 2])  # quat_rotate_inverse: the conjugate's vector part
            for k in range(3):
                off[j, k] = r[k] if t == 0 else off[j, k] + r[k]
    for j in range(J):
        off[j, 0] = (off[j, 0] / T) * 1.0
        off[j, 1] = (off[j, 1] / T) * -1.0
        off[j, 2] = (off[j, 2] / T) * 1.0
    for t in range(T):
        for j in range(lost.shape[0]):
            p = lost_parent[j]
            q = body_quat[t, p]
            r = quat_rotate(q[0], q[1], q[2], q[3], off[j, 0], off[j, 1], off[j, 2])
            for k in range(3):
                fixed[t, lost[j], k] = fixed[t, p, k] + r[k]
