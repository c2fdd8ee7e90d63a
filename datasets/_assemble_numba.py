"""Compiled kernels (numba) behind :mod:`interprior.datasets.assemble` and the InterMimic object pose, written to
give the same bits as the numpy code they replace (tests compare them with ``np.array_equal`` on the bytes).

* :func:`object_track` — ``schema.object_from_poses`` of a short track (T < 1024 frames, where that function runs
  its numpy path: every InterMimic ``.pt`` file, ~150 frames), in two compiled passes around one numpy
  ``arctan2`` (numpy's SIMD atan2 is what the numpy path calls; numba's ``math.atan2`` is libm, an ulp apart).
  The ~40 small numpy calls of the numpy path cost ~0.1-0.2 ms per file.
* :func:`rotate_offset` — ``pos + rotations.quat_rotate(quat, c)`` for one body-frame offset ``c``.
* :func:`positions_f32` — ``(body_pos + shift).astype(float32)`` and its backward-difference velocity in one pass
  (``make_sequence``'s float32 positions with the floor shift folded in: a broadcast ``+=`` of a (3,) vector over a
  (T, 52, 3) track runs numpy's inner loop three elements at a time, ~1 ms per 3000 frames).

The operation order of each numpy expression is kept exactly (sums left to right, as numpy reduces a 3- or 4-long
last axis; ``fastmath`` off, so no fused multiply-adds). Quaternions wxyz, positions m, velocities per second.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_EPS = 1e-8  # rotations._EPS: norms at or below it are left alone by quat_normalize


@numba.njit(cache=True, fastmath=False, nogil=True)
def _object_pass1(pos, quat, fps, q_out, lin_out, vec, nw):  # pragma: no cover - compiled
    """Unit sign-continuous quaternions (``schema._continuous(rotations.quat_normalize(q))``) into ``q_out`` (T, 4)
    float64, the linear velocity into ``lin_out`` (T, 3) float64, and for frames t >= 1 the delta quaternion
    ``q_t * conj(q_{t-1})`` in the hemisphere w >= 0: its vector part into ``vec`` (T, 3) and its vector norm and w
    into ``nw`` (2, T) (row 0 unused)."""
    T = quat.shape[0]
    sign = 1.0
    for t in range(T):
        w, x, y, z = quat[t, 0], quat[t, 1], quat[t, 2], quat[t, 3]
        n = math.sqrt(w * w + x * x + y * y + z * z)
        d = n if n > _EPS else 1.0
        w, x, y, z = w / d, x / d, y / d, z / d
        if t > 0:
            # _continuous: the dot of consecutive *normalised inputs* (before flipping) decides a flip
            pw, px, py, pz = q_out[t - 1, 0] * sign, q_out[t - 1, 1] * sign, q_out[t - 1, 2] * sign, \
                q_out[t - 1, 3] * sign  # the previous normalised input (sign is +-1: exact)
            if w * pw + x * px + y * py + z * pz < 0.0:
                sign = -sign
        q_out[t, 0], q_out[t, 1], q_out[t, 2], q_out[t, 3] = w * sign, x * sign, y * sign, z * sign
    for t in range(1, T):
        for k in range(3):
            lin_out[t, k] = (pos[t, k] - pos[t - 1, k]) * fps
        # rotations.quat_mul(q[t], quat_conjugate(q[t - 1])), then quat_standardize
        aw, ax, ay, az = q_out[t, 0], q_out[t, 1], q_out[t, 2], q_out[t, 3]
        bw, bx, by, bz = q_out[t - 1, 0], -q_out[t - 1, 1], -q_out[t - 1, 2], -q_out[t - 1, 3]
        w = aw * bw - ax * bx - ay * by - az * bz
        x = aw * bx + ax * bw + ay * bz - az * by
        y = aw * by - ax * bz + ay * bw + az * bx
        z = aw * bz + ax * by - ay * bx + az * bw
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        vec[t, 0], vec[t, 1], vec[t, 2] = x, y, z
        nw[0, t] = math.sqrt(x * x + y * y + z * z)
        nw[1, t] = w
    for k in range(3):
        lin_out[0, k] = lin_out[1, k]


@numba.njit(cache=True, fastmath=False, nogil=True)
def _object_pass2(vec, nw, theta, fps, ang_out):  # pragma: no cover - compiled
    """``rotations.quat_to_axis_angle`` of the delta quaternions times ``fps`` into ``ang_out`` (T, 3): angle
    ``2 atan2(n, w)`` (``theta`` = numpy's atan2), ``v * (angle / n)`` or ``v * (2 / max(w, 1e-12))`` for
    ``n < 1e-7``, then ``* fps``; frame 0 copies frame 1."""
    T = vec.shape[0]
    for t in range(1, T):
        n, w = nw[0, t], nw[1, t]
        if n < 1e-7:
            s = 2.0 / max(w, 1e-12)
        else:
            s = (2.0 * theta[t]) / n
        for k in range(3):
            ang_out[t, k] = (vec[t, k] * s) * fps
    for k in range(3):
        ang_out[0, k] = ang_out[1, k]


def object_track(pos: np.ndarray, quat: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                          np.ndarray]:
    """``(pos, quat, lin_vel, ang_vel)`` float32 of ``schema.object_from_poses(pos, quat, fps)``'s numpy path for
    world poses ``pos`` (T, 3) m / ``quat`` (T, 4) wxyz with 2 <= T (m/s, rad/s); the same bits."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    quat = np.ascontiguousarray(quat, dtype=np.float64)
    T = pos.shape[0]
    if pos.shape != (T, 3) or quat.shape != (T, 4) or T < 2:
        raise ValueError(f"expected pos (T, 3) and quat (T, 4) with T >= 2, got {pos.shape} {quat.shape}")
    q, lin, vec, ang = np.empty((T, 4)), np.empty((T, 3)), np.empty((T, 3)), np.empty((T, 3))
    nw = np.ones((2, T))
    _object_pass1(pos, quat, float(fps), q, lin, vec, nw)
    theta = np.arctan2(nw[0], nw[1])
    _object_pass2(vec, nw, theta, float(fps), ang)
    return pos.astype(np.float32), q.astype(np.float32), lin.astype(np.float32), ang.astype(np.float32)


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def quat_rotate(w, ux, uy, uz, vx, vy, vz):  # pragma: no cover - compiled
    """``rotations.quat_rotate`` of v by (w, u) in its numpy order: ``t = 2 (u x v)``, ``(v + w t) + u x t``
    (float64: the same bits as the numpy expression)."""
    tx = 2.0 * (uy * vz - uz * vy)
    ty = 2.0 * (uz * vx - ux * vz)
    tz = 2.0 * (ux * vy - uy * vx)
    return ((vx + w * tx) + (uy * tz - uz * ty), (vy + w * ty) + (uz * tx - ux * tz),
            (vz + w * tz) + (ux * ty - uy * tx))


@numba.njit(cache=True, fastmath=False, nogil=True)
def _rotate_offset_kernel(pos, quat, c, out):  # pragma: no cover - compiled
    """``out[t] = pos[t] + quat_rotate(quat[t], c)``."""
    for i in range(pos.shape[0]):
        rx, ry, rz = quat_rotate(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3], c[0], c[1], c[2])
        out[i, 0] = pos[i, 0] + rx
        out[i, 1] = pos[i, 1] + ry
        out[i, 2] = pos[i, 2] + rz


