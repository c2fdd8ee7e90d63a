"""The linear solve of each Gauss-Newton step of :mod:`interprior.retarget.solver`: the block-banded normal
equations ``(blockdiag(H_t) + S) d = -g`` with ``S`` the first/second-difference smoothness operator over frames,
by conjugate gradients preconditioned with the exact per-frame blocks.

Arrays: ``H (T, n, n)`` per-frame blocks, ``g (T, n)``; smoothness weights ``mv (T-1,)`` or per variable
``(T-1, n)`` (first differences) and ``ma (T-2,)`` (second differences), zero across sequence starts.
"""

from __future__ import annotations

import numpy as np
import torch


def smoothness_weights(T: int, wv: float, wa: float, starts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Squared weights of the first differences ``(T-1,)`` (x_{t+1} - x_t) and second differences ``(T-2,)``
    (x_{t+2} - 2 x_{t+1} + x_t), zero where a difference would straddle a sequence start in ``starts`` (frame
    indices where a new sequence begins, for several sequences solved as one batch)."""
    cont = np.ones(max(T - 1, 0))
    if starts is not None:
        s = np.asarray(starts, dtype=np.int64)
        s = s[(s > 0) & (s < T)]
        cont[s - 1] = 0.0
    return wv**2 * cont, wa**2 * (cont[1:] * cont[:-1] if T >= 3 else np.zeros(0))


def _smooth_diag(mv: np.ndarray, ma: np.ndarray, T: int) -> np.ndarray:
    """Diagonal ``(T,)`` of the smoothness matrix ``D1' diag(mv) D1 + D2' diag(ma) D2``; ``(T, n)`` when the
    first-difference weights are per variable, ``mv (T-1, n)``."""
    d = np.zeros((T,) + mv.shape[1:])
    ma = ma[:, None] if d.ndim == 2 and ma.ndim == 1 else ma
    d[:-1] += mv
    d[1:] += mv
    if T >= 3:
        d[:-2] += ma
        d[1:-1] += 4 * ma
        d[2:] += ma
    return d


def _smooth_grad(x, mv, ma):
    """``S x`` (numpy or torch ``x (T, n)``) for the smoothness matrix of :func:`_smooth_diag`."""
    g = x * 0
    if x.shape[0] >= 2:
        v = (x[1:] - x[:-1]) * (mv[:, None] if mv.ndim == 1 else mv)
        g[1:] += v
        g[:-1] -= v
    if x.shape[0] >= 3:
        a = (x[2:] - 2 * x[1:-1] + x[:-2]) * ma[:, None]
        g[2:] += a
        g[1:-1] -= 2 * a
        g[:-2] += a
    return g


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """Inner product without BLAS (``np.vdot`` measured 2.5 ms here: BLAS threads on a loaded 2-core box),
    accumulated in float64."""
    return float(np.einsum("ij,ij->", a, b, dtype=np.float64))


def _solve_pcg(H: np.ndarray, g: np.ndarray, mv: np.ndarray, ma: np.ndarray, tol: float = 1e-3,
               max_iter: int = 20) -> tuple[np.ndarray, int]:
    """Solve ``(blockdiag(H) + S) d = -g`` (S: per-variable first/second-difference smoothness, which couples
    frames t and t +- 1, 2) by conjugate gradients preconditioned with the exact per-frame blocks
    ``H_t + diag(S)_t`` (inverted once per call in float32).  Numpy: its batched small matmuls measured 5x faster than
    torch's here.  The iteration runs in ``H``'s dtype (float32 blocks: half the memory traffic of the mat-vecs;
    inner products accumulate in float64).  Returns (d (T, n), iterations)."""
    T, n, _ = H.shape
    dt = H.dtype
    g, mv, ma = g.astype(dt), mv.astype(dt), ma.astype(dt)
    sd = _smooth_diag(mv, ma, T).astype(dt)
    sd = sd[:, None] if sd.ndim == 1 else sd  # (T, n)
    P = torch.from_numpy((H + sd[..., None] * np.eye(n, dtype=dt)).astype(np.float32))
    # float32 inverse of the per-frame blocks (a preconditioner needs no more): torch's batched Cholesky and
    # inverse, then numpy's batched mat-vec (measured fastest of np.linalg.inv / cholesky_solve / bmm here)
    Pinv = torch.cholesky_inverse(torch.linalg.cholesky(P)).numpy()

    def matvec(v: np.ndarray) -> np.ndarray:
        return np.matmul(H, v[..., None])[..., 0] + _smooth_grad(v, mv, ma)

    def precond(v: np.ndarray) -> np.ndarray:
        return np.matmul(Pinv, v.astype(np.float32, copy=False)[..., None])[..., 0].astype(dt, copy=False)

    b = -g
    x = precond(b)
    r = b - matvec(x)
    z = precond(r)
    p = z.copy()
    rz = _dot(r, z)
    bn = _dot(b, b) ** 0.5 + 1e-30
    it = 0
    while it < max_iter and _dot(r, r) ** 0.5 > tol * bn:
        it += 1
        Ap = matvec(p)
        alpha = rz / _dot(p, Ap)
        x += alpha * p
        r -= alpha * Ap
        z = precond(r)
        rz_new = _dot(r, z)
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x, it
