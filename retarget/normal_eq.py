"""Per-frame Gauss-Newton normal equations of the retargeting solver: blocks ``H_t = sum J'J`` (T,n,n) and
``g_t = sum J'r`` (T,n), accumulated term by term.

Two kinds of kinematic rows (the solver's keypoint/stance/hand/floor/object/self-collision terms):

* :meth:`NormalEquations.points` -- the three world-axis rows of points ``(T,K,3)`` m on fixed bodies against
  targets, per-frame per-axis weights (keypoints, sole points, hands);
* :meth:`NormalEquations.directional` -- sparse scalar rows ``n . (p - [pb])`` along a world direction (floor,
  object SDF gradient, self-collision pair normals), one frame each.

Backends: by default the compiled kernels of :mod:`interprior.retarget._rows_numba` evaluate each row's Jacobian
on its non-zero columns only (root + the dofs that move its body) and add it straight into the frame's block
(measured on the benchmark clips: the torch path's (T,K,3,35) Jacobians, gathers and packed batched ``J'J`` were
~40 % of the main solve).  The torch path (:func:`interprior.retarget.kinematics.point_jacobian` /
:func:`~interprior.retarget.kinematics.normal_jacobian_rows` + batched matmuls) is the reference and the fallback
when numba is missing or ``INTERPRIOR_NO_NUMBA=1``; both give the same blocks up to float rounding
(tests/test_retarget_normal_eq.py).
"""

from __future__ import annotations

import numpy as np
import torch
from interprior.retarget import kinematics as K

from interprior._numba import optional_module

_CHAINS: dict[int, tuple[torch.Tensor, np.ndarray, np.ndarray]] = {}


def kernels():
    """The compiled kernel module, or None when numba is unavailable or disabled (``INTERPRIOR_NO_NUMBA=1``)."""
    return optional_module("interprior.retarget._rows_numba")


def dof_chains(tree: K.KinematicTree) -> tuple[np.ndarray, np.ndarray]:
    """``(chain (B, L) int64, chain_len (B,))``: the ascending dof indices that move each body (from
    ``tree.ancestors``), padded with -1; cached per tree."""
    key = id(tree.ancestors)
    hit = _CHAINS.get(key)
    if hit is None or hit[0] is not tree.ancestors:
        anc = tree.ancestors.numpy()
        lens = anc.sum(1).astype(np.int64)
        chain = np.full((len(anc), max(int(lens.max()), 1)), -1, np.int64)
        for b, row in enumerate(anc):
            d = np.flatnonzero(row)
            chain[b, : len(d)] = d
        hit = (tree.ancestors, chain, lens)
        _CHAINS[key] = hit
    return hit[1], hit[2]


def _np(a: torch.Tensor, dtype) -> np.ndarray:
    return np.ascontiguousarray(a.detach().numpy(), dtype=dtype)


