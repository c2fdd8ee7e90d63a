"""Fused one-pass numba kernels behind the sim's x_t observation and goal tokens (CPU, float32).

Each kernel walks (env, goal, body) once and writes straight into preallocated output rows, instead of the
~60 intermediate (N, G, B, .) tensors of the eager torch code (the goal kernel runs its body log maps first, in
vectorised blocks of 16 bodies).  The reward-side kernels live in :mod:`interprior.sim._fused_reward`.  The torch functions stay the reference
implementation and the fallback (GPU tensors, no numba, other dtypes): every kernel here must equal them
(``tests/test_sim_fused.py`` compares both on random states for all task masks).  To follow the torch rounding
closely all arithmetic is float32 in the torch expression order (constants below are float32; a Python float
literal would promote the expression to float64); no fastmath, so no FMA contraction.

Layouts (``B`` bodies, ``G`` goals):
  * x_t row (20 B + 15,): :data:`interprior.sim.observations.OBS_LAYOUT` order.
  * goal token (19 B + 14,): :func:`interprior.sim.goals.flatten_goals` order
    ``[human B x 12 | object 12 | interaction B x 5 | mask_human B | mask_object 1 | mask_interaction B | offset 1]``.

State arrays come in :class:`interprior.sim.state.HoiState` field order (``observations.state_arrays``).
Imported lazily (:func:`interprior.sim.observations.fused_kernels`); quaternions are wxyz.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_EPS_VN = np.float32(1e-7)
_EPS_W = np.float32(1e-12)
_PI_2 = np.float32(math.pi / 2)
_PI_4 = np.float32(math.pi / 4)
_TAN_PI_8 = np.float32(0.41421356237309503)
# Cephes atanf minimax polynomial on |t| <= tan(pi / 8) (relative error ~2e-7)
_A0, _A1 = np.float32(8.05374449538e-2), np.float32(-1.38776856032e-1)
_A2, _A3 = np.float32(1.99777106478e-1), np.float32(-3.33329491539e-1)

# Explicit signatures with any-layout ("A") arrays: the state's fields are often strided views (slices of the
# backend's (N, B + 1, .) arrays, transposed SDF results) and the reference library can be large, so the kernels
# read them in place instead of copying them to C order each step.  Compiled once (cached on disk).
_F2A, _F3A = "float32[:, :]", "float32[:, :, :]"
_STATE = ", ".join([_F3A] * 4 + [_F2A] * 4 + [_F3A, _F2A, _F2A])

_GOAL_TAIL = ("int64[:, :], boolean[:, :, :], boolean[:, :, :], boolean[:, :], int64[:, :], float32[:, :, ::1], "
              "float32[:, :, ::1], uint16[:, :, ::1], uint16[:, :, ::1], boolean, boolean")
_GOAL_SIG = f"void({_STATE}, {_STATE}, {_GOAL_TAIL})"
# ... and a C-order specialisation of the same kernel (numba dispatches C-contiguous inputs to it): the library's
# and the fused state read's fields are C-contiguous, and constant strides save ~0.5 us per humanoid env-step
_STATE_C = ", ".join(["float32[:, :, ::1]"] * 4 + ["float32[:, ::1]"] * 4 + ["float32[:, :, ::1]", "float32[:, ::1]",
                                                                             "float32[:, ::1]"])
_GOAL_SIG_C = f"void({_STATE_C}, {_STATE_C}, {_GOAL_TAIL})"
_OBS_SIGS = [f"void({_STATE_C}, float32[:, ::1])", f"void({_STATE}, float32[:, ::1])"]
# bfloat16 rounding of float32 bits (c10::BFloat16's round-to-nearest-even; NaN -> the quiet NaN 0x7FC0)
_U16, _U_BIAS, _U_ABS, _U_INF, _BF16_NAN = np.uint32(16), np.uint32(0x7FFF), np.uint32(0x7FFFFFFF), np.uint32(
    0x7F800000), np.uint16(0x7FC0)
_U1 = np.uint32(1)
_BF16_ONE = np.uint16(0x3F80)


@numba.njit(inline="always")
def _rotate(w, x, y, z, vx, vy, vz):  # pragma: no cover - compiled
    """``rotations.quat_rotate``: v + w t + u x t with t = 2 u x v (u = (x, y, z))."""
    tx = _F2 * (y * vz - z * vy)
    ty = _F2 * (z * vx - x * vz)
    tz = _F2 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx))


@numba.njit(inline="always")
def _heading(w, x, y, z):  # pragma: no cover - compiled
    """cos and sin of ``rotations.heading_angle`` (yaw of the rotated +x axis)."""
    yaw = math.atan2(_F2 * (x * y + w * z), _F1 - _F2 * (y * y + z * z))
    return math.cos(yaw), math.sin(yaw)


@numba.njit(inline="always")
def _atan_unit(t):  # pragma: no cover - compiled
    """atan(t) for t in [0, 1] (Cephes atanf: one range reduction at tan(pi / 8), then a degree-9 odd polynomial)."""
    y = _F0
    if t > _TAN_PI_8:
        y = _PI_4
        t = (t - _F1) / (t + _F1)
    z = t * t
    return y + ((((_A0 * z + _A1) * z + _A2) * z + _A3) * z * t + t)


@numba.njit(inline="always")
def _atan2_pos(a, b):  # pragma: no cover - compiled
    """atan2(a, b) for a >= 0, b >= 0, not both 0: in [0, pi / 2].  libm's atan2f was ~40 % of the goal kernel
    (it is not inlined or vectorised); this stays within 1e-6 of torch's atan2 (tested through the kernels)."""
    if a <= b:
        return _atan_unit(a / b)
    return _PI_2 - _atan_unit(b / a)


