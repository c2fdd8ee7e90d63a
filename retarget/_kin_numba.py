"""Compiled forward kinematics of a floating-base hinge tree (numba). Used by :mod:`interprior.retarget.kinematics`
(``forward(..., compiled=True)`` / ``points_world(..., compiled=True)``), the solver's hot path.

The same recursion as :func:`interprior.retarget.kinematics.forward` (root ``R_ref exp(rotvec)``, then per body
``p = p_parent + R_parent pos_b``, ``R = R_parent rot_b``, hinge axis/anchor in world, ``R <- R exp(q a)``), one
pass per frame in the inputs' float dtype with every body in registers instead of ~30 sequential batched torch ops per call.
:mod:`interprior.body_models._fk_numba` is the human (ball-joint, axis-angle, quaternion) kernel; a robot body has
a fixed frame rotation *and* a hinge, so it does not map onto that kernel without a per-frame rotation log.  The
root rotation vector goes through the shared exp map :func:`interprior.geometry._rotations_numba._exp_quat`.

Arrays: ``x (N, 6+D)`` [root pos m, rotvec rad, dofs rad]; ``root_ref (N,3,3)``; tree ``parent (B,)``, ``bpos (B,3)``
m, ``brot (B,3,3)``, ``axis (B,3)``, ``anchor (B,3)`` m, ``dof (B,)`` (-1 none); outputs ``pos (N,B,3)`` m,
``rot (N,B,3,3)``, ``axis_w (N,D,3)``, ``anchor_w (N,D,3)`` m, ``jr (N,3,3)`` right Jacobian of the rotvec.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from interprior.geometry._rotations_numba import _exp_quat


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _skew(K, x, y, z):  # pragma: no cover - compiled
    """``K`` (3, 3) <- the cross-product matrix [v]x of v = (x, y, z)."""
    K[0, 0], K[0, 1], K[0, 2] = 0.0, -z, y
    K[1, 0], K[1, 1], K[1, 2] = z, 0.0, -x
    K[2, 0], K[2, 1], K[2, 2] = -y, x, 0.0


@numba.njit(cache=True, fastmath=False, nogil=True)
def forward_kernel(x, root_ref, parent, bpos, brot, axis, anchor, dof, pos, rot, axis_w, anchor_w, jr):  # pragma: no cover
    N = x.shape[0]
    B = parent.shape[0]
    R = np.empty((3, 3))
    E = np.empty((3, 3))
    Kx = np.empty((3, 3))
    for f in range(N):
        vx = x[f, 3]
        vy = x[f, 4]
        vz = x[f, 5]
        w, qx, qy, qz = _exp_quat(vx, vy, vz)
        E[0, 0] = 1 - 2 * (qy * qy + qz * qz)
        E[0, 1] = 2 * (qx * qy - w * qz)
        E[0, 2] = 2 * (qx * qz + w * qy)
        E[1, 0] = 2 * (qx * qy + w * qz)
        E[1, 1] = 1 - 2 * (qx * qx + qz * qz)
        E[1, 2] = 2 * (qy * qz - w * qx)
        E[2, 0] = 2 * (qx * qz - w * qy)
        E[2, 1] = 2 * (qy * qz + w * qx)
        E[2, 2] = 1 - 2 * (qx * qx + qy * qy)
        # right Jacobian I - a [v]x + b [v]x^2 (small-angle series as in kinematics.right_jacobian)
        th2 = vx * vx + vy * vy + vz * vz
        th = math.sqrt(th2)
        if th < 1e-6:
            a = 0.5 - th2 / 24
            b = 1.0 / 6 - th2 / 120
        else:
            a = (1 - math.cos(th)) / th2
            b = (th - math.sin(th)) / (th2 * th)
        _skew(Kx, vx, vy, vz)
        for i in range(3):
            for j in range(3):
                k2 = Kx[i, 0] * Kx[0, j] + Kx[i, 1] * Kx[1, j] + Kx[i, 2] * Kx[2, j]
                jr[f, i, j] = (1.0 if i == j else 0.0) - a * Kx[i, j] + b * k2
        for bi in range(B):
            p = parent[bi]
            if p < 0:
                for i in range(3):
                    pos[f, bi, i] = x[f, i]
                    for j in range(3):
                        R[i, j] = root_ref[f, i, 0] * E[0, j] + root_ref[f, i, 1] * E[1, j] + root_ref[f, i, 2] * E[2, j]
            else:
                for i in range(3):
                    pos[f, bi, i] = pos[f, p, i] + rot[f, p, i, 0] * bpos[bi, 0] + rot[f, p, i, 1] * bpos[bi, 1] + \
                        rot[f, p, i, 2] * bpos[bi, 2]
                    for j in range(3):
                        R[i, j] = rot[f, p, i, 0] * brot[bi, 0, j] + rot[f, p, i, 1] * brot[bi, 1, j] + \
                            rot[f, p, i, 2] * brot[bi, 2, j]
            d = dof[bi]
            if d >= 0:
                ax = axis[bi, 0]
                ay = axis[bi, 1]
                az = axis[bi, 2]
                for i in range(3):
                    axis_w[f, d, i] = R[i, 0] * ax + R[i, 1] * ay + R[i, 2] * az
                    anchor_w[f, d, i] = pos[f, bi, i] + R[i, 0] * anchor[bi, 0] + R[i, 1] * anchor[bi, 1] + \
                        R[i, 2] * anchor[bi, 2]
                q = x[f, 6 + d]
                s = math.sin(q)
                c1 = 1.0 - math.cos(q)
                # Rodrigues I + s [a]x + (1 - cos) [a]x^2 for a unit axis
                _skew(Kx, ax, ay, az)
                for i in range(3):
                    for j in range(3):
                        k2 = Kx[i, 0] * Kx[0, j] + Kx[i, 1] * Kx[1, j] + Kx[i, 2] * Kx[2, j]
                        E[i, j] = (1.0 if i == j else 0.0) + s * Kx[i, j] + c1 * k2
                for i in range(3):
                    for j in range(3):
                        rot[f, bi, i, j] = R[i, 0] * E[0, j] + R[i, 1] * E[1, j] + R[i, 2] * E[2, j]
            else:
                for i in range(3):
                    for j in range(3):
                        rot[f, bi, i, j] = R[i, j]


@numba.njit(cache=True, fastmath=False, nogil=True)
def points_kernel(pos, rot, body, local, out):  # pragma: no cover
    """``out (N,K,3) = pos[:, body] + rot[:, body] @ local`` for points ``local (K,3)`` m on ``body (K,)``."""
    N = pos.shape[0]
    for f in range(N):
        for k in range(body.shape[0]):
            b = body[k]
            lx = local[k, 0]
            ly = local[k, 1]
            lz = local[k, 2]
            for i in range(3):
                out[f, k, i] = pos[f, b, i] + rot[f, b, i, 0] * lx + rot[f, b, i, 1] * ly + rot[f, b, i, 2] * lz


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _to_object(pc, obj_pos, obj_rot, f, k, out):  # pragma: no cover
    """``out = R_f' (pc[f,k] - o_f)``: the sample in the object frame."""
    dx = pc[f, k, 0] - obj_pos[f, 0]
    dy = pc[f, k, 1] - obj_pos[f, 1]
    dz = pc[f, k, 2] - obj_pos[f, 2]
    for j in range(3):
        out[j] = dx * obj_rot[f, 0, j] + dy * obj_rot[f, 1, j] + dz * obj_rot[f, 2, j]


