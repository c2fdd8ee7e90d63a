"""Compiled kernels (numba) behind :mod:`interprior.geometry.rotations` for long numpy tracks.

Imported lazily; every kernel has a vectorised numpy twin in ``rotations`` that it must equal (tests compare
them).  Quaternions are wxyz.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, fastmath=False, nogil=True)
def angular_velocity_kernel(q, fps, out):  # pragma: no cover - compiled
    """World angular velocity (rad/s) of quaternion tracks ``q`` (T, M, 4) wxyz at ``fps`` into ``out`` (T, M, 3).

    Backward differences ``log(q_t * q_{t-1}^-1) * fps`` at frame t; frame 0 copies frame 1.
    """
    T, M = q.shape[0], q.shape[1]
    for t in range(1, T):
        for m in range(M):
            w1, x1, y1, z1 = q[t, m, 0], q[t, m, 1], q[t, m, 2], q[t, m, 3]
            w0, x0, y0, z0 = q[t - 1, m, 0], -q[t - 1, m, 1], -q[t - 1, m, 2], -q[t - 1, m, 3]
            # dq = q1 * conj(q0)
            w = w1 * w0 - x1 * x0 - y1 * y0 - z1 * z0
            x = w1 * x0 + x1 * w0 + y1 * z0 - z1 * y0
            y = w1 * y0 - x1 * z0 + y1 * w0 + z1 * x0
            z = w1 * z0 + x1 * y0 - y1 * x0 + z1 * w0
            if w < 0.0:
                w, x, y, z = -w, -x, -y, -z
            n = math.sqrt(x * x + y * y + z * z)
            if n < 1e-7:
                s = 2.0 / max(w, 1e-12)
            else:
                s = 2.0 * math.atan2(n, w) / n
            s *= fps
            out[t, m, 0] = x * s
            out[t, m, 1] = y * s
            out[t, m, 2] = z * s
    if T > 1:
        out[0] = out[1]
    else:
        out[:] = 0.0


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
