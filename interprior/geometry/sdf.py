"""Signed-distance grids of rigid objects and their batched trilinear lookup in torch.

Conventions: every grid lives in its OBJECT frame (metres, z-up, the frame of ``/objects/<id>/vertices``);
values are signed distances in metres, **negative inside** the object.  Sample ``(i, j, k)`` sits at
``origin + (i, j, k) * spacing`` (cell-vertex convention, not cell centres).  Values are stored as float16
(measured: changes query results by <= 0.002 mm, 0-20 % faster, half the memory); arithmetic is float32.

Building grids from meshes is ``interprior.assets_pipeline.sdf_grid``; this module only holds the data and the
lookup, so simulation and feature code can import it without the mesh libraries.

Outside the grid box the lookup clamps the point to the box and adds the Euclidean distance to it: an upper
bound of the true distance that is exact for points straight out of a face of the box when the grid is padded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import torch

__all__ = ["SdfGrid", "compiled_query_sdf", "query_sdf", "stack_grids"]


def _as_tensor(x, device=None, dtype=None) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(device=device if device is not None else x.device, dtype=dtype or x.dtype)
    t = torch.from_numpy(np.ascontiguousarray(np.asarray(x)))  # zero-copy on CPU
    return t.to(device=device, dtype=dtype or t.dtype)


@dataclass
class SdfGrid:
    """One object's grid, or K objects' grids stacked (see :func:`stack_grids`).

    Single grid: ``origin`` (3,) m, ``spacing`` (3,) m, ``values`` (Nx, Ny, Nz) float16 m.
    Stack of K: ``origin`` (K, 3), ``spacing`` (K, 3), ``values`` (K, Nx, Ny, Nz) padded to the largest grid and
    ``dims`` (K, 3) int, each object's own (Nx, Ny, Nz) (lookups never read another object's padding).
    Arrays may be numpy or torch; :meth:`to` moves them to a torch device once for repeated queries.
    """

    origin: np.ndarray | torch.Tensor
    spacing: np.ndarray | torch.Tensor
    values: np.ndarray | torch.Tensor
    dims: np.ndarray | torch.Tensor | None = None

    def __post_init__(self) -> None:
        v = self.values
        if v.ndim not in (3, 4):
            raise ValueError(f"SdfGrid.values must be (Nx,Ny,Nz) or (K,Nx,Ny,Nz), got shape {tuple(v.shape)}")
        if min(v.shape[-3:]) < 2:
            raise ValueError(f"SdfGrid.values needs >= 2 samples per axis, got {tuple(v.shape)}")
        lead = () if v.ndim == 3 else (v.shape[0],)
        for name in ("origin", "spacing"):
            a = getattr(self, name)
            if tuple(a.shape) != lead + (3,):
                raise ValueError(f"SdfGrid.{name} must have shape {lead + (3,)}, got {tuple(a.shape)}")
        if self.dims is None:
            d = np.array(v.shape[-3:], dtype=np.int64)
            self.dims = d if v.ndim == 3 else np.tile(d, (v.shape[0], 1))

    @property
    def batched(self) -> bool:
        return self.values.ndim == 4

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.values.shape)

    @property
    def upper(self):
        """Position (m, object frame) of the last sample, ``origin + (dims - 1) * spacing``."""
        return self.origin + (self.dims - 1) * self.spacing

    def to(self, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float16) -> SdfGrid:
        """A copy whose arrays are torch tensors on ``device`` (values in ``dtype``, geometry float32)."""
        return SdfGrid(
            origin=_as_tensor(self.origin, device, torch.float32),
            spacing=_as_tensor(self.spacing, device, torch.float32),
            values=_as_tensor(self.values, device, dtype),
            dims=_as_tensor(self.dims, device, torch.int64),
        )

    def numpy(self) -> SdfGrid:
        """A copy with numpy arrays (values float16), e.g. for storage."""
        def n(x, dt):
            return (x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)).astype(dt)

        return SdfGrid(n(self.origin, np.float64), n(self.spacing, np.float64), n(self.values, np.float16),
                       n(self.dims, np.int64))

    def scaled(self, s: float) -> SdfGrid:
        """The grid of the object uniformly scaled by ``s`` about the object origin: sdf_s(x) = s * sdf(x / s)."""
        if s <= 0:
            raise ValueError(f"scale must be positive, got {s}")
        return replace(self, origin=self.origin * s, spacing=self.spacing * s, values=self.values * s)


def stack_grids(grids: Sequence[SdfGrid]) -> SdfGrid:
    """Stack single grids of different sizes into one batched grid (numpy), padding with edge values."""
    if not grids:
        raise ValueError("stack_grids needs at least one grid")
    gs = [g.numpy() for g in grids]
    if any(g.batched for g in gs):
        raise ValueError("stack_grids takes single (unbatched) grids")
    dims = np.stack([np.array(g.values.shape) for g in gs])
    mx = dims.max(0)
    vals = np.stack([
        np.pad(g.values, [(0, int(mx[a] - g.values.shape[a])) for a in range(3)], mode="edge") for g in gs
    ]).astype(np.float16)
    return SdfGrid(np.stack([g.origin for g in gs]), np.stack([g.spacing for g in gs]), vals, dims.astype(np.int64))


def query_sdf(grid: SdfGrid, points, object_index=None, *, return_vector: bool = True):
    """Signed distance (m, negative inside) and nearest-surface vector at ``points``, by trilinear interpolation.

    Args:
        grid: a single :class:`SdfGrid` or a stack of K (``stack_grids``).  Call ``grid.to(device)`` once and
            reuse it; numpy grids are wrapped without copying on CPU.
        points: (..., 3) positions in the OBJECT frame, metres (torch or numpy; any leading shape).
        object_index: for a stacked grid, (...) integer tensor naming each point's object; ``None`` with a stacked
            grid means ``points`` has leading dimension K (point ``[k, ...]`` belongs to object k).
        return_vector: also return the nearest-surface vector (costs about 1.5x).

    Returns:
        ``signed_distance`` (...) float32 m, and (if ``return_vector``) ``nearest_vector`` (..., 3) float32 m in the
        object frame: the displacement from the point to its nearest surface point, ``-d * grad / |grad|`` with
        the gradient of the trilinear interpolant (exact derivative within each cell), so ``p + v`` lies on the
        surface up to interpolation error.  On the device of the grid.
    """
    values = grid.values if isinstance(grid.values, torch.Tensor) else _as_tensor(grid.values)
    dev = values.device
    p = _as_tensor(points, dev, torch.float32)
    if p.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {tuple(p.shape)}")
    lead = p.shape[:-1]
    origin = _as_tensor(grid.origin, dev, torch.float32)
    spacing = _as_tensor(grid.spacing, dev, torch.float32)
    dims = _as_tensor(grid.dims, dev, torch.int64)
    flat = values.reshape(-1)
    pf = p.reshape(-1, 3).T.contiguous()  # (3, N): contiguous rows are 2-5x faster than strided columns
    if values.ndim == 4:
        k_count, nx, ny, nz = values.shape
        if object_index is None:
            if len(lead) == 0 or lead[0] != k_count:
                raise ValueError(f"stacked grid of {k_count} objects: pass object_index or points of shape (K, ..., 3)")
            idx = torch.arange(k_count, device=dev).view((k_count,) + (1,) * (len(lead) - 1)).expand(lead)
        else:
            idx = _as_tensor(object_index, dev, torch.int64).expand(lead)
        idx = idx.reshape(-1)
        org, spc, dm = origin[idx].T, spacing[idx].T, dims[idx].T  # (3, N)
        base = idx * (nx * ny * nz)
    else:
        nx, ny, nz = values.shape
        org, spc, dm = origin.view(3, 1), spacing.view(3, 1), dims.view(3, 1)
        base = None
    hi = (dm - 1).to(torch.float32) * spc + org
    pc = torch.minimum(torch.maximum(pf, org), hi)  # clamped into the box
    u = (pc - org) / spc
    i0 = torch.minimum(u.floor(), (dm - 2).to(torch.float32)).clamp_min_(0)
    t = u - i0
    sy, sx = nz, ny * nz
    i0 = i0.to(torch.int64)
    lin = i0[0] * sx + i0[1] * sy + i0[2]
    if base is not None:
        lin = lin + base
    offs = torch.tensor([0, 1, sy, sy + 1, sx, sx + 1, sx + sy, sx + sy + 1], device=dev, dtype=torch.int64)
    c = torch.take(flat, offs.unsqueeze(1) + lin).to(torch.float32)  # (8, N): (x,y,z) bits = (4,2,1)
    tx, ty, tz = t[0], t[1], t[2]
    cx = torch.lerp(c[:4], c[4:], tx)  # (4, N): y,z bits (2,1)
    cxy = torch.lerp(cx[:2], cx[2:], ty)  # (2, N): z bit
    d = torch.lerp(cxy[0], cxy[1], tz)
    out = pf - pc
    out_len = (out * out).sum(0).sqrt()  # (not .norm(dim=0): 100x slower on CPU for (3, N))
    dist = d + out_len
    if not return_vector:
        return dist.reshape(lead)
    # exact derivative of the trilinear interpolant inside the cell
    gz = cxy[1] - cxy[0]
    dyz = cx[2:] - cx[:2]
    gy = torch.lerp(dyz[0], dyz[1], tz)
    dx = c[4:] - c[:4]
    dxy = torch.lerp(dx[:2], dx[2:], ty)
    gx = torch.lerp(dxy[0], dxy[1], tz)
    g = torch.stack([gx, gy, gz]) / spc
    n = g * (g * g).sum(0).clamp_min(1e-24).rsqrt()
    vec = -d * n - out  # from the clamped point to the surface, plus back into the box
    return dist.reshape(lead), vec.T.reshape(lead + (3,))


_COMPILED = None


def compiled_query_sdf():
    """``torch.compile(query_sdf)``, built once (falls back to eager ``query_sdf`` if compilation is unavailable).

    The fused kernel does one pass instead of ~35 element-wise passes, which makes the lookup gather-bound: in a
    side-by-side run on the shared 2-core CPU it matched a bare 8-value ``torch.take`` and beat eager by 2-10x.
    The first call compiles (~20 s on CPU, needs a C++ compiler); use it for long simulation/training loops.
    """
    global _COMPILED
    if _COMPILED is None:
        try:
            _COMPILED = torch.compile(query_sdf)
        except Exception:  # no compiler / unsupported platform
            _COMPILED = query_sdf
    return _COMPILED