class NormalEquations:
    """Accumulates the blocks for one Gauss-Newton iteration at the FK ``fk`` of ``tree``, in the FK's dtype
    (float32 by default: the solver's blocks; the PCG accumulates its inner products in float64).  ``H`` is
    complete (symmetric) only after :meth:`finish`."""

    def __init__(self, tree: K.KinematicTree, fk: K.FkResult, use_kernels: bool = True) -> None:
        T, n = fk.pos.shape[0], tree.num_vars
        self.tree, self.fk = tree, fk
        self.dtype = fk.pos.dtype
        self.H = torch.zeros(T, n, n, dtype=self.dtype)
        self.g = torch.zeros(T, n, dtype=self.dtype)
        self.cost = 0.0
        self.kern = kernels() if use_kernels else None
        self._ac = None
        if self.kern is not None:
            npdt = np.float32 if self.dtype == torch.float32 else np.float64
            self._npdt = npdt
            self._Hn, self._gn = self.H.numpy(), self.g.numpy()
            chain, lens = dof_chains(tree)
            self._kin = (_np(fk.pos[:, 0], npdt), _np(fk.rot[:, 0] @ fk.root_jr, npdt), _np(fk.axis_w, npdt),
                         _np(fk.anchor_w, npdt), chain, lens)  # fmt: skip

    # ------------------------------------------------------------------ generic (torch) accumulation
    def add(self, r: torch.Tensor, J: torch.Tensor) -> None:
        """Dense rows: ``r (T, M)``, ``J (T, M, n)``; rows already weighted (zero rows are inactive)."""
        Jt = J.transpose(1, 2)
        self.H.baddbmm_(Jt, J)
        self.g += (Jt @ r[..., None])[..., 0]
        self.cost += float((r * r).sum())

    def add_diag(self, cols: slice, r: torch.Tensor, w: torch.Tensor) -> None:
        """Residuals ``r (T, m)`` = ``w * x[:, cols]`` + const with diagonal Jacobian ``w (T, m)``."""
        idx = torch.arange(cols.start, cols.stop)
        self.H[:, idx, idx] += w * w
        self.g[:, cols] += w * r
        self.cost += float((r * r).sum())

    def add_rows(self, t: torch.Tensor, r: torch.Tensor, J: torch.Tensor) -> None:
        """Sparse rows: frame ``t (M,)``, residual ``r (M,)``, Jacobian ``J (M, n)``, packed per frame (frames with
        rows only, padded to the largest count) and multiplied as one batched ``J'J``."""
        if len(t) == 0:
            return
        if len(t) > 1 and not bool((t[1:] >= t[:-1]).all()):
            o = torch.argsort(t, stable=True)
            t, r, J = t[o], r[o], J[o]
        frames, cnt = torch.unique_consecutive(t, return_counts=True)
        slot = torch.repeat_interleave(torch.arange(len(frames)), cnt)
        pos = torch.arange(len(t)) - (torch.cumsum(cnt, 0) - cnt)[slot]
        Jp = J.new_zeros(len(frames), int(cnt.max()), J.shape[1])
        rp = r.new_zeros(len(frames), Jp.shape[1])
        Jp[slot, pos], rp[slot, pos] = J, r
        Jt = Jp.transpose(1, 2)
        self.H.index_add_(0, frames, Jt @ Jp)
        self.g.index_add_(0, frames, (Jt @ rp[..., None])[..., 0])
        self.cost += float((r * r).sum())

    # ------------------------------------------------------------------ kinematic rows
    def points(self, pw: torch.Tensor, body: torch.Tensor, target: torch.Tensor, w: torch.Tensor) -> None:
        """Rows ``w (p - target)`` per world axis of points ``pw (T,K,3)`` m on ``body (K,)``; ``target (T,K,3)`` m,
        ``w`` weights broadcastable to ``(T,K,3)`` (zero: inactive)."""
        w = torch.broadcast_to(w.to(self.dtype), pw.shape)
        if self.kern is not None:  # the kernel does not bounds-check: full-size targets, bodies in range
            target = torch.broadcast_to(target, pw.shape)
            nb = len(self.tree.body_names)
            if body.shape != pw.shape[1:2] or (len(body) and (int(body.min()) < 0 or int(body.max()) >= nb)):
                raise IndexError(f"body must be ({pw.shape[1]},) indices in [0, {nb})")
            dt = self._npdt
            self.cost += self.kern.points_kernel(_np(pw, dt), _np(body, np.int64), _np(target, dt), _np(w, dt),
                                                 *self._kin, self._Hn, self._gn)  # fmt: skip
            return
        T = pw.shape[0]
        J = K.point_jacobian(self.tree, self.fk, body, pw)
        self.add(((pw - target) * w).reshape(T, -1), (J * w[..., None]).reshape(T, -1, J.shape[-1]))

    def directional(self, t: torch.Tensor, body: torch.Tensor, pw: torch.Tensor, nrm: torch.Tensor,
                    res: torch.Tensor, w: float, body_b: torch.Tensor | None = None,
                    pw_b: torch.Tensor | None = None) -> None:
        """Rows ``w * res`` with Jacobian ``w * nrm . (d p/dx - [d pb/dx])``: frame ``t (M,)``, point ``pw (M,3)`` m on
        ``body (M,)``, unit world direction ``nrm (M,3)``, residual ``res (M,)`` m; optionally a second point
        ``pw_b`` on ``body_b`` whose motion is subtracted (the distance of a pair)."""
        if len(t) == 0:
            return
        if self.kern is not None:
            self._check_rows(t, body, pw, nrm, res, body_b, pw_b)
            dt = self._npdt
            ba, pa, bb, pb = self._pair(body, pw, body_b, pw_b)
            wv = np.full(len(t), w, dt)
            self.cost += self.kern.rows_kernel(_np(t, np.int64), ba, pa, bb, pb, _np(nrm, dt), _np(res, dt), wv,
                                               *self._kin, self._Hn, self._gn)  # fmt: skip
            return
        J = self.jacobian_rows(t, body, pw, nrm, body_b, pw_b)
        self.add_rows(t, w * res, w * J)

    def _check_rows(self, t, body, pw, nrm, res, body_b, pw_b) -> None:
        """The compiled row kernels do not bounds-check: equal row counts, frames and bodies in range."""
        m = len(t)
        if any(a is not None and len(a) != m for a in (body, pw, nrm, res, body_b, pw_b)):
            raise ValueError(f"rows: t, body, pw, nrm, res (and body_b, pw_b) need {m} rows each")
        nt, nb = self.H.shape[0], len(self.tree.body_names)
        if int(t.min()) < 0 or int(t.max()) >= nt:
            raise IndexError(f"row frames must lie in [0, {nt})")
        for b in (body, body_b):
            if b is not None and (int(b.min()) < 0 or int(b.max()) >= nb):
                raise IndexError(f"row bodies must lie in [0, {nb})")

    def jacobian_rows(self, t, body, pw, nrm, body_b=None, pw_b=None) -> torch.Tensor:
        """``(M, n)`` the torch rows of :meth:`directional` (unweighted)."""
        if self._ac is None:
            self._ac = K.axis_cross_anchor(self.fk)
        J = K.normal_jacobian_rows(self.tree, self.fk, t, body, pw, nrm, self._ac)
        if body_b is not None:
            J = J - K.normal_jacobian_rows(self.tree, self.fk, t, body_b, pw_b, nrm, self._ac)
        return J

    def directional_dot(self, t, body, pw, nrm, d: torch.Tensor, body_b=None, pw_b=None) -> torch.Tensor:
        """``(M,)``: ``nrm . (d p/dx - [d pb/dx]) . d[t]``, the first-order change of each row's scalar under the
        step ``d (T, n)`` (with the FK this object was built at)."""
        if len(t) == 0:
            return d.new_zeros(0)
        if self.kern is not None:
            self._check_rows(t, body, pw, nrm, d[t] if len(t) else None, body_b, pw_b)
            dt = self._npdt
            ba, pa, bb, pb = self._pair(body, pw, body_b, pw_b)
            out = np.empty(len(t), dt)
            self.kern.rows_dot_kernel(_np(t, np.int64), ba, pa, bb, pb, _np(nrm, dt), _np(d, dt), *self._kin, out)
            return torch.from_numpy(out)
        return (self.jacobian_rows(t, body, pw, nrm, body_b, pw_b) * d[t]).sum(-1)

    def self_collision(self, self_pairs: tuple, self_boxes: tuple | None, margin: float, w: float) -> None:
        """Compiled path only (see :attr:`kern`): the self-collision rows of ``self_pairs`` (sphere proxies and
        sphere pairs) and ``self_boxes`` (sphere-box pairs) of :class:`interprior.retarget.robot.RobotModel`, detected
        and accumulated per frame by :func:`~interprior.retarget._rows_numba.self_collision_kernel`."""
        dt = self._npdt
        sb, sl, sr, ia, ib = self_pairs
        if self_boxes is None:
            z = np.zeros(0, np.int64)
            boxes = (z, np.zeros((0, 3), dt), np.zeros((0, 3, 3), dt), np.zeros((0, 3), dt), z, z)
        else:
            bb, bp, br, bh, sa, kb = self_boxes
            boxes = (_np(bb, np.int64), _np(bp, dt), _np(br, dt), _np(bh, dt), _np(sa, np.int64), _np(kb, np.int64))
        self.cost += self.kern.self_collision_kernel(
            _np(self.fk.pos, dt), _np(self.fk.rot, dt), _np(sb, np.int64), _np(sl, dt), _np(sr, dt), _np(ia, np.int64),
            _np(ib, np.int64), *boxes, float(margin), float(w), *self._kin, self._Hn, self._gn)  # fmt: skip

    def _pair(self, body, pw, body_b, pw_b):
        dt = self._npdt
        pa = _np(pw, dt)
        if body_b is None:
            return _np(body, np.int64), pa, np.full(len(pa), -1, np.int64), pa
        return _np(body, np.int64), pa, _np(body_b, np.int64), _np(pw_b, dt)

    def finish(self) -> None:
        """Complete ``H`` (the kernels write the upper triangle of each block only)."""
        if self.kern is not None:
            self.kern.symmetrize_kernel(self._Hn)
