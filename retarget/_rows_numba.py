"""Compiled Gauss-Newton row kernels (numba). Imported lazily by :mod:`interprior.retarget.normal_eq`.

Each kernel takes the per-frame kinematic quantities of :func:`interprior.retarget.kinematics.forward` as
contiguous float32 arrays -- ``root_pos (T,3)`` m, ``W (T,3,3)`` = ``R_root J_r`` (columns: world axes of the
root rotation vector), ``axis_w (T,D,3)`` hinge axes and ``anchor_w (T,D,3)`` m hinge positions, all world -- and
the per-body dof chains of the tree (``chain (B,L)`` ascending dof indices moving body b, ``chain_len (B,)``).

The Jacobian of a point ``p`` on body ``b`` along a world direction ``n`` (one scalar row) is, per variable:
root translation ``n``; root rotation vector ``W' ((p - p_root) x n)``; hinge d in b's chain
``n . (a_d x (p - c_d))`` -- the same formulas as :func:`interprior.retarget.kinematics.normal_jacobian_rows`,
evaluated only on the ``6 + len(chain)`` non-zero columns, and accumulated straight into the upper triangle of
the frame's normal-equation block ``H[t] += J'J``, ``g[t] += J'r`` (no (M, 35) Jacobian, no packing, no batched
matmul over mostly-zero columns).  A row may carry a second point ``pb`` on body ``bb`` whose Jacobian is
subtracted (self-collision pairs); ``bb = -1`` means none.  Accumulation order is fixed (rows in the given
order), so results are deterministic.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _hinge_column(f, d, px, py, pz, axis_w, anchor_w):  # pragma: no cover - compiled
    """d p / d q_d of a world point (px, py, pz) m moved by hinge ``d`` of frame ``f``: ``a x (p - c)`` with the
    hinge's world axis ``a`` and anchor ``c`` (m)."""
    ax, ay, az = axis_w[f, d, 0], axis_w[f, d, 1], axis_w[f, d, 2]
    qx, qy, qz = px - anchor_w[f, d, 0], py - anchor_w[f, d, 1], pz - anchor_w[f, d, 2]
    return ay * qz - az * qy, az * qx - ax * qz, ax * qy - ay * qx


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _add_point(f, b, px, py, pz, nx, ny, nz, sign, root_pos, W, axis_w, anchor_w, chain, chain_len, val):
    """Add ``sign * n . d(p)/dx`` of point p on body b (frame f) into the dense row ``val (n,)``."""
    val[0] += sign * nx
    val[1] += sign * ny
    val[2] += sign * nz
    rx = px - root_pos[f, 0]
    ry = py - root_pos[f, 1]
    rz = pz - root_pos[f, 2]
    cx = ry * nz - rz * ny
    cy = rz * nx - rx * nz
    cz = rx * ny - ry * nx
    for k in range(3):
        val[3 + k] += sign * (W[f, 0, k] * cx + W[f, 1, k] * cy + W[f, 2, k] * cz)
    for i in range(chain_len[b]):
        d = chain[b, i]
        jx, jy, jz = _hinge_column(f, d, px, py, pz, axis_w, anchor_w)
        val[6 + d] += sign * (nx * jx + ny * jy + nz * jz)


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _fill(f, a, pax, pay, paz, b, pbx, pby, pbz, nx, ny, nz, root_pos, W, axis_w, anchor_w, chain, chain_len, val,
          idx):  # pragma: no cover - compiled
    """Row ``n . (d pa/dx - [d pb/dx])`` of frame f into ``val`` (dense, must be zero on entry) and its non-zero
    columns into ``idx`` (ascending); ``b < 0``: no second point.  Returns the column count."""
    _add_point(f, a, pax, pay, paz, nx, ny, nz, 1.0, root_pos, W, axis_w, anchor_w, chain, chain_len, val)
    cnt = 6
    for k in range(6):
        idx[k] = k
    if b < 0:
        for i in range(chain_len[a]):
            idx[cnt] = 6 + chain[a, i]
            cnt += 1
        return cnt
    _add_point(f, b, pbx, pby, pbz, nx, ny, nz, -1.0, root_pos, W, axis_w, anchor_w, chain, chain_len, val)
    i = 0
    j = 0
    la = chain_len[a]
    lb = chain_len[b]
    while i < la or j < lb:  # merge the two ascending chains
        if j >= lb or (i < la and chain[a, i] < chain[b, j]):
            d = chain[a, i]
            i += 1
        elif i >= la or chain[b, j] < chain[a, i]:
            d = chain[b, j]
            j += 1
        else:
            d = chain[a, i]
            i += 1
            j += 1
        idx[cnt] = 6 + d
        cnt += 1
    return cnt


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _accumulate(f, cnt, val, idx, wm, res, H, g):  # pragma: no cover - compiled
    """``H[f] += wm^2 val val'`` (upper triangle), ``g[f] += wm^2 val res`` on the columns ``idx[:cnt]``; zeroes
    ``val`` again.  Returns the squared weighted residual."""
    r = wm * res
    w2 = wm * wm
    for i in range(cnt):
        ci = idx[i]
        vi = val[ci]
        g[f, ci] += wm * vi * r
        s = w2 * vi
        for j in range(i, cnt):
            cj = idx[j]
            H[f, ci, cj] += s * val[cj]
    for i in range(cnt):
        val[idx[i]] = 0.0
    return r * r