@numba.njit(cache=True, fastmath=False, nogil=True)
def object_near_kernel(pc, obj_pos, obj_rot, box, reach, counts):  # pragma: no cover
    """Pass 1 of :func:`object_near_fill_kernel`: ``counts (T,)`` of the samples ``pc (T,P,3)`` m (world) whose
    object-frame position lies strictly inside the box ``box (T,2,3)`` m (low, high) grown by ``reach (P,)`` m."""
    T, P = pc.shape[0], pc.shape[1]
    q = np.empty(3)
    for f in range(T):
        c = 0
        for k in range(P):
            _to_object(pc, obj_pos, obj_rot, f, k, q)
            r = reach[k]
            if (box[f, 0, 0] - r < q[0] < box[f, 1, 0] + r and box[f, 0, 1] - r < q[1] < box[f, 1, 1] + r
                    and box[f, 0, 2] - r < q[2] < box[f, 1, 2] + r):
                c += 1
        counts[f] = c


@numba.njit(cache=True, fastmath=False, nogil=True)
def object_near_fill_kernel(pc, obj_pos, obj_rot, box, reach, offsets, frames, samples, local):  # pragma: no cover
    """Pass 2: the frame index, sample index and object-frame position ``local (M,3)`` m of every sample counted by
    :func:`object_near_kernel`, frame-major (``offsets (T,)`` = exclusive prefix sum of the counts)."""
    T, P = pc.shape[0], pc.shape[1]
    q = np.empty(3)
    for f in range(T):
        m = offsets[f]
        for k in range(P):
            _to_object(pc, obj_pos, obj_rot, f, k, q)
            r = reach[k]
            if (box[f, 0, 0] - r < q[0] < box[f, 1, 0] + r and box[f, 0, 1] - r < q[1] < box[f, 1, 1] + r
                    and box[f, 0, 2] - r < q[2] < box[f, 1, 2] + r):
                frames[m] = f
                samples[m] = k
                local[m, 0] = q[0]
                local[m, 1] = q[1]
                local[m, 2] = q[2]
                m += 1