def rotate_offset(pos: np.ndarray, quat: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``pos + rotations.quat_rotate(quat, c)`` (float64, the same bits) for positions ``pos`` (T, 3) m, unit wxyz
    ``quat`` (T, 4) and one offset ``c`` (3,) m in the rotated frame."""
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    quat = np.ascontiguousarray(quat, dtype=np.float64)
    c = np.ascontiguousarray(c, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or quat.shape != (pos.shape[0], 4) or c.shape != (3,):
        raise ValueError(f"expected pos (T, 3), quat (T, 4), c (3,), got {pos.shape} {quat.shape} {c.shape}")
    out = np.empty_like(pos)
    _rotate_offset_kernel(pos, quat, c, out)
    return out


@numba.njit(cache=True, fastmath=False, nogil=True)
def _positions_kernel(p, shift, fps, out, vel):  # pragma: no cover - compiled
    """``out = float32(p + shift[k])`` for tracks ``p`` (T, M, 3) float64 (``shift`` (3,) float64), or
    ``float32(p)`` when ``shift`` is empty (float32 or float64 ``p``), and ``vel = (out[t] - out[t-1]) * fps`` in
    float32 (``fps`` float32), frame 0 copying frame 1 (zeros for one frame)."""
    T, M = p.shape[0], p.shape[1]
    if shift.shape[0] == 3:
        for t in range(T):
            for m in range(M):
                for k in range(3):
                    out[t, m, k] = np.float32(p[t, m, k] + shift[k])
    else:
        for t in range(T):
            for m in range(M):
                for k in range(3):
                    out[t, m, k] = np.float32(p[t, m, k])
    for t in range(1, T):
        for m in range(M):
            for k in range(3):
                vel[t, m, k] = (out[t, m, k] - out[t - 1, m, k]) * fps
    if T > 1:
        vel[0] = vel[1]
    else:
        vel[:] = 0.0


def positions_f32(body_pos: np.ndarray, fps: float, shift: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(pos32, lin_vel32)`` of world positions ``body_pos`` (T, M, 3) m: ``body_pos + shift`` (float64; ``shift``
    (3,) m, e.g. the floor shift) rounded to float32 once, or ``body_pos`` rounded as it is (None), and
    ``rotations.linear_velocity(pos32, fps)`` in float32 (m/s) — the same bits as those numpy steps (adding a
    ``+0.0`` component turns -0.0 into +0.0 there as here)."""
    p = np.asarray(body_pos)
    if p.ndim != 3 or p.shape[2] != 3 or p.dtype not in (np.float32, np.float64):
        raise ValueError(f"expected a float (T, M, 3) track, got {p.dtype} {p.shape}")
    if shift is None:
        d = np.empty(0)
    else:
        p, d = p.astype(np.float64, copy=False), np.asarray(shift, dtype=np.float64).reshape(3)
    p = np.ascontiguousarray(p)
    out = np.empty(p.shape, dtype=np.float32)
    vel = np.empty(p.shape, dtype=np.float32)
    _positions_kernel(p, d, np.float32(fps), out, vel)
    return out, vel