@numba.njit(cache=True, fastmath=False, nogil=True, inline="always")
def _row(m, t, ba, pa, bb, pb, nrm, root_pos, W, axis_w, anchor_w, chain, chain_len, val, idx):  # pragma: no cover
    """:func:`_fill` for row m of the row arrays."""
    return _fill(t[m], ba[m], pa[m, 0], pa[m, 1], pa[m, 2], bb[m], pb[m, 0], pb[m, 1], pb[m, 2], nrm[m, 0],
                 nrm[m, 1], nrm[m, 2], root_pos, W, axis_w, anchor_w, chain, chain_len, val, idx)  # fmt: skip


@numba.njit(cache=True, fastmath=False, nogil=True)
def rows_kernel(t, ba, pa, bb, pb, nrm, res, w, root_pos, W, axis_w, anchor_w, chain, chain_len, H, g):  # pragma: no cover
    """Accumulate rows ``w_m (n_m . d(p_m)/dx - [n_m . d(pb_m)/dx])`` with residuals ``w_m res_m`` into ``H``
    (upper triangle) and ``g``; returns the summed squared weighted residual."""
    n = H.shape[1]
    val = np.zeros(n)
    idx = np.empty(n, np.int64)
    cost = 0.0
    for m in range(t.shape[0]):
        wm = w[m]
        if wm == 0.0:
            continue
        cnt = _row(m, t, ba, pa, bb, pb, nrm, root_pos, W, axis_w, anchor_w, chain, chain_len, val, idx)
        cost += _accumulate(t[m], cnt, val, idx, wm, res[m], H, g)
    return cost


@numba.njit(cache=True, fastmath=False, nogil=True)
def rows_dot_kernel(t, ba, pa, bb, pb, nrm, d, root_pos, W, axis_w, anchor_w, chain, chain_len, out):  # pragma: no cover
    """``out[m] = J_m . d[t_m]``: the predicted change of each row's scalar (unweighted) for the step ``d``."""
    n = d.shape[1]
    val = np.zeros(n)
    idx = np.empty(n, np.int64)
    for m in range(t.shape[0]):
        cnt = _row(m, t, ba, pa, bb, pb, nrm, root_pos, W, axis_w, anchor_w, chain, chain_len, val, idx)
        f = t[m]
        s = 0.0
        for i in range(cnt):
            s += val[idx[i]] * d[f, idx[i]]
            val[idx[i]] = 0.0
        out[m] = s


