"""Fused one-pass numba kernel of the env's state read (CPU, float32): backend arrays -> :class:`HoiState`.

:meth:`interprior.sim.env.HoiVecEnv.read_state` gathers the embodiment's and the object's rows of MuJoCo's
``xpos``, ``xquat``, ``cvel``, ``subtree_com`` and ``sensordata`` (float64), converts them to float32, turns the
subtree-CoM velocities into body-origin velocities, reads the body-object contact sensors and looks every body
origin up in the object's SDF grid (:func:`interprior.geometry.sdf.query_sdf` through
:func:`interprior.sim.reset.interaction_from_sdf`).  In eager torch that is ~40 passes over (N, B) tensors;
:func:`state_kernel` does it in one pass over (env, body), writing straight into the float32 arrays that back the
returned state.  The torch path stays the reference and the fallback (Warp/GPU backends, no numba, no object,
``INTERPRIOR_SIM_FUSED=0``); ``tests/test_sim_fused_state.py`` checks both are equal.

As in :mod:`interprior.sim._fused_numba`: float32 arithmetic in the torch expression order (float64 inputs are
rounded to float32 first, as ``.float()`` does), no fastmath, compiled once and cached on disk.  The kernel does
not bounds-check: :class:`FusedStateReader` checks every index table at construction and every array's shape
per call.  Grid indices are clamped into the grid by construction; a NaN body position (which makes the torch
lookup raise on its out-of-range gather) gives NaN distance and vector here instead of a wild read.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from numba import types as nt

from interprior.sim._fused_numba import _rotate
from interprior.sim.state import HoiState

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_EPS_G2 = np.float32(1e-24)  # query_sdf's clamp of |grad|^2
_NAN = np.float32(np.nan)

# MuJoCo's batch views are read-only float64 (C order here, but any layout is accepted); the outputs are the
# C-contiguous float32 fields of the returned state.
_RO = lambda nd: nt.Array(nt.float64, nd, "A", readonly=True)  # noqa: E731
_SIG = nt.void(_RO(3), _RO(3), _RO(3), _RO(3), _RO(2), nt.int64[::1], nt.int64[::1], nt.int64[::1],
               nt.float32[:, :, :, ::1], nt.float32[:, ::1], nt.float32[:, ::1], nt.int64[:, ::1], nt.int64[::1],
               nt.boolean,
               nt.float32[:, :, ::1], nt.float32[:, :, ::1], nt.float32[:, :, ::1], nt.float32[:, :, ::1],
               nt.float32[:, ::1], nt.float32[:, ::1], nt.float32[:, ::1], nt.float32[:, ::1],
               nt.float32[:, :, ::1], nt.float32[:, ::1], nt.float32[:, ::1])


@numba.njit(inline="always")
def _lerp(a, b, w):  # pragma: no cover - compiled
    """``torch.lerp`` for w in [0, 1], one-sided: within ~1 ulp of torch's two-sided formula (``w < 0.5 ? a + w (b - a)
    : b - (b - a)(1 - w)``), whose data-dependent branch made the whole lookup ~25 % slower (measured)."""
    return a + w * (b - a)


@numba.njit(inline="always")
def _axis(p, org, spc, hi, dm):  # pragma: no cover - compiled
    """One axis of query_sdf's cell search: the clamped coordinate, the cell's lower index and the cell weight."""
    pc = min(max(p, org), hi)
    u = (pc - org) / spc
    i0 = min(np.floor(u), np.float32(dm - 2))
    i0 = max(i0, _F0)
    return pc, np.int64(i0), u - i0


#: Bodies per block of the SDF lookup (one AVX-512 register of float32).
_BLK = 16


@numba.njit(inline="always")
def _sdf_block(v, nx, ny, nz, ox, oy, oz, sx, sy, sz, hx, hy, hz, sp, cell, wt, cs, sd):  # pragma: no cover
    """``query_sdf`` of a block of ``_BLK`` object-frame points ``sp`` (3, _BLK) m in grid ``v`` float32, whose own
    samples are the first ``n*`` along each axis (a stacked grid is padded to the largest), into ``sd`` (4, _BLK) =
    (distance m, nearest vector x, y, z m).  Three loops: the cell search (vectorises: its divisions), the eight
    corner reads (scalar: LLVM does not vectorise the gathers), the interpolation and its gradient (vectorises:
    divisions and square roots; the one scalar loop of all three was 2.6 vs 1.4 us per humanoid env-step, same
    bits).  Branch-free (every ``if`` a select, each lane computing exactly its branch's expression); a NaN point
    reads the grid's first cell and gives NaN.  ``o*``, ``s*`` origin and spacing, ``h*`` = the far corner
    ``(n - 1) * s + o``; scratch ``cell`` (3, _BLK) int64, ``wt`` (6, _BLK) (cell weights, point minus its
    clamped coordinates), ``cs`` (8, _BLK) corner values."""
    for j in range(_BLK):
        px, py, pz = sp[0, j], sp[1, j], sp[2, j]
        bad = (px != px) | (py != py) | (pz != pz)
        px = ox if bad else px
        py = oy if bad else py
        pz = oz if bad else pz
        cx_, i, tx = _axis(px, ox, sx, hx, nx)
        cy_, jj, ty = _axis(py, oy, sy, hy, ny)
        cz_, k, tz = _axis(pz, oz, sz, hz, nz)
        cell[0, j], cell[1, j], cell[2, j] = i, jj, k
        wt[0, j], wt[1, j], wt[2, j] = tx, ty, tz
        wt[3, j], wt[4, j], wt[5, j] = px - cx_, py - cy_, pz - cz_  # from the box back to the point
    for j in range(_BLK):
        i, jj, k = cell[0, j], cell[1, j], cell[2, j]
        cs[0, j], cs[1, j], cs[2, j], cs[3, j] = v[i, jj, k], v[i, jj, k + 1], v[i, jj + 1, k], v[i, jj + 1, k + 1]
        cs[4, j], cs[5, j] = v[i + 1, jj, k], v[i + 1, jj, k + 1]
        cs[6, j], cs[7, j] = v[i + 1, jj + 1, k], v[i + 1, jj + 1, k + 1]
    for j in range(_BLK):
        c0, c1, c2, c3, c4, c5, c6, c7 = cs[0, j], cs[1, j], cs[2, j], cs[3, j], cs[4, j], cs[5, j], cs[6, j], cs[7, j]
        tx, ty, tz, ex, ey, ez = wt[0, j], wt[1, j], wt[2, j], wt[3, j], wt[4, j], wt[5, j]
        x0, x1, x2, x3 = _lerp(c0, c4, tx), _lerp(c1, c5, tx), _lerp(c2, c6, tx), _lerp(c3, c7, tx)
        y0, y1 = _lerp(x0, x2, ty), _lerp(x1, x3, ty)
        d = _lerp(y0, y1, tz)
        dist = d + np.sqrt(ex * ex + ey * ey + ez * ez)
        gz = y1 - y0
        gy = _lerp(x2 - x0, x3 - x1, tz)
        gx = _lerp(_lerp(c4 - c0, c6 - c2, ty), _lerp(c5 - c1, c7 - c3, ty), tz)
        gx, gy, gz = gx / sx, gy / sy, gz / sz
        r = _F1 / np.sqrt(max(gx * gx + gy * gy + gz * gz, _EPS_G2))
        md = -d
        px, py, pz = sp[0, j], sp[1, j], sp[2, j]
        bad = (px != px) | (py != py) | (pz != pz)
        sd[0, j] = _NAN if bad else dist
        sd[1, j] = _NAN if bad else md * (gx * r) - ex
        sd[2, j] = _NAN if bad else md * (gy * r) - ey
        sd[3, j] = _NAN if bad else md * (gz * r) - ez


@numba.njit(_SIG, cache=True, fastmath=False, nogil=True, error_model="numpy")
def state_kernel(xpos, xquat, cvel, com, sensor, ids, roots, cadr, sdf, org, spc, dims, gidx, has_sdf,
                 bp, bq, bl, ba, op, oq, ol, oa, bv, bd, bc):  # pragma: no cover - compiled
    """One env step's world-frame :class:`HoiState` of N envs from MuJoCo's arrays.

    Inputs (float64, any strides): xpos, subtree_com (N, nbody, 3) m; xquat (N, nbody, 4) wxyz; cvel (N, nbody, 6)
    [ang rad/s, lin m/s] at the subtree CoM; sensordata (N, nsensordata).  ``ids`` (B + 1,) the bodies read (the
    embodiment's B, then the object), ``roots`` (B + 1,) their subtree-root bodies (the cvel reference point);
    ``cadr`` (B,) each body's object-contact sensor address, or (0,) for no sensors (contact 0).  ``sdf`` (K, Nx, Ny,
    Nz) float32 m object-frame grids with ``org``, ``spc`` (K, 3) m and ``dims`` (K, 3) (as a stacked
    :class:`interprior.geometry.sdf.SdfGrid`); env n reads grid ``gidx[n]`` (its object shape), when ``has_sdf``
    (else nearest vectors and distances are 0).
    Outputs (float32, C order): the :class:`HoiState` fields bp, bl, ba, bv (N, B, 3), bq (N, B, 4), op, ol, oa (N, 3),
    oq (N, 4), bd, bc (N, B).  Body-origin velocity = cvel_lin + ang x (xpos - subtree_com[root]).
    """
    n_env, nb = bp.shape[0], bp.shape[1]
    has_contact = cadr.shape[0] > 0
    # SDF lookup scratch, one block of bodies (structure of arrays): object-frame points, cells, weights, corners,
    # results (distance, object-frame vector)
    sp, sd = np.zeros((3, _BLK), np.float32), np.zeros((4, _BLK), np.float32)
    cell, wt, cs = np.zeros((3, _BLK), np.int64), np.zeros((6, _BLK), np.float32), np.zeros((8, _BLK), np.float32)
    for n in range(n_env):
        for jb in range(nb + 1):
            i, r = ids[jb], roots[jb]
            px, py, pz = np.float32(xpos[n, i, 0]), np.float32(xpos[n, i, 1]), np.float32(xpos[n, i, 2])
            ax, ay, az = np.float32(cvel[n, i, 0]), np.float32(cvel[n, i, 1]), np.float32(cvel[n, i, 2])
            rx = px - np.float32(com[n, r, 0])
            ry = py - np.float32(com[n, r, 1])
            rz = pz - np.float32(com[n, r, 2])
            lx = np.float32(cvel[n, i, 3]) + (ay * rz - az * ry)
            ly = np.float32(cvel[n, i, 4]) + (az * rx - ax * rz)
            lz = np.float32(cvel[n, i, 5]) + (ax * ry - ay * rx)
            if jb < nb:
                bp[n, jb, 0], bp[n, jb, 1], bp[n, jb, 2] = px, py, pz
                for c in range(4):
                    bq[n, jb, c] = np.float32(xquat[n, i, c])
                bl[n, jb, 0], bl[n, jb, 1], bl[n, jb, 2] = lx, ly, lz
                ba[n, jb, 0], ba[n, jb, 1], ba[n, jb, 2] = ax, ay, az
            else:
                op[n, 0], op[n, 1], op[n, 2] = px, py, pz
                for c in range(4):
                    oq[n, c] = np.float32(xquat[n, i, c])
                ol[n, 0], ol[n, 1], ol[n, 2] = lx, ly, lz
                oa[n, 0], oa[n, 1], oa[n, 2] = ax, ay, az
        w, qx, qy, qz = oq[n, 0], oq[n, 1], oq[n, 2], oq[n, 3]
        ox, oy, oz = op[n, 0], op[n, 1], op[n, 2]
        for b in range(nb):
            bc[n, b] = _F1 if has_contact and sensor[n, cadr[b]] > 0 else _F0
        if not has_sdf:
            for b in range(nb):
                bd[n, b] = _F0
                bv[n, b, 0], bv[n, b, 1], bv[n, b, 2] = _F0, _F0, _F0
            continue
        g = gidx[n]
        v = sdf[g]
        nx, ny, nz = dims[g, 0], dims[g, 1], dims[g, 2]
        gox, goy, goz, sx, sy, sz = org[g, 0], org[g, 1], org[g, 2], spc[g, 0], spc[g, 1], spc[g, 2]
        hx, hy, hz = np.float32(nx - 1) * sx + gox, np.float32(ny - 1) * sy + goy, np.float32(nz - 1) * sz + goz
        for b0 in range(0, nb, _BLK):
            m = min(_BLK, nb - b0)
            # into the object frame (rotation by the conjugate); padding lanes look up the object origin
            for j in range(_BLK):
                sp[0, j], sp[1, j], sp[2, j] = _F0, _F0, _F0
            for j in range(m):
                b = b0 + j
                sp[0, j], sp[1, j], sp[2, j] = _rotate(w, -qx, -qy, -qz, bp[n, b, 0] - ox, bp[n, b, 1] - oy,
                                                       bp[n, b, 2] - oz)
            _sdf_block(v, nx, ny, nz, gox, goy, goz, sx, sy, sz, hx, hy, hz, sp, cell, wt, cs, sd)
            for j in range(m):  # the distance, and the vector rotated back
                b = b0 + j
                bd[n, b] = sd[0, j]
                bv[n, b, 0], bv[n, b, 1], bv[n, b, 2] = _rotate(w, qx, qy, qz, sd[1, j], sd[2, j], sd[3, j])


_FIELDS = ("xpos", "xquat", "cvel", "subtree_com")
_WIDTH = {"xpos": 3, "xquat": 4, "cvel": 6, "subtree_com": 3}
# HoiState fields in order with their per-env trailing shapes ("B" = number of bodies)
_LAYOUT = (("body_pos", ("B", 3)), ("body_quat", ("B", 4)), ("body_lin_vel", ("B", 3)), ("body_ang_vel", ("B", 3)),
           ("obj_pos", (3,)), ("obj_quat", (4,)), ("obj_lin_vel", (3,)), ("obj_ang_vel", (3,)),
           ("body_obj_vec", ("B", 3)), ("body_obj_dist", ("B",)), ("contact", ("B",)))


class FusedStateReader:
    """``reader(backend.fields()) -> HoiState`` (N,) float32 via :func:`state_kernel`, or None where it does not
    apply (fields that are not float64 numpy arrays, e.g. the Warp backend's torch tensors: use the torch path).

    Built once per env from the scene: ``read_ids`` (B + 1,) body ids (embodiment bodies, then the object),
    ``root_ids`` (B + 1,) their subtree roots, ``contact_adr`` (B,) sensor addresses or None, ``sdf`` a
    :class:`interprior.geometry.sdf.SdfGrid` or None (its float16 values are converted to float32 here, once): one
    grid, or K stacked grids with ``grid_index`` (N,) naming each env's (its object shape; the envs' count is then
    fixed at N).  Every call returns a state backed by **new** arrays (one allocation), so states kept across steps
    stay valid.
    """

    def __init__(self, read_ids, root_ids, num_bodies: int, nbody: int, nsensordata: int, contact_adr=None, sdf=None,
                 grid_index=None):
        self.ids = np.ascontiguousarray(read_ids, dtype=np.int64)
        self.roots = np.ascontiguousarray(root_ids, dtype=np.int64)
        self.nb, self.nbody, self.nsensor = int(num_bodies), int(nbody), int(nsensordata)
        if self.ids.shape != (self.nb + 1,) or self.roots.shape != self.ids.shape:
            raise ValueError(f"read_ids / root_ids must have shape ({self.nb + 1},) (the bodies, then the object), "
                             f"got {self.ids.shape} / {self.roots.shape}")
        for name, a, hi in (("read_ids", self.ids, self.nbody), ("root_ids", self.roots, self.nbody)):
            if a.size and (a.min() < 0 or a.max() >= hi):
                raise IndexError(f"{name} must lie in [0, {hi}), got [{a.min()}, {a.max()}]")
        if contact_adr is None:
            self.cadr = np.zeros(0, dtype=np.int64)
        else:
            self.cadr = np.ascontiguousarray(contact_adr, dtype=np.int64)
            if self.cadr.shape != (self.nb,):
                raise ValueError(f"contact_adr must have shape ({self.nb},), got {self.cadr.shape}")
            if self.cadr.size and (self.cadr.min() < 0 or self.cadr.max() >= self.nsensor):
                raise IndexError(f"contact_adr must lie in [0, {self.nsensor}), "
                                 f"got [{self.cadr.min()}, {self.cadr.max()}]")
        self.has_sdf = sdf is not None
        self.gidx = None  # (N,) int64 per env, or None: grid 0 for every env
        if sdf is None:
            self.grid = np.zeros((1, 2, 2, 2), np.float32)  # unread (has_sdf False)
            self.org, self.spc = np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32)
            self.dims = np.full((1, 3), 2, np.int64)
        else:
            as_np = lambda a: a.detach().cpu().numpy() if isinstance(a, torch.Tensor) else np.asarray(a)  # noqa: E731
            lead = 1 if not sdf.batched else None
            vals, org, spc = as_np(sdf.values), as_np(sdf.origin), as_np(sdf.spacing)
            if lead:
                vals, org, spc = vals[None], org[None], spc[None]
            self.grid = np.ascontiguousarray(vals, dtype=np.float32)
            self.org = np.ascontiguousarray(org, dtype=np.float32)
            self.spc = np.ascontiguousarray(spc, dtype=np.float32)
            self.dims = np.ascontiguousarray(np.asarray(as_np(sdf.dims)).reshape(-1, 3), dtype=np.int64)
            k = self.grid.shape[0] if self.grid.ndim == 4 else -1
            if self.grid.ndim != 4 or min(self.grid.shape[1:]) < 2 or self.org.shape != (k, 3) \
                    or self.spc.shape != (k, 3) or self.dims.shape != (k, 3):
                raise ValueError(f"SDF grid must be (Nx, Ny, Nz) or (K, Nx, Ny, Nz), >= 2 per axis, with (3,) or "
                                 f"(K, 3) origin and spacing, got {self.grid.shape}, {self.org.shape}, {self.spc.shape}")
            if (self.dims < 2).any() or (self.dims > np.array(self.grid.shape[1:])).any():
                raise ValueError(f"SDF grid dims {self.dims.tolist()} do not fit its values {self.grid.shape}")
            if lead and tuple(self.dims[0]) != self.grid.shape[1:]:
                raise ValueError(f"SDF grid dims {sdf.dims} do not match its values {self.grid.shape[1:]}")
            if sdf.batched:
                if grid_index is None:
                    raise ValueError("a stacked SDF grid needs grid_index (N,): each env's grid")
                self.gidx = np.ascontiguousarray(as_np(grid_index), dtype=np.int64)
                if self.gidx.ndim != 1 or (self.gidx.size and (self.gidx.min() < 0 or self.gidx.max() >= k)):
                    raise IndexError(f"grid_index must be (N,) in [0, {k}), got {self.gidx.shape}")
        self._tails = [tuple(self.nb if d == "B" else d for d in shape) for _, shape in _LAYOUT]
        self._sizes = [int(np.prod(t)) for t in self._tails]

    def __call__(self, f: dict) -> HoiState | None:
        arrs = [f[k] for k in _FIELDS] + [f["sensordata"]]
        if not all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in arrs):
            return None
        n = arrs[0].shape[0]
        for k, a in zip(_FIELDS, arrs, strict=False):
            if a.shape != (n, self.nbody, _WIDTH[k]):
                raise ValueError(f"backend field {k!r} has shape {a.shape}, expected ({n}, {self.nbody}, {_WIDTH[k]})")
        if arrs[4].shape != (n, self.nsensor):
            raise ValueError(f"backend field 'sensordata' has shape {arrs[4].shape}, expected ({n}, {self.nsensor})")
        if self.gidx is None:
            gidx = np.zeros(n, np.int64)
        elif self.gidx.shape != (n,):
            raise ValueError(f"grid_index has {self.gidx.shape[0]} envs, the backend fields {n}")
        else:
            gidx = self.gidx
        buf = np.empty(n * sum(self._sizes), dtype=np.float32)  # one allocation, carved into C-order fields
        out, o = {}, 0
        for (name, _), tail, size in zip(_LAYOUT, self._tails, self._sizes, strict=True):
            out[name] = buf[o:o + n * size].reshape((n,) + tail)
            o += n * size
        state_kernel(*arrs, self.ids, self.roots, self.cadr, self.grid, self.org, self.spc, self.dims, gidx, self.has_sdf,
                     *(out[name] for name, _ in _LAYOUT))
        return HoiState(**{k: torch.from_numpy(v) for k, v in out.items()})
