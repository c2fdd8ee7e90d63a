"""Fused one-pass numba kernels behind the sim's tracking reward and terminations (CPU, float32).

:func:`tracking_kernel` gives :func:`interprior.sim.rewards.tracking_reward` its tracking errors and contact-graph
errors, :func:`termination_kernel` gives :func:`interprior.sim.terminations.compute_terminations` its distances and
contact criteria, each in one pass over (env, body).  Both read the reference **by frame index** from a reference
library (``ref`` arrays with leading dim F, ``ridx`` (N,) frames), so the env does not gather an (N,) reference state
and its labels each step; a gathered (N,) reference is the library with ``ridx = arange(N)``.  The torch code of
those functions stays the reference and the fallback (tested equal); conventions as in
:mod:`interprior.sim._fused_numba` (float32 in the torch expression order, no fastmath, cached on disk).
The kernels do not bounds-check: the callers check shapes and that ``ridx`` lies in [0, F).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from interprior.sim._fused_numba import (
    _F0,
    _F1,
    _F2,
    _STATE,
    _STATE_C,
    _atan2_pos,
    _atan2_pos_bf,
    _qmul,
)

#: Rows of :func:`tracking_kernel`'s output: the keys of :func:`interprior.sim.rewards.tracking_errors`, then those
#: of :func:`interprior.sim.rewards.contact_errors` (prefixed ``contact_``).
TRACK_KEYS = ("body_pos", "key_body_pos", "body_rot", "body_lin_vel", "body_ang_vel", "obj_pos", "obj_rot",
              "interaction")
CONTACT_KEYS = ("contact_hand", "contact_other", "contact_all")
#: Rows of :func:`termination_kernel`'s output.
TERM_KEYS = ("body_error", "object_error", "mean_dist_sim", "mean_dist_ref", "missing_hand_contact",
             "ref_in_contact")
_HALF = np.float32(0.5)
_TRACK_TAIL = "int64[::1], float32[:, :], boolean, float32[::1], float32[:, ::1]"
_TERM_TAIL = "int64[::1], float32[:, :], float32[::1], boolean[:, ::1], float32[:, ::1]"
# any-layout states, and C-order ones (numba dispatches C-contiguous inputs there: constant strides)
_TRACK_SIGS = [f"void({st}, {st}, {_TRACK_TAIL})" for st in (_STATE_C, _STATE)]
_TERM_SIGS = [f"void({st}, {st}, {_TERM_TAIL})" for st in (_STATE_C, _STATE)]


@numba.njit(inline="always")
def _angle_between(aw, ax, ay, az, bw, bx, by, bz):  # pragma: no cover - compiled
    """``rotations.quat_angle_between(a, b)`` = angle of ``conj(a) * b``: ``2 atan2(|v|, |w|)`` in [0, pi]."""
    w, x, y, z = _qmul(aw, -ax, -ay, -az, bw, bx, by, bz)
    vn = math.sqrt(x * x + y * y + z * z)
    w = abs(w)
    if vn == _F0 and w == _F0:  # atan2(0, 0) = 0, as torch
        return _F0
    return _F2 * _atan2_pos(vn, w)


@numba.njit(inline="always")
def _angle_between_bf(aw, ax, ay, az, bw, bx, by, bz):  # pragma: no cover - compiled
    """:func:`_angle_between` branch-free (every ``if`` a select, each lane computing exactly its branch's
    expression, :func:`_fused_numba._atan2_pos_bf`): the same bits, and a loop over bodies of it vectorises."""
    w, x, y, z = _qmul(aw, -ax, -ay, -az, bw, bx, by, bz)
    vn = math.sqrt(x * x + y * y + z * z)
    w = abs(w)
    zero = (vn == _F0) & (w == _F0)
    return _F0 if zero else _F2 * _atan2_pos_bf(vn, w)


@numba.njit(_TRACK_SIGS, cache=True, fastmath=False, nogil=True, error_model="numpy")
def tracking_kernel(bp, bq, bl, ba, op, oq, ol, oa, bv, bd, bc,
                    rbp, rbq, rbl, rba, rop, roq, rol, roa, rbv, rbd, rbc,
                    ridx, labels, has_labels, hand, out):  # pragma: no cover - compiled
    """Tracking errors of N simulated states against library frames ``ridx`` (both world frame,
    :class:`HoiState` field order, float32 any strides; library leading dim F) into ``out`` (11, N) float32, rows
    :data:`TRACK_KEYS` + :data:`CONTACT_KEYS`: mean over bodies of the squared body distance (m^2), of the distance
    (m), of the squared geodesic angle (rad^2), of the squared linear / angular velocity error (m^2/s^2, rad^2/s^2);
    the object's squared position error (m^2) and squared angle (rad^2); the mean squared body->object vector error
    (m^2); with ``has_labels``, the contact errors of ``rewards.contact_errors`` from ``labels`` (F, B) in {-1, 0, 1}
    at the same frames and ``hand`` (B,) 0/1 (rows left unwritten otherwise).  Means = sum / B, as torch."""
    n_env, nb = bp.shape[0], bp.shape[1]
    fb = np.float32(nb)
    qa = np.zeros((4, nb), np.float32)  # the body quaternions, structure of arrays (the angle loop vectorises)
    qb = np.zeros((4, nb), np.float32)
    ang = np.zeros(nb, np.float32)
    for n in range(n_env):
        f = ridx[n]
        for b in range(nb):
            for q in range(4):
                qa[q, b] = bq[n, b, q]
                qb[q, b] = rbq[f, b, q]
        for b in range(nb):
            ang[b] = _angle_between_bf(qa[0, b], qa[1, b], qa[2, b], qa[3, b], qb[0, b], qb[1, b], qb[2, b], qb[3, b])
        sp, sk, sr, sl, sa, si = _F0, _F0, _F0, _F0, _F0, _F0
        eh, kh, eo, ko = _F0, _F0, _F0, _F0
        for b in range(nb):
            x, y, z = bp[n, b, 0] - rbp[f, b, 0], bp[n, b, 1] - rbp[f, b, 1], bp[n, b, 2] - rbp[f, b, 2]
            dp = math.sqrt(x * x + y * y + z * z)
            sp += dp * dp
            sk += dp
            r = ang[b]
            sr += r * r
            x, y, z = bl[n, b, 0] - rbl[f, b, 0], bl[n, b, 1] - rbl[f, b, 1], bl[n, b, 2] - rbl[f, b, 2]
            sl += x * x + y * y + z * z
            x, y, z = ba[n, b, 0] - rba[f, b, 0], ba[n, b, 1] - rba[f, b, 1], ba[n, b, 2] - rba[f, b, 2]
            sa += x * x + y * y + z * z
            x, y, z = bv[n, b, 0] - rbv[f, b, 0], bv[n, b, 1] - rbv[f, b, 1], bv[n, b, 2] - rbv[f, b, 2]
            si += x * x + y * y + z * z
            if has_labels:
                lab = labels[f, b]
                known = _F1 if lab != _F0 else _F0
                err = abs(bc[n, b] - (_F1 if lab > _F0 else _F0)) * known
                eh += err * hand[b]
                kh += known * hand[b]
                eo += err * (_F1 - hand[b])
                ko += known * (_F1 - hand[b])
        out[0, n], out[1, n], out[2, n] = sp / fb, sk / fb, sr / fb
        out[3, n], out[4, n], out[7, n] = sl / fb, sa / fb, si / fb
        x, y, z = op[n, 0] - rop[f, 0], op[n, 1] - rop[f, 1], op[n, 2] - rop[f, 2]
        out[5, n] = x * x + y * y + z * z
        r = _angle_between(oq[n, 0], oq[n, 1], oq[n, 2], oq[n, 3], roq[f, 0], roq[f, 1], roq[f, 2], roq[f, 3])
        out[6, n] = r * r
        if has_labels:  # sums of 0/1 terms: exact, whatever the summation order
            out[8, n] = eh / max(kh, _F1)
            out[9, n] = eo / max(ko, _F1)
            out[10, n] = (eh + eo) / max(kh + ko, _F1)


@numba.njit(_TERM_SIGS, cache=True, fastmath=False, nogil=True, error_model="numpy")
def termination_kernel(bp, bq, bl, ba, op, oq, ol, oa, bv, bd, bc,
                       rbp, rbq, rbl, rba, rop, roq, rol, roa, rbv, rbd, rbc,
                       ridx, labels, key, hands, out):  # pragma: no cover - compiled
    """What :func:`interprior.sim.terminations.compute_terminations` thresholds, into ``out`` (6, N), rows
    :data:`TERM_KEYS`: key-body mean position error (m; ``key`` (B,) float32 0/1 weights, divided by
    max(sum key, 1)), object position error (m), mean |body->object vector| of the simulated and of the reference
    state (m, unclamped), 1 where some hand of ``hands`` (H, B) bool has a reference contact (``labels`` (F, B) > 0
    at frame ``ridx``) but none of its bodies touches the object (sim contact > 0.5), 1 where the reference has any
    body in contact.  States as :func:`tracking_kernel`."""
    n_env, nb, nh = bp.shape[0], bp.shape[1], hands.shape[0]
    fb = np.float32(nb)
    kn = _F0
    for b in range(nb):
        kn += key[b]
    kn = max(kn, _F1)
    for n in range(n_env):
        f = ridx[n]
        se, ds, dr = _F0, _F0, _F0
        for b in range(nb):
            x, y, z = bp[n, b, 0] - rbp[f, b, 0], bp[n, b, 1] - rbp[f, b, 1], bp[n, b, 2] - rbp[f, b, 2]
            se += math.sqrt(x * x + y * y + z * z) * key[b]
            x, y, z = bv[n, b, 0], bv[n, b, 1], bv[n, b, 2]
            ds += math.sqrt(x * x + y * y + z * z)
            x, y, z = rbv[f, b, 0], rbv[f, b, 1], rbv[f, b, 2]
            dr += math.sqrt(x * x + y * y + z * z)
        x, y, z = op[n, 0] - rop[f, 0], op[n, 1] - rop[f, 1], op[n, 2] - rop[f, 2]
        out[0, n], out[1, n] = se / kn, math.sqrt(x * x + y * y + z * z)
        out[2, n], out[3, n] = ds / fb, dr / fb
        missing, any_ref = False, False
        for b in range(nb):
            any_ref |= labels[f, b] > _F0
        for h in range(nh):
            want, have = False, False
            for b in range(nb):
                if hands[h, b]:
                    want |= labels[f, b] > _F0
                    have |= bc[n, b] > _HALF
            missing |= want and not have
        out[4, n] = _F1 if missing else _F0
        out[5, n] = _F1 if any_ref else _F0


_HAND_SIG = "void(float32[:, :, :], int64[:, ::1], int64[:, :], float32[:, :], float32, float32, float32[::1])"
_EPS_TIP = np.float32(1e-6)


@numba.njit(_HAND_SIG, cache=True, fastmath=False, nogil=True, error_model="numpy")
def hand_kernel(bv, tips, frames, labels, w_max, sigma, out):  # pragma: no cover - compiled
    """The hand reward of :func:`interprior.sim.rewards.library_hand_reward` into ``out`` (N,) float32.

    ``bv`` (N, B, 3) body->object vectors (m, any strides); ``tips`` (H, T) body indices of each hand's fingertips,
    thumb first; ``frames`` (N, K) library frames whose ``labels`` (F, B) mark a hand active (any of its tips > 0);
    ``w_max``, ``sigma`` (m) as :func:`interprior.sim.rewards.hand_reward`, whose torch expression order this
    follows (bearing ``u = -v / max(|v|, 1e-6)``, ``e_h = 1 - mean_j (1 - u_T . u_j) / 2``,
    ``r_h = exp(-w_max exp(-|v_T| / sigma) [active] e_h)``, product over hands)."""
    n_env, nh, nt, nk = bv.shape[0], tips.shape[0], tips.shape[1], frames.shape[1]
    fs = np.float32(nt - 1)
    for n in range(n_env):
        r = _F1
        for h in range(nh):
            active = False
            for k in range(nk):
                f = frames[n, k]
                for j in range(nt):
                    active |= labels[f, tips[h, j]] > _F0
            t = tips[h, 0]
            x, y, z = bv[n, t, 0], bv[n, t, 1], bv[n, t, 2]
            dt = math.sqrt(x * x + y * y + z * z)
            d = max(dt, _EPS_TIP)
            ux, uy, uz = -x / d, -y / d, -z / d
            s = _F0
            for j in range(1, nt):
                b = tips[h, j]
                x, y, z = bv[n, b, 0], bv[n, b, 1], bv[n, b, 2]
                d = max(math.sqrt(x * x + y * y + z * z), _EPS_TIP)
                s += (_F1 - (ux * (-x / d) + uy * (-y / d) + uz * (-z / d))) / _F2
            e_h = _F1 - s / fs
            w_h = w_max * math.exp(-dt / sigma) * (_F1 if active else _F0)
            r *= math.exp(-w_h * e_h)
        out[n] = r