@numba.njit(cache=True, fastmath=False, nogil=True)
def points_kernel(pw, body, target, w, root_pos, W, axis_w, anchor_w, chain, chain_len, H, g):  # pragma: no cover
    """Accumulate the three world-axis rows ``w[t,k,a] (p[t,k,a] - target[t,k,a])`` of every point ``pw (T,K,3)`` on
    ``body (K,)``; points whose three weights are zero are skipped.  Returns the summed squared residual."""
    T, nk = pw.shape[0], pw.shape[1]
    n = H.shape[1]
    J = np.zeros((3, n))
    idx = np.empty(n, np.int64)
    cost = 0.0
    for f in range(T):
        for k in range(nk):
            w0 = w[f, k, 0]
            w1 = w[f, k, 1]
            w2 = w[f, k, 2]
            if w0 == 0.0 and w1 == 0.0 and w2 == 0.0:
                continue
            b = body[k]
            px = pw[f, k, 0]
            py = pw[f, k, 1]
            pz = pw[f, k, 2]
            rx = px - root_pos[f, 0]
            ry = py - root_pos[f, 1]
            rz = pz - root_pos[f, 2]
            for c in range(3):  # d p / d rotvec_c = w_c x (p - p_root), w_c = column c of W
                J[0, 3 + c] = W[f, 1, c] * rz - W[f, 2, c] * ry
                J[1, 3 + c] = W[f, 2, c] * rx - W[f, 0, c] * rz
                J[2, 3 + c] = W[f, 0, c] * ry - W[f, 1, c] * rx
            J[0, 0] = 1.0
            J[1, 1] = 1.0
            J[2, 2] = 1.0
            for k6 in range(6):
                idx[k6] = k6
            cnt = 6
            for i in range(chain_len[b]):
                d = chain[b, i]
                c = 6 + d
                J[0, c], J[1, c], J[2, c] = _hinge_column(f, d, px, py, pz, axis_w, anchor_w)
                idx[cnt] = c
                cnt += 1
            for a in range(3):
                wa = w[f, k, a]
                if wa == 0.0:
                    continue
                r = wa * (pw[f, k, a] - target[f, k, a])
                cost += r * r
                wa2 = wa * wa
                for i in range(cnt):
                    ci = idx[i]
                    vi = J[a, ci]
                    g[f, ci] += wa * vi * r
                    s = wa2 * vi
                    for j in range(i, cnt):
                        cj = idx[j]
                        H[f, ci, cj] += s * J[a, cj]
            for a in range(3):
                for i in range(cnt):
                    J[a, idx[i]] = 0.0
    return cost


