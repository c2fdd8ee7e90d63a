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
            w, x, y, z = q[t, m, 0], q[t, m, 1], q[t, m, 2], q[t, m, 3]
            n = math.sqrt(w * w + x * x + y * y + z * z)
            if n > 1e-8:  # rotations._EPS: shorter ones are left as they are
                w, x, y, z = w / n, x / n, y / n, z / n
            if t > 0 and sign[m] * (w * out[t - 1, m, 0] + x * out[t - 1, m, 1] + y * out[t - 1, m, 2]
                                    + z * out[t - 1, m, 3]) < 0.0:  # = dot with the previous input's direction
                sign[m] = -sign[m]
            if sign[m] < 0.0:
                w, x, y, z = -w, -x, -y, -z
            out[t, m, 0] = w
            out[t, m, 1] = x
            out[t, m, 2] = y
            out[t, m, 3] = z


def normalize_continuous(q: np.ndarray) -> np.ndarray:
    """``_continuous(quat_normalize(q))`` of ``interprior.reference.schema`` for a numpy track (T, ..., 4)."""
    flat = np.ascontiguousarray(q.reshape(q.shape[0], -1, 4))
    out = np.empty_like(flat)
    normalize_continuous_kernel(flat, out)
    return out.reshape(q.shape)


@numba.njit(cache=True, fastmath=False, nogil=True)
def axis_angle_to_euler_xyz_kernel(aa, out):  # pragma: no cover - compiled
    """Intrinsic XYZ Euler angles (rad, ``R = Rx(a) Ry(b) Rz(c)``) of axis-angle rotations ``aa`` (N, 3) into
    ``out`` (N, 3): the exponential map of ``rotations.axis_angle_to_quat`` followed by the closed form of
    ``interprior.datasets.assemble.euler_xyz`` (gimbal lock: all of it in a, c = 0), in one pass."""
    for i in range(aa.shape[0]):
        ax, ay, az = aa[i, 0], aa[i, 1], aa[i, 2]
        angle = math.sqrt(ax * ax + ay * ay + az * az)
        half = 0.5 * angle
        k = 0.5 * (math.sin(half) / half if half != 0.0 else 1.0)
        w, x, y, z = math.cos(half), ax * k, ay * k, az * k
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
