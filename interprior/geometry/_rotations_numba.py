"""Compiled kernels (numba) behind :mod:`interprior.geometry.rotations` for long numpy tracks.

Imported lazily; every kernel has a vectorised numpy twin in ``rotations`` that it must equal (tests compare
them).  Quaternions are wxyz.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _delta_quat(q, t, m):  # pragma: no cover - compiled
    """``q[t, m] * conj(q[t - 1, m])`` (wxyz) of a track ``q`` (T, M, 4), in the hemisphere w >= 0."""
    w1, x1, y1, z1 = q[t, m, 0], q[t, m, 1], q[t, m, 2], q[t, m, 3]
    w0, x0, y0, z0 = q[t - 1, m, 0], -q[t - 1, m, 1], -q[t - 1, m, 2], -q[t - 1, m, 3]
    w = w1 * w0 - x1 * x0 - y1 * y0 - z1 * z0
    x = w1 * x0 + x1 * w0 + y1 * z0 - z1 * y0
    y = w1 * y0 - x1 * z0 + y1 * w0 + z1 * x0
    z = w1 * z0 + x1 * y0 - y1 * x0 + z1 * w0
    if w < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _log_scale(n, w, theta, fps):  # pragma: no cover - compiled
    """Factor taking the vector part (norm ``n``) of a unit quaternion with scalar ``w`` and half angle
    ``theta = atan2(n, w)`` to its rotation vector times ``fps`` (small rotations: ``2 / w``)."""
    s = 2.0 / max(w, 1e-12) if n < 1e-7 else 2.0 * theta / n
    return s * fps


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _first_frame_copies_second(out):  # pragma: no cover - compiled
    """Backward differences leave frame 0 undefined: it copies frame 1 (zeros for a one-frame track)."""
    if out.shape[0] > 1:
        out[0] = out[1]
    else:
        out[:] = 0.0


@numba.njit(cache=True, fastmath=False, nogil=True)
def angular_velocity_kernel(q, fps, out):  # pragma: no cover - compiled
    """World angular velocity (rad/s) of quaternion tracks ``q`` (T, M, 4) wxyz at ``fps`` into ``out`` (T, M, 3).

    Backward differences ``log(q_t * q_{t-1}^-1) * fps`` at frame t; frame 0 copies frame 1.
    """
    T, M = q.shape[0], q.shape[1]
    for t in range(1, T):
        for m in range(M):
            w, x, y, z = _delta_quat(q, t, m)
            n = math.sqrt(x * x + y * y + z * z)
            s = _log_scale(n, w, math.atan2(n, w), fps)
            out[t, m, 0] = x * s
            out[t, m, 1] = y * s
            out[t, m, 2] = z * s
    _first_frame_copies_second(out)


def angular_velocity(q: np.ndarray, fps: float) -> np.ndarray:
    """``rotations.angular_velocity`` for a numpy track (T, ..., 4); same dtype out."""
    flat = np.ascontiguousarray(q.reshape(q.shape[0], -1, 4))
    out = np.empty(flat.shape[:2] + (3,), dtype=flat.dtype)
    angular_velocity_kernel(flat, float(fps), out)
    return out.reshape(q.shape[:-1] + (3,))


@numba.njit(cache=True, fastmath=False, nogil=True)
def quat_mul_kernel(a, b, out):  # pragma: no cover - compiled
    """Hamilton products of wxyz quaternion rows ``a``, ``b`` (N, 4) into ``out`` (N, 4)."""
    for i in range(a.shape[0]):
        aw, ax, ay, az = a[i, 0], a[i, 1], a[i, 2], a[i, 3]
        bw, bx, by, bz = b[i, 0], b[i, 1], b[i, 2], b[i, 3]
        out[i, 0] = aw * bw - ax * bx - ay * by - az * bz
        out[i, 1] = aw * bx + ax * bw + ay * bz - az * by
        out[i, 2] = aw * by - ax * bz + ay * bw + az * bx
        out[i, 3] = aw * bz + ax * by - ay * bx + az * bw


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``rotations.quat_mul`` for two numpy arrays of one shape (..., 4) and dtype."""
    fa = np.ascontiguousarray(a.reshape(-1, 4))
    fb = np.ascontiguousarray(b.reshape(-1, 4))
    out = np.empty_like(fa)
    quat_mul_kernel(fa, fb, out)
    return out.reshape(a.shape)


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _continuous_step(w, x, y, z, t, m, sign, out):  # pragma: no cover - compiled
    """Write quaternion (w, x, y, z) of frame ``t``, track ``m`` into ``out`` (T, M, 4) normalised (norms below
    1e-8 left alone, as ``rotations._EPS``) and sign-flipped by the running ``sign[m]``, which flips whenever its
    dot with the previous output (= the previous input's direction) is negative.  Arithmetic in w's dtype."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n > 1e-8:
        w, x, y, z = w / n, x / n, y / n, z / n
    if t > 0 and sign[m] * (w * out[t - 1, m, 0] + x * out[t - 1, m, 1] + y * out[t - 1, m, 2]
                            + z * out[t - 1, m, 3]) < 0.0:
        sign[m] = -sign[m]
    if sign[m] < 0.0:
        w, x, y, z = -w, -x, -y, -z
    out[t, m, 0] = w
    out[t, m, 1] = x
    out[t, m, 2] = y
    out[t, m, 3] = z


@numba.njit(cache=True, fastmath=False, nogil=True)
def normalize_continuous_kernel(q, out):  # pragma: no cover - compiled
    """Unit, sign-continuous quaternion tracks: ``q`` (T, M, 4) wxyz -> ``out`` (T, M, 4).

    Each quaternion is divided by its norm (norms below 1e-8 are left alone, as ``rotations.quat_normalize``);
    along time (axis 0) its sign is the running product of the signs of consecutive input dot products (as
    ``schema._continuous``: a zero quaternion does not reset the sign), so consecutive outputs lie in one
    hemisphere."""
    T, M = q.shape[0], q.shape[1]
    sign = np.ones(M, dtype=q.dtype)
    for t in range(T):
        for m in range(M):
            _continuous_step(q[t, m, 0], q[t, m, 1], q[t, m, 2], q[t, m, 3], t, m, sign, out)


def normalize_continuous(q: np.ndarray) -> np.ndarray:
    """``_continuous(quat_normalize(q))`` of ``interprior.reference.schema`` for a numpy track (T, ..., 4)."""
    flat = np.ascontiguousarray(q.reshape(q.shape[0], -1, 4))
    out = np.empty_like(flat)
    normalize_continuous_kernel(flat, out)
    return out.reshape(q.shape)


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _exp_quat(ax, ay, az):  # pragma: no cover - compiled
    """Unit quaternion (w, x, y, z) of the rotation vector (ax, ay, az) rad (the exp map)."""
    angle = math.sqrt(ax * ax + ay * ay + az * az)
    half = 0.5 * angle
    k = 0.5 * (math.sin(half) / half if half != 0.0 else 1.0)
    return math.cos(half), ax * k, ay * k, az * k


@numba.njit(cache=True, fastmath=False, nogil=True)
def axis_angle_to_euler_xyz_kernel(aa, out):  # pragma: no cover - compiled
    """Intrinsic XYZ Euler angles (rad, ``R = Rx(a) Ry(b) Rz(c)``) of axis-angle rotations ``aa`` (N, 3) into
    ``out`` (N, 3): the exponential map of ``rotations.axis_angle_to_quat`` followed by the closed form of
    ``interprior.datasets.assemble.euler_xyz`` (gimbal lock: all of it in a, c = 0), in one pass."""
    for i in range(aa.shape[0]):
        w, x, y, z = _exp_quat(aa[i, 0], aa[i, 1], aa[i, 2])
        s = 2.0 * (x * z + w * y)
        s = min(1.0, max(-1.0, s))
        b = math.asin(s)
        if abs(s) > 1.0 - 1e-9:
            r10, r11 = 2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z)
            a = math.atan2(math.copysign(1.0, s) * r10, r11)
            c = 0.0
        else:
            a = math.atan2(2.0 * (w * x - y * z), 1.0 - 2.0 * (x * x + y * y))
            c = math.atan2(2.0 * (w * z - x * y), 1.0 - 2.0 * (y * y + z * z))
        out[i, 0] = a
        out[i, 1] = b
        out[i, 2] = c


def axis_angle_to_euler_xyz(aa: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 3) intrinsic XYZ Euler angles, float64."""
    flat = np.ascontiguousarray(np.asarray(aa, dtype=np.float64).reshape(-1, 3))
    out = np.empty_like(flat)
    axis_angle_to_euler_xyz_kernel(flat, out)
    return out.reshape(np.shape(aa))