@numba.njit(inline="always")
def _atan2_pos_bf(a, b):  # pragma: no cover - compiled
    """:func:`_atan2_pos` branch-free (every ``if`` a select, each lane computing exactly its branch's expression),
    so a loop over bodies of it vectorises; the same bits."""
    le = a <= b
    t = a / b if le else b / a
    big = t > _TAN_PI_8
    u = (t - _F1) / (t + _F1)
    t = u if big else t
    zz = t * t
    at = (_PI_4 if big else _F0) + ((((_A0 * zz + _A1) * zz + _A2) * zz + _A3) * zz * t + t)
    return at if le else _PI_2 - at


@numba.njit(inline="always")
def _qmul(aw, ax, ay, az, bw, bx, by, bz):  # pragma: no cover - compiled
    """Hamilton product ``a * b`` of wxyz quaternions given as scalars (``rotations.quat_mul``)."""
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@numba.njit(inline="always")
def _log_rel(aw, ax, ay, az, bw, bx, by, bz):  # pragma: no cover - compiled
    """``quat_to_axis_angle(quat_mul(a, quat_conjugate(b)))`` (axis * angle, rad, angle in [0, pi]).

    Branch-free (every ``if`` is a select; :func:`_atan2_pos_bf`), so that the goal kernel's loop over a block of
    bodies vectorises; each lane computes exactly the expression of its branch."""
    w, x, y, z = _qmul(aw, ax, ay, az, bw, -bx, -by, -bz)
    neg = w < _F0
    w = -w if neg else w
    x = -x if neg else x
    y = -y if neg else y
    z = -z if neg else z
    vn = math.sqrt(x * x + y * y + z * z)
    ang = _atan2_pos_bf(vn, w)  # w >= 0
    s = _F2 / max(w, _EPS_W) if vn < _EPS_VN else _F2 * ang / vn
    return x * s, y * s, z * s