@numba.njit(cache=True, fastmath=False, nogil=True)
def self_collision_kernel(pos, rot, sph_body, sph_local, sph_r, ia, ib, box_body, box_pos, box_rot, box_half, sa, kb,
                          margin, w, root_pos, W, axis_w, anchor_w, chain, chain_len, H, g):  # pragma: no cover
    """Self-collision rows of every frame, detected and accumulated in one pass (``w (gap - margin)`` where
    ``gap < margin``).  Body poses ``pos (T,B,3)`` m, ``rot (T,B,3,3)``; sphere proxies ``sph_body (Q,)``,
    ``sph_local (Q,3)`` m body frame, ``sph_r (Q,)`` m; sphere pairs ``ia, ib (M,)``: gap = centre distance - radii,
    direction the unit centre difference; sphere-box pairs ``sa, kb (Mb,)`` against boxes ``box_body (Kb,)``,
    ``box_pos (Kb,3)`` m / ``box_rot (Kb,3,3)`` in the body frame, ``box_half (Kb,3)`` m: gap = exact box distance
    of the centre - radius (:func:`interprior.retarget.solver.box_distance`), direction the world box normal, the
    centre's motion on the box body subtracted.  Per frame: sphere pairs first, then sphere-box pairs (the order
    of the torch path).  Returns the summed squared weighted residual."""
    T = pos.shape[0]
    Q = sph_body.shape[0]
    n = H.shape[1]
    sw = np.empty((Q, 3))
    val = np.zeros(n)
    idx = np.empty(n, np.int64)
    qb = np.empty(3)
    dd = np.empty(3)
    rb = np.empty((3, 3))
    cost = 0.0
    for f in range(T):
        for q in range(Q):
            b = sph_body[q]
            for i in range(3):
                sw[q, i] = pos[f, b, i] + rot[f, b, i, 0] * sph_local[q, 0] + rot[f, b, i, 1] * sph_local[q, 1] + \
                    rot[f, b, i, 2] * sph_local[q, 2]
        for m in range(ia.shape[0]):
            a = ia[m]
            c = ib[m]
            dx = sw[a, 0] - sw[c, 0]
            dy = sw[a, 1] - sw[c, 1]
            dz = sw[a, 2] - sw[c, 2]
            dist = max(np.sqrt(dx * dx + dy * dy + dz * dz), 1e-9)
            gap = dist - sph_r[a] - sph_r[c]
            if gap < margin:
                cnt = _fill(f, sph_body[a], sw[a, 0], sw[a, 1], sw[a, 2], sph_body[c], sw[c, 0], sw[c, 1], sw[c, 2],
                            dx / dist, dy / dist, dz / dist, root_pos, W, axis_w, anchor_w, chain, chain_len, val,
                            idx)  # fmt: skip
                cost += _accumulate(f, cnt, val, idx, w, gap - margin, H, g)
        for m in range(sa.shape[0]):
            s = sa[m]
            k = kb[m]
            bb = box_body[k]
            for i in range(3):  # box axes (world) and the centre relative to the box origin
                for j in range(3):
                    rb[i, j] = rot[f, bb, i, 0] * box_rot[k, 0, j] + rot[f, bb, i, 1] * box_rot[k, 1, j] + \
                        rot[f, bb, i, 2] * box_rot[k, 2, j]
                dd[i] = sw[s, i] - (pos[f, bb, i] + rot[f, bb, i, 0] * box_pos[k, 0] + rot[f, bb, i, 1] * box_pos[k, 1]
                                    + rot[f, bb, i, 2] * box_pos[k, 2])  # fmt: skip
            out2 = 0.0
            dmax = -1e30
            amax = 0
            for j in range(3):
                qb[j] = rb[0, j] * dd[0] + rb[1, j] * dd[1] + rb[2, j] * dd[2]
                dj = abs(qb[j]) - box_half[k, j]
                if dj > dmax:
                    dmax = dj
                    amax = j
                if dj > 0.0:
                    out2 += dj * dj
            outside = np.sqrt(out2)
            gap = outside + min(dmax, 0.0) - sph_r[s]
            if gap < margin:
                nb0 = 0.0
                nb1 = 0.0
                nb2 = 0.0
                if outside > 0.0:
                    inv = 1.0 / max(outside, 1e-12)
                    nb0 = max(abs(qb[0]) - box_half[k, 0], 0.0) * inv * np.sign(qb[0])
                    nb1 = max(abs(qb[1]) - box_half[k, 1], 0.0) * inv * np.sign(qb[1])
                    nb2 = max(abs(qb[2]) - box_half[k, 2], 0.0) * inv * np.sign(qb[2])
                elif amax == 0:
                    nb0 = np.sign(qb[0])
                elif amax == 1:
                    nb1 = np.sign(qb[1])
                else:
                    nb2 = np.sign(qb[2])
                nx = rb[0, 0] * nb0 + rb[0, 1] * nb1 + rb[0, 2] * nb2
                ny = rb[1, 0] * nb0 + rb[1, 1] * nb1 + rb[1, 2] * nb2
                nz = rb[2, 0] * nb0 + rb[2, 1] * nb1 + rb[2, 2] * nb2
                cnt = _fill(f, sph_body[s], sw[s, 0], sw[s, 1], sw[s, 2], bb, sw[s, 0], sw[s, 1], sw[s, 2], nx, ny, nz,
                            root_pos, W, axis_w, anchor_w, chain, chain_len, val, idx)  # fmt: skip
                cost += _accumulate(f, cnt, val, idx, w, gap - margin, H, g)
    return cost


@numba.njit(cache=True, fastmath=False, nogil=True)
def symmetrize_kernel(H):  # pragma: no cover
    """Copy the upper triangle of every block ``H (T,n,n)`` onto its lower triangle."""
    T, n = H.shape[0], H.shape[1]
    for f in range(T):
        for i in range(n):
            for j in range(i + 1, n):
                H[f, j, i] = H[f, i, j]