# ----------------------------------------------------------------------------- SMPL axis-angles -> hinge angles
# numba's scalar ``math.asin``/``math.atan2`` call libm once per value (~15-25 ns); numpy's SIMD loops for
# float64 ``arcsin``/``arctan2`` (SVML on AVX-512 CPUs) are ~10x faster, and numpy's ``sin``/``cos`` ~2x.  So one
# compiled pass forms the exp map's half angles, numpy takes their sin and cos, a second pass forms the arguments of
# the three inverse trig functions, those run as numpy ufuncs on contiguous rows, and the rare gimbal-locked
# rotations are redone by the scalar formula.  Same formulas as ``axis_angle_to_euler_xyz_kernel``; only libm vs
# numpy's sin/cos/asin/atan2 differ (a few float64 ulp).
@numba.njit(cache=True, fastmath=False, nogil=True)
def smpl_half_angle_kernel(pose, idx, perm, half):  # pragma: no cover - compiled
    """Half rotation angles (T * K,) rad of joints ``idx`` of ``pose`` (T, J, 3) (row n = t * K + k): the argument of
    the exp map's sin/cos, which then run as numpy ufuncs (in one compiled pass, libm's scalar sin + cos were ~18
    of the ~28 ns per rotation on this session's Xeon VM; numpy's loops take ~9 ns for both)."""
    T, K = pose.shape[0], idx.shape[0]
    p0, p1, p2 = perm[0], perm[1], perm[2]
    for t in range(T):
        for kk in range(K):
            j = idx[kk]
            ax, ay, az = pose[t, j, p0], pose[t, j, p1], pose[t, j, p2]
            half[t * K + kk] = 0.5 * math.sqrt(ax * ax + ay * ay + az * az)