@numba.njit(_OBS_SIGS, cache=True, fastmath=False, nogil=True, error_model="numpy")
def observation_kernel(bp, bq, bl, ba, op, oq, ol, oa, bv, bd, bc, out):  # pragma: no cover - compiled
    """x_t (paper Sec. 3.1) of N world-frame states into ``out`` (N, 20 B + 15) float32.

    Inputs (float32, any strides): bp, bl, ba, bv (N, B, 3) body positions m / velocities m/s, rad/s / nearest
    object vectors m; bq (N, B, 4) wxyz; op, ol, oa (N, 3); oq (N, 4); bd, bc (N, B) signed distance m, contact.
    Output as :func:`interprior.sim.observations.compute_observation` flattened: heading frame of body 0.
    """
    n_env, nb = bp.shape[0], bp.shape[1]
    o_rot, o_lin, o_ang, o_obj = 3 * nb, 9 * nb, 12 * nb, 15 * nb
    o_vec, o_dist, o_con = 15 * nb + 15, 18 * nb + 15, 19 * nb + 15
    for n in range(n_env):
        row = out[n]
        c, s = _heading(bq[n, 0, 0], bq[n, 0, 1], bq[n, 0, 2], bq[n, 0, 3])
        rx, ry = bp[n, 0, 0], bp[n, 0, 1]
        for b in range(nb):
            x, y, z = bp[n, b, 0] - rx, bp[n, b, 1] - ry, bp[n, b, 2] - _F0
            row[3 * b] = c * x + s * y
            row[3 * b + 1] = c * y - s * x
            row[3 * b + 2] = z
            w, qx, qy, qz = bq[n, b, 0], bq[n, b, 1], bq[n, b, 2], bq[n, b, 3]
            x, y, z = _rotate(w, qx, qy, qz, _F1, _F0, _F0)
            k = o_rot + 6 * b
            row[k] = c * x + s * y
            row[k + 1] = c * y - s * x
            row[k + 2] = z
            x, y, z = _rotate(w, qx, qy, qz, _F0, _F0, _F1)
            row[k + 3] = c * x + s * y
            row[k + 4] = c * y - s * x
            row[k + 5] = z
            x, y = bl[n, b, 0], bl[n, b, 1]
            row[o_lin + 3 * b] = c * x + s * y
            row[o_lin + 3 * b + 1] = c * y - s * x
            row[o_lin + 3 * b + 2] = bl[n, b, 2]
            x, y = ba[n, b, 0], ba[n, b, 1]
            row[o_ang + 3 * b] = c * x + s * y
            row[o_ang + 3 * b + 1] = c * y - s * x
            row[o_ang + 3 * b + 2] = ba[n, b, 2]
            x, y = bv[n, b, 0], bv[n, b, 1]
            row[o_vec + 3 * b] = c * x + s * y
            row[o_vec + 3 * b + 1] = c * y - s * x
            row[o_vec + 3 * b + 2] = bv[n, b, 2]
            row[o_dist + b] = bd[n, b]
            row[o_con + b] = bc[n, b]
        x, y = op[n, 0] - rx, op[n, 1] - ry
        row[o_obj] = c * x + s * y
        row[o_obj + 1] = c * y - s * x
        row[o_obj + 2] = op[n, 2] - _F0
        w, qx, qy, qz = oq[n, 0], oq[n, 1], oq[n, 2], oq[n, 3]
        x, y, z = _rotate(w, qx, qy, qz, _F1, _F0, _F0)
        row[o_obj + 3] = c * x + s * y
        row[o_obj + 4] = c * y - s * x
        row[o_obj + 5] = z
        x, y, z = _rotate(w, qx, qy, qz, _F0, _F0, _F1)
        row[o_obj + 6] = c * x + s * y
        row[o_obj + 7] = c * y - s * x
        row[o_obj + 8] = z
        x, y = ol[n, 0], ol[n, 1]
        row[o_obj + 9] = c * x + s * y
        row[o_obj + 10] = c * y - s * x
        row[o_obj + 11] = ol[n, 2]
        x, y = oa[n, 0], oa[n, 1]
        row[o_obj + 12] = c * x + s * y
        row[o_obj + 13] = c * y - s * x
        row[o_obj + 14] = oa[n, 2]


@numba.njit(inline="always")
def _put3(row, k, x, y, z, m):  # pragma: no cover - compiled
    row[k], row[k + 1], row[k + 2] = x * m, y * m, z * m


#: Bodies per block of the goal kernel's vectorised log-map pass (one AVX-512 register of float32).
_BLK = 16