@numba.njit(cache=True, fastmath=False, nogil=True)
def smpl_euler_args_kernel(pose, idx, perm, half, sin_half, cos_half, args):  # pragma: no cover - compiled
    """For SMPL axis-angles ``pose`` (T, J, 3) rad: the rotation of joint ``idx[k]`` with its components taken in
    ``perm`` order (``(2, 0, 1)``: y-up -> z-up), as the clipped ``asin`` argument and the two ``atan2`` argument
    pairs of the intrinsic XYZ Euler angles, into ``args`` (5, T * K) (row n = t * K + k).  The exp map's
    ``sin_half`` / ``cos_half`` of the half angles ``half`` (T * K,) are given (numpy's: a few float64 ulp from
    libm's)."""
    T, K = pose.shape[0], idx.shape[0]
    p0, p1, p2 = perm[0], perm[1], perm[2]
    for t in range(T):
        for kk in range(K):
            j = idx[kk]
            n = t * K + kk
            h = half[n]
            k = 0.5 * (sin_half[n] / h if h != 0.0 else 1.0)
            w, x, y, z = cos_half[n], pose[t, j, p0] * k, pose[t, j, p1] * k, pose[t, j, p2] * k
            s = 2.0 * (x * z + w * y)
            args[0, n] = min(1.0, max(-1.0, s))
            args[1, n] = 2.0 * (w * x - y * z)
            args[2, n] = 1.0 - 2.0 * (x * x + y * y)
            args[3, n] = 2.0 * (w * z - x * y)
            args[4, n] = 1.0 - 2.0 * (y * y + z * z)