@numba.njit(inline="always")
def _log_block(qr, qc, lg):  # pragma: no cover - compiled
    """Log map of one block: ``lg[c * _BLK + j]`` = component c of ``_log_rel(qr_j, qc_j)``, quaternion component
    c of lane j at ``q[c * _BLK + j]``.  Constant strides and one array per role: LLVM vectorises this loop."""
    for j in range(_BLK):
        x, y, z = _log_rel(qr[j], qr[_BLK + j], qr[2 * _BLK + j], qr[3 * _BLK + j],
                           qc[j], qc[_BLK + j], qc[2 * _BLK + j], qc[3 * _BLK + j])
        lg[j], lg[_BLK + j], lg[2 * _BLK + j] = x, y, z


@numba.njit(inline="always")
def _finite_row(fr, count):  # pragma: no cover - compiled
    """Whether the first ``count`` entries of ``fr`` are all finite."""
    ok = True
    for q in range(count):
        v = fr[q]
        ok &= v - v == _F0
    return ok


@numba.njit(inline="always")
def _copy_revealed(fr, mr, b, human, interaction, o_int):  # pragma: no cover - compiled
    """Copy body ``b``'s human residual (12 values) and interaction residual (5, from column ``o_int``) of the full
    token row ``fr`` into the masked row ``mr`` where revealed (float32 values or bfloat16 bits alike)."""
    if human:
        for q in range(12 * b, 12 * b + 12):
            mr[q] = fr[q]
    if interaction:
        for q in range(o_int + 5 * b, o_int + 5 * b + 5):
            mr[q] = fr[q]


@numba.njit(inline="always")
def _masked_row(fr, mr, mh, mi, mo, nb):  # pragma: no cover - compiled
    """The masked token ``mr`` from the full token ``fr`` (one (env, goal)): ``fr * mask`` per feature, masks
    ``mh`` / ``mi`` (B,) / ``mo`` bool.  A finite row (always, short of a NaN / inf state) is zero-filled and only
    the revealed bodies are copied (hidden entries +0.0; torch's ``x * 0`` gives -0.0 for negative x, which
    compares equal); a row with a NaN / inf entry is multiplied out, so hidden entries are NaN as in torch."""
    o_obj, o_int, o_mh, o_mo, o_mi, o_off = 12 * nb, 12 * nb + 12, 17 * nb + 12, 18 * nb + 12, 18 * nb + 13, 19 * nb + 13
    ok = _finite_row(fr, o_mh)
    if ok:
        for q in range(o_mh):
            mr[q] = _F0
    for b in range(nb):
        m = _F1 if mh[b] else _F0
        i = _F1 if mi[b] else _F0
        if not ok:
            for q in range(12 * b, 12 * b + 12):
                mr[q] = fr[q] * m
            for q in range(o_int + 5 * b, o_int + 5 * b + 5):
                mr[q] = fr[q] * i
        else:
            _copy_revealed(fr, mr, b, mh[b], mi[b], o_int)
        mr[o_mh + b], mr[o_mi + b] = m, i
    m = _F1 if mo else _F0
    if not ok or mo:
        for q in range(o_obj, o_obj + 12):
            mr[q] = fr[q] * m
    mr[o_mo], mr[o_off] = m, fr[o_off]


@numba.njit(inline="always")
def _to_bf16(src, dst):  # pragma: no cover - compiled
    """``dst[q]`` = bfloat16 bits of the float32 whose bits are ``src[q]`` (uint32 view of a float32 row): round to
    nearest even, as ``torch.Tensor.to(torch.bfloat16)``; NaN -> 0x7FC0.  Branch-free: LLVM vectorises it."""
    for q in range(src.shape[0]):
        u = src[q]
        r = np.uint16((u + ((u >> _U16) & _U1) + _U_BIAS) >> _U16)
        dst[q] = _BF16_NAN if (u & _U_ABS) > _U_INF else r