@numba.njit(cache=True, fastmath=False, nogil=True)
def smpl_euler_finish_kernel(pose, idx, perm, args, ang, out):  # pragma: no cover - compiled
    """Interleave the angles ``ang`` (3, T * K) into ``out`` (T * K, 3) (any float dtype: one rounding) and redo
    the gimbal-locked rows (``|args[0]| > 1 - 1e-9``): ``a = atan2(±R10, R11)``, ``c = 0`` (as
    ``axis_angle_to_euler_xyz_kernel``)."""
    K = idx.shape[0]
    for n in range(out.shape[0]):
        s = args[0, n]
        if abs(s) > 1.0 - 1e-9:
            t, j = n // K, idx[n % K]
            w, x, y, z = _exp_quat(pose[t, j, perm[0]], pose[t, j, perm[1]], pose[t, j, perm[2]])
            out[n, 0] = math.atan2(math.copysign(1.0, s) * 2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z))
            out[n, 1] = ang[1, n]
            out[n, 2] = 0.0
        else:
            out[n, 0] = ang[0, n]
            out[n, 1] = ang[1, n]
            out[n, 2] = ang[2, n]


#: Rotations per block of :func:`smpl_to_euler_xyz` (its scratch rows stay in the L2 cache).
EULER_BLOCK = 8192


def smpl_to_euler_xyz(pose: np.ndarray, idx: np.ndarray, perm=(2, 0, 1), dtype=np.float64) -> np.ndarray:
    """Intrinsic XYZ Euler angles (T, K, 3) rad of the axis-angles ``pose[:, idx][..., perm]`` (``pose`` (T, J, 3)
    rad): ``axis_angle_to_euler_xyz`` with the joint gather and the axis permutation folded in (no copies), in
    ``dtype`` (float32 output is the float64 result rounded once).  Runs in blocks of whole frames."""
    pose = np.ascontiguousarray(pose, dtype=np.float64)
    idx = np.ascontiguousarray(idx, dtype=np.int64)
    perm = np.asarray(perm, dtype=np.int64)
    if pose.ndim != 3 or pose.shape[2] != 3 or idx.ndim != 1 or sorted(perm.tolist()) != [0, 1, 2]:
        raise ValueError(f"expected pose (T, J, 3), idx (K,) and a permutation of (0, 1, 2), got {pose.shape}, "
                         f"{idx.shape}, {perm.tolist()}")
    if idx.size and (idx.min() < 0 or idx.max() >= pose.shape[1]):  # the compiled loops do not bounds-check
        raise IndexError(f"joint index out of range for a pose of {pose.shape[1]} joints")
    T, K = pose.shape[0], idx.shape[0]
    out = np.empty((T * K, 3), dtype=dtype)
    step = max(1, EULER_BLOCK // max(K, 1))  # frames per block
    nmax = min(T, step) * K
    args, ang, sc = np.empty((5, nmax)), np.empty((3, nmax)), np.empty((3, nmax))
    for t0 in range(0, T, step):
        t1 = min(T, t0 + step)
        n = (t1 - t0) * K
        a, g = args[:, :n], ang[:, :n]
        half, sh, ch = sc[0, :n], sc[1, :n], sc[2, :n]
        smpl_half_angle_kernel(pose[t0:t1], idx, perm, half)
        np.sin(half, out=sh)
        np.cos(half, out=ch)
        smpl_euler_args_kernel(pose[t0:t1], idx, perm, half, sh, ch, a)
        np.arctan2(a[1], a[2], out=g[0])
        np.arcsin(a[0], out=g[1])
        np.arctan2(a[3], a[4], out=g[2])
        smpl_euler_finish_kernel(pose[t0:t1], idx, perm, a, g, out[t0 * K:t1 * K])
    return out.reshape(T, K, 3)


# ----------------------------------------------------------------------------------- angular velocity, split
def _check_last(a: np.ndarray, n: int) -> None:
    if np.ndim(a) < 2 or np.shape(a)[-1] != n:
        raise ValueError(f"expected a track (T, ..., {n}), got shape {np.shape(a)}")


@numba.njit(cache=True, fastmath=False, nogil=True)
def _angvel_delta_kernel(q, t0, t1, out, nw):  # pragma: no cover - compiled
    """Pass 1 of :func:`angular_velocity_split` for frames ``t0 <= t < t1`` (t0 >= 1): the vector part of
    ``q_t * q_{t-1}^-1`` (hemisphere w >= 0) into ``out[t]`` (T, M, 3) and its norm and w into ``nw[:, t - t0]``
    (2, block, M)."""
    M = q.shape[1]
    for t in range(t0, t1):
        for m in range(M):
            w, x, y, z = _delta_quat(q, t, m)
            out[t, m, 0] = x
            out[t, m, 1] = y
            out[t, m, 2] = z
            nw[0, t - t0, m] = math.sqrt(x * x + y * y + z * z)
            nw[1, t - t0, m] = w


@numba.njit(cache=True, fastmath=False, nogil=True)
def _angvel_scale_kernel(nw, theta, fps, t0, t1, out):  # pragma: no cover - compiled
    """Pass 2 for frames ``t0 <= t < t1``: ``out[t] *= 2 atan2(n, w) / n * fps`` (``theta[t - t0]`` = atan2(n, w));
    small rotations ``2 / w``."""
    M = out.shape[1]
    for t in range(t0, t1):
        for m in range(M):
            s = _log_scale(nw[0, t - t0, m], nw[1, t - t0, m], theta[t - t0, m], fps)
            out[t, m, 0] = out[t, m, 0] * s
            out[t, m, 1] = out[t, m, 1] * s
            out[t, m, 2] = out[t, m, 2] * s


#: Quaternions per block of :func:`angular_velocity_split` (its norm/w/atan2 scratch stays in the L2 cache and is
#: reused block to block instead of three fresh (T, M) arrays).
ANGVEL_BLOCK = 8192


def angular_velocity_split(q: np.ndarray, fps: float) -> np.ndarray:
    """:func:`angular_velocity` with the ``atan2`` taken out of the compiled loop as numpy ufunc calls (SIMD;
    numba calls libm per value): the same formulas and dtypes, only the atan2 implementation differs (an ulp).
    ``q`` (T, ..., 4) wxyz float32/float64 -> (T, ..., 3) rad/s, same dtype. Runs in blocks of whole frames."""
    _check_last(q, 4)
    flat = np.ascontiguousarray(q.reshape(q.shape[0], -1, 4))
    T, M = flat.shape[:2]
    out = np.empty((T, M, 3), dtype=flat.dtype)
    step = max(1, ANGVEL_BLOCK // max(M, 1))  # frames per block
    nw = np.ones((2, min(step, max(T - 1, 1)), M), dtype=flat.dtype)
    theta = np.empty(nw.shape[1:], dtype=flat.dtype)
    for t0 in range(1, T, step):
        t1 = min(T, t0 + step)
        n = t1 - t0
        _angvel_delta_kernel(flat, t0, t1, out, nw)
        np.arctan2(nw[0, :n], nw[1, :n], out=theta[:n])
        _angvel_scale_kernel(nw, theta, float(fps), t0, t1, out)
    _first_frame_copies_second(out)
    return out.reshape(q.shape[:-1] + (3,))


# ------------------------------------------------------------------------- one-pass track kernels (float32)
@numba.njit(cache=True, fastmath=False, nogil=True)
def linear_velocity_kernel(p, fps, out):  # pragma: no cover - compiled
    """``rotations.linear_velocity`` of tracks ``p`` (T, M, 3) m into ``out`` (T, M, 3) m/s, in ``p``'s dtype
    (``fps`` of that dtype): backward differences ``(p_t - p_{t-1}) * fps``, frame 0 copies frame 1."""
    T, M = p.shape[0], p.shape[1]
    for t in range(1, T):
        for m in range(M):
            for k in range(3):
                out[t, m, k] = (p[t, m, k] - p[t - 1, m, k]) * fps
    _first_frame_copies_second(out)


def linear_velocity(p: np.ndarray, fps: float) -> np.ndarray:
    """``rotations.linear_velocity`` for a numpy track (T, ..., 3) in one pass (no difference/concatenate
    temporaries); the same float operations, so the same bits."""
    _check_last(p, 3)
    flat = np.ascontiguousarray(p.reshape(p.shape[0], -1, 3))
    out = np.empty_like(flat)
    linear_velocity_kernel(flat, flat.dtype.type(fps), out)
    return out.reshape(p.shape)


@numba.njit(cache=True, fastmath=False, nogil=True, inline="never")
def _divisors_f32(s2, d4):  # pragma: no cover - compiled
    """``d4[4m:4m + 4] = sqrt(s2[m])``, or 1 where that norm is <= 1e-8 (``rotations._EPS``): a function of its own
    over a contiguous row, so LLVM vectorises the square roots."""
    for m in range(s2.shape[0]):
        n = np.sqrt(s2[m])
        v = n if n > 1e-8 else np.float32(1.0)
        d4[4 * m] = v
        d4[4 * m + 1] = v
        d4[4 * m + 2] = v
        d4[4 * m + 3] = v


@numba.njit(cache=True, fastmath=False, nogil=True, inline="never")
def _divide_f32(x, d):  # pragma: no cover - compiled
    """``x /= d`` for two contiguous 1-D float32 rows (vectorised: the same correctly rounded quotients)."""
    x /= d


@numba.njit(cache=True, fastmath=False, nogil=True)
def normalize_continuous_f32_kernel(q, out):  # pragma: no cover - compiled
    """``normalize_continuous_kernel`` of ``q.astype(float32)`` for float64 ``q`` (T, M, 4), into float32 ``out``
    (C-contiguous) without the float32 copy: each component is rounded to float32 on load, then the same float32
    arithmetic (norm summed w, x, y, z; division by it unless <= 1e-8; the running sign flips where the dot of the
    normalised input with the previous output, times the sign, is negative). Frame by frame, the square roots and
    divisions of a frame's M quaternions run as two vectorised row passes (the scalar divisions were ~60 % of it)."""
    T, M = q.shape[0], q.shape[1]
    sign = np.ones(M, dtype=np.float32)
    s2 = np.empty(M, dtype=np.float32)
    d4 = np.empty(4 * M, dtype=np.float32)
    rows = out.reshape(T, 4 * M)
    for t in range(T):
        row = rows[t]
        for m in range(M):
            w, x, y, z = np.float32(q[t, m, 0]), np.float32(q[t, m, 1]), np.float32(q[t, m, 2]), np.float32(q[t, m, 3])
            b = 4 * m
            row[b], row[b + 1], row[b + 2], row[b + 3] = w, x, y, z
            s2[m] = w * w + x * x + y * y + z * z
        _divisors_f32(s2, d4)
        _divide_f32(row, d4)
        if t > 0:
            prev = rows[t - 1]
            for m in range(M):
                b = 4 * m
                if sign[m] * (row[b] * prev[b] + row[b + 1] * prev[b + 1] + row[b + 2] * prev[b + 2]
                              + row[b + 3] * prev[b + 3]) < 0.0:
                    sign[m] = -sign[m]
        for m in range(M):
            if sign[m] < 0.0:
                b = 4 * m
                row[b], row[b + 1], row[b + 2], row[b + 3] = -row[b], -row[b + 1], -row[b + 2], -row[b + 3]


def normalize_continuous_f32(q: np.ndarray) -> np.ndarray:
    """``normalize_continuous(q.astype(np.float32))`` for a float64 track (T, ..., 4) in one pass."""
    _check_last(q, 4)
    flat = np.ascontiguousarray(np.asarray(q, dtype=np.float64).reshape(q.shape[0], -1, 4))
    out = np.empty(flat.shape, dtype=np.float32)
    normalize_continuous_f32_kernel(flat, out)
    return out.reshape(q.shape)


# ------------------------------------------------------------------------------------ matrices -> quaternions
@numba.njit(cache=True, fastmath=False, nogil=True)
def matrix_to_quat_kernel(m, one, out):  # pragma: no cover - compiled
    """``rotations.matrix_to_quat`` of rotation matrices ``m`` (N, 3, 3) into ``out`` (N, 4) wxyz, in ``m``'s dtype
    (``one`` = 1 of that dtype): the candidate of the largest of the four diagonal terms (the first on ties; a NaN
    term wins, as ``np.argmax``), normalised (norms <= 1e-8 left alone) and put in the hemisphere w >= 0, with
    every sum in the numpy expression's order."""
    for i in range(m.shape[0]):
        m00, m01, m02 = m[i, 0, 0], m[i, 0, 1], m[i, 0, 2]
        m10, m11, m12 = m[i, 1, 0], m[i, 1, 1], m[i, 1, 2]
        m20, m21, m22 = m[i, 2, 0], m[i, 2, 1], m[i, 2, 2]
        tr = m00 + m11 + m22
        d0 = one + tr
        d1 = one + m00 - m11 - m22
        d2 = one - m00 + m11 - m22
        d3 = one - m00 - m11 + m22
        best, bv = 0, d0
        for k, dk in ((1, d1), (2, d2), (3, d3)):
            if math.isnan(bv):
                break
            if dk > bv or math.isnan(dk):
                best, bv = k, dk
        if best == 0:
            w, x, y, z = d0, m21 - m12, m02 - m20, m10 - m01
        elif best == 1:
            w, x, y, z = m21 - m12, d1, m01 + m10, m02 + m20
        elif best == 2:
            w, x, y, z = m02 - m20, m01 + m10, d2, m12 + m21
        else:
            w, x, y, z = m10 - m01, m02 + m20, m12 + m21, d3
        n = np.sqrt(w * w + x * x + y * y + z * z)
        if n > 1e-8:
            w, x, y, z = w / n, x / n, y / n, z / n
        if w < 0:
            w, x, y, z = -w, -x, -y, -z
        out[i, 0] = w
        out[i, 1] = x
        out[i, 2] = y
        out[i, 3] = z


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """``rotations.matrix_to_quat`` for a float32/float64 numpy array (..., 3, 3) in one pass; the same bits."""
    flat = np.ascontiguousarray(m.reshape(-1, 3, 3))
    out = np.empty((flat.shape[0], 4), dtype=flat.dtype)
    matrix_to_quat_kernel(flat, flat.dtype.type(1), out)
    return out.reshape(m.shape[:-2] + (4,))


# ------------------------------------------- exp / log maps and matrices (float64, numpy's transcendental calls)
# Twins of the numpy expressions in ``rotations`` for long float64 arrays: the arithmetic in the same order in one
# compiled pass, the transcendental functions (sin, cos, atan2) as numpy calls on whole columns, so the bits are
# numpy's (tests compare bytes).
@numba.njit(cache=True, fastmath=False, nogil=True)
def _exp_args_kernel(aa, eps, half, y):  # pragma: no cover - compiled
    """``half = 0.5 |aa|`` and ``np.sinc``'s argument ``y = pi (half / pi)`` (``eps`` where that is 0)."""
    for i in range(aa.shape[0]):
        a = math.sqrt(aa[i, 0] * aa[i, 0] + aa[i, 1] * aa[i, 1] + aa[i, 2] * aa[i, 2])
        h = 0.5 * a
        v = np.pi * (h / np.pi)
        half[i] = h
        y[i] = v if v != 0.0 else eps


@numba.njit(cache=True, fastmath=False, nogil=True)
def _exp_quat_kernel(aa, sin_y, y, cos_half, out):  # pragma: no cover - compiled
    """``[cos(half), aa * (0.5 * (sin(y) / y))]`` into ``out`` (N, 4)."""
    for i in range(aa.shape[0]):
        k = 0.5 * (sin_y[i] / y[i])
        out[i, 0] = cos_half[i]
        out[i, 1] = aa[i, 0] * k
        out[i, 2] = aa[i, 1] * k
        out[i, 3] = aa[i, 2] * k


def axis_angle_to_quat(aa: np.ndarray) -> np.ndarray:
    """``rotations.axis_angle_to_quat`` of a float64 array (..., 3); the same bits."""
    flat = np.ascontiguousarray(aa.reshape(-1, 3))
    n = flat.shape[0]
    half, y = np.empty(n), np.empty(n)
    _exp_args_kernel(flat, np.finfo(np.float64).eps, half, y)
    out = np.empty((n, 4))
    _exp_quat_kernel(flat, np.sin(y), y, np.cos(half), out)
    return out.reshape(aa.shape[:-1] + (4,))


@numba.njit(cache=True, fastmath=False, nogil=True)
def _log_args_kernel(q, v, vn, w):  # pragma: no cover - compiled
    """The standardised (w >= 0) vector parts ``v`` (N, 3), their norms ``vn`` and the scalars ``w`` of ``q``."""
    for i in range(q.shape[0]):
        s = -1.0 if q[i, 0] < 0 else 1.0
        a, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        if s < 0:
            a, x, y, z = -a, -x, -y, -z
        v[i, 0], v[i, 1], v[i, 2] = x, y, z
        vn[i] = math.sqrt(x * x + y * y + z * z)
        w[i] = a


@numba.njit(cache=True, fastmath=False, nogil=True)
def _log_finish_kernel(v, vn, w, theta):  # pragma: no cover - compiled
    """``v *= angle / vn`` (angle = 2 theta), or ``2 / clip(w, 1e-12)`` for ``vn < 1e-7`` (in place)."""
    for i in range(v.shape[0]):
        if vn[i] < 1e-7:
            c = w[i] if not w[i] < 1e-12 else 1e-12  # np.clip keeps NaN
            s = 2.0 / c
        else:
            s = (2.0 * theta[i]) / vn[i]
        v[i, 0] = v[i, 0] * s
        v[i, 1] = v[i, 1] * s
        v[i, 2] = v[i, 2] * s


def quat_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """``rotations.quat_to_axis_angle`` of a float64 array (..., 4); the same bits."""
    flat = np.ascontiguousarray(q.reshape(-1, 4))
    n = flat.shape[0]
    v, vn, w = np.empty((n, 3)), np.empty(n), np.empty(n)
    _log_args_kernel(flat, v, vn, w)
    _log_finish_kernel(v, vn, w, np.arctan2(vn, w))
    return v.reshape(q.shape[:-1] + (3,))


@numba.njit(cache=True, fastmath=False, nogil=True)
def _quat_to_matrix_kernel(q, out):  # pragma: no cover - compiled
    """``rotations.quat_to_matrix`` rows of wxyz ``q`` (N, 4) into ``out`` (N, 9)."""
    for i in range(q.shape[0]):
        w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        out[i, 0] = 1 - 2 * (y * y + z * z)
        out[i, 1] = 2 * (x * y - w * z)
        out[i, 2] = 2 * (x * z + w * y)
        out[i, 3] = 2 * (x * y + w * z)
        out[i, 4] = 1 - 2 * (x * x + z * z)
        out[i, 5] = 2 * (y * z - w * x)
        out[i, 6] = 2 * (x * z - w * y)
        out[i, 7] = 2 * (y * z + w * x)
        out[i, 8] = 1 - 2 * (x * x + y * y)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """``rotations.quat_to_matrix`` of a float64 array (..., 4); the same bits."""
    flat = np.ascontiguousarray(q.reshape(-1, 4))
    out = np.empty((flat.shape[0], 9))
    _quat_to_matrix_kernel(flat, out)
    return out.reshape(q.shape[:-1] + (3, 3))