@numba.njit(inline="always")
def _masked_row16(fr, mr, mh, mi, mo, nb):  # pragma: no cover - compiled
    """:func:`_masked_row` on bfloat16 rows (uint16 bits) of a *finite* full row: zero-fill, copy the revealed
    bodies' bits, mask columns 1.0 / 0.0.  Equal to rounding the float32 masked row (round(x * 1) = round(x))."""
    o_obj, o_int, o_mh, o_mo, o_mi, o_off = 12 * nb, 12 * nb + 12, 17 * nb + 12, 18 * nb + 12, 18 * nb + 13, 19 * nb + 13
    z = np.uint16(0)
    for q in range(o_mh):
        mr[q] = z
    for b in range(nb):
        _copy_revealed(fr, mr, b, mh[b], mi[b], o_int)
        mr[o_mh + b] = _BF16_ONE if mh[b] else z
        mr[o_mi + b] = _BF16_ONE if mi[b] else z
    if mo:
        for q in range(o_obj, o_obj + 12):
            mr[q] = fr[q]
    mr[o_mo], mr[o_off] = _BF16_ONE if mo else z, fr[o_off]


@numba.njit([_GOAL_SIG_C, _GOAL_SIG], cache=True, fastmath=False, nogil=True, error_model="numpy")
def goal_kernel(bp, bq, bl, ba, op, oq, ol, oa, bv, bd, bc,
                rbp, rbq, rbl, rba, rop, roq, rol, roa, rbv, rbd, rbc,
                index, mask_h, mask_i, mask_o, offsets, goal, full, goal16, full16, masked,
                half):  # pragma: no cover - compiled
    """Masked and full goal tokens (N, G, 19 B + 14), gathering the goal frames from a reference library.

    Current state: as :func:`observation_kernel` (N, ...).  Library (prefix ``r``): the same fields with leading dim
    F (frames).  ``index`` (N, G) int64 frame of each goal; masks (N, G, B), (N, G, B), (N, G) bool (True =
    revealed); ``offsets`` (N, G) int64 frames; ``masked`` False skips the masked tokens (``goal`` is not written:
    with all-revealed masks it equals ``full``).  ``half`` False: float32 tokens into ``goal`` / ``full``;
    True: bfloat16 tokens (uint16 bits) into ``goal16`` / ``full16``, each the float32 token rounded to nearest
    even (the float32 row is built in an L1 scratch row, then rounded; the unused pair may be empty).  Equal to
    ``goal_tokens(goal_residual(lib[index], cur), masks, offsets)``: residuals Delta(y_goal, x_t) (differences;
    log map of q_goal q_cur^-1) in x_t's heading frame.

    Per (env, goal): the body log maps first, in blocks of ``_BLK`` bodies (quaternions copied into small
    structure-of-arrays scratch rows so the branch-free log map vectorises), then one scalar pass over the bodies
    writing the full token row, then the masked row from it (:func:`_masked_row`; bfloat16: :func:`_masked_row16`
    from the rounded full row, which equals rounding the float32 masked row when the row is finite).
    """
    n_env, n_goal, nb = index.shape[0], index.shape[1], bp.shape[1]
    o_obj, o_int = 12 * nb, 12 * nb + 12
    o_mh, o_mo, o_mi, o_off = 17 * nb + 12, 18 * nb + 12, 18 * nb + 13, 19 * nb + 13
    nblk = (nb + _BLK - 1) // _BLK
    qc = np.zeros((nblk, 4 * _BLK), np.float32)  # current body quaternions, per block (padding lanes stay 0)
    qr = np.zeros((nblk, 4 * _BLK), np.float32)  # goal-frame body quaternions
    lg = np.zeros((nblk, 3 * _BLK), np.float32)  # their log maps
    n_tok = 19 * nb + 14
    scr = np.zeros(n_tok, np.float32)  # bfloat16 outputs: the float32 full row, then rounded into full16
    scr_m = np.zeros(n_tok, np.float32)  # and a masked float32 row for a non-finite full row
    scr_u, scr_mu = scr.view(np.uint32), scr_m.view(np.uint32)
    for n in range(n_env):
        c, s = _heading(bq[n, 0, 0], bq[n, 0, 1], bq[n, 0, 2], bq[n, 0, 3])
        for b in range(nb):
            for q in range(4):
                qc[b // _BLK, q * _BLK + b % _BLK] = bq[n, b, q]
        for g in range(n_goal):
            f = index[n, g]
            fr = scr if half else full[n, g]
            for b in range(nb):
                for q in range(4):
                    qr[b // _BLK, q * _BLK + b % _BLK] = rbq[f, b, q]
            for k in range(nblk):
                _log_block(qr[k], qc[k], lg[k])
            for b in range(nb):
                # human: dpos, drot (log map), dlin_vel, dang_vel, each rotated into the heading frame
                x, y = rbp[f, b, 0] - bp[n, b, 0], rbp[f, b, 1] - bp[n, b, 1]
                p0, p1, p2 = c * x + s * y, c * y - s * x, rbp[f, b, 2] - bp[n, b, 2]
                k, j = b // _BLK, b % _BLK
                x, y, z = lg[k, j], lg[k, _BLK + j], lg[k, 2 * _BLK + j]
                r0, r1, r2 = c * x + s * y, c * y - s * x, z
                x, y = rbl[f, b, 0] - bl[n, b, 0], rbl[f, b, 1] - bl[n, b, 1]
                l0, l1, l2 = c * x + s * y, c * y - s * x, rbl[f, b, 2] - bl[n, b, 2]
                x, y = rba[f, b, 0] - ba[n, b, 0], rba[f, b, 1] - ba[n, b, 1]
                a0, a1, a2 = c * x + s * y, c * y - s * x, rba[f, b, 2] - ba[n, b, 2]
                # interaction: dvec (rotated), ddist, dcontact
                x, y = rbv[f, b, 0] - bv[n, b, 0], rbv[f, b, 1] - bv[n, b, 1]
                v0, v1, v2 = c * x + s * y, c * y - s * x, rbv[f, b, 2] - bv[n, b, 2]
                d, e = rbd[f, b] - bd[n, b], rbc[f, b] - bc[n, b]
                k, ki = 12 * b, o_int + 5 * b
                _put3(fr, k, p0, p1, p2, _F1)
                _put3(fr, k + 3, r0, r1, r2, _F1)
                _put3(fr, k + 6, l0, l1, l2, _F1)
                _put3(fr, k + 9, a0, a1, a2, _F1)
                _put3(fr, ki, v0, v1, v2, _F1)
                fr[ki + 3], fr[ki + 4] = d, e
                fr[o_mh + b], fr[o_mi + b] = _F1, _F1
            # object: the same four 3-vectors
            x, y = rop[f, 0] - op[n, 0], rop[f, 1] - op[n, 1]
            p0, p1, p2 = c * x + s * y, c * y - s * x, rop[f, 2] - op[n, 2]
            x, y, z = _log_rel(roq[f, 0], roq[f, 1], roq[f, 2], roq[f, 3], oq[n, 0], oq[n, 1], oq[n, 2], oq[n, 3])
            r0, r1, r2 = c * x + s * y, c * y - s * x, z
            x, y = rol[f, 0] - ol[n, 0], rol[f, 1] - ol[n, 1]
            l0, l1, l2 = c * x + s * y, c * y - s * x, rol[f, 2] - ol[n, 2]
            x, y = roa[f, 0] - oa[n, 0], roa[f, 1] - oa[n, 1]
            a0, a1, a2 = c * x + s * y, c * y - s * x, roa[f, 2] - oa[n, 2]
            _put3(fr, o_obj, p0, p1, p2, _F1)
            _put3(fr, o_obj + 3, r0, r1, r2, _F1)
            _put3(fr, o_obj + 6, l0, l1, l2, _F1)
            _put3(fr, o_obj + 9, a0, a1, a2, _F1)
            fr[o_mo], fr[o_off] = _F1, np.float32(offsets[n, g])
            if half:
                _to_bf16(scr_u, full16[n, g])
                if masked and _finite_row(scr, o_mh):
                    _masked_row16(full16[n, g], goal16[n, g], mask_h[n, g], mask_i[n, g], mask_o[n, g], nb)
                elif masked:  # NaN / inf entries: multiplied out in float32 (hidden entries NaN), then rounded
                    _masked_row(scr, scr_m, mask_h[n, g], mask_i[n, g], mask_o[n, g], nb)
                    _to_bf16(scr_mu, goal16[n, g])
            elif masked:
                _masked_row(fr, goal[n, g], mask_h[n, g], mask_i[n, g], mask_o[n, g], nb)
