"""Observation x_t of the paper (Sec. 3.1) as pure, batched torch kernels.

x_t = [human r, theta, r_dot, theta_dot | object r, theta, r_dot, theta_dot | D_t, C_t], every continuous
quantity expressed in the **root-centric heading frame**: the frame whose origin is the root (body 0) projected
on the floor (x, y of the root, z = 0) and whose rotation is the yaw of the root (rotation about world +z
only, :func:`interprior.geometry.rotations.heading_quat`).  Heights therefore stay absolute (metres above the
floor), the root's planar position is zero and its yaw is removed.

Per body (``B`` = 52 for the SMPL-X humanoid, 39 for the 39-body G1) the observation has one element of each
human term and of ``D_t`` / ``C_t``; ``D_t`` is the heading-frame vector from the body to the nearest object
surface point (``B x 3``, as the paper's ``D_t in R^{39x3}`` for G1) plus its signed distance, and ``C_t`` the
body-object contact flag from MuJoCo contacts (not the floor).

Everything is vectorised over ``(N, B)``: no Python loop over environments or bodies.  On the CPU,
:func:`observation_vector` runs the fused numba kernel (:mod:`interprior.sim._fused_numba`, one pass writing the
flat x_t rows) when numba is installed; :func:`compute_observation` + :func:`flatten_observation` are the
reference implementation and the fallback (GPU tensors, autograd, float64, no numba; tested equal).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import fields

import numpy as np
import torch

from interprior.geometry import rotations as R
from interprior.sim.state import HoiState

#: Observation keys in the order :func:`flatten_observation` concatenates them, with the per-env shape
#: (``B`` = number of bodies).
OBS_LAYOUT: dict[str, tuple[str, ...]] = {
    "body_pos": ("B", "3"),  # m, heading frame, root xy removed, z absolute
    "body_rot": ("B", "6"),  # tangent-normal 6D of heading^-1 * q
    "body_lin_vel": ("B", "3"),  # m/s, heading frame
    "body_ang_vel": ("B", "3"),  # rad/s, heading frame
    "obj_pos": ("3",),
    "obj_rot": ("6",),
    "obj_lin_vel": ("3",),
    "obj_ang_vel": ("3",),
    "body_obj_vec": ("B", "3"),  # m, heading frame, body -> nearest object surface point
    "body_obj_dist": ("B", "1"),  # m, signed (negative inside the object)
    "contact": ("B", "1"),  # {0, 1}
}


def heading_frame(root_pos: torch.Tensor, root_quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Origin (..., 3) [m, world; z = 0] and inverse-yaw quaternion (..., 4) of the root-centric heading frame."""
    origin = torch.cat([root_pos[..., :2], torch.zeros_like(root_pos[..., 2:])], dim=-1)
    return origin, R.heading_inverse_quat(root_quat)


def heading_cos_sin(root_quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """cos and sin (...,) of the root's heading (yaw about +z, :func:`rotations.heading_angle`)."""
    yaw = R.heading_angle(root_quat)
    return torch.cos(yaw), torch.sin(yaw)


def heading_rotate(v: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Express world vectors ``v (..., 3)`` in the heading frame: rotate by -yaw about +z.

    ``cos``/``sin`` must broadcast against ``v[..., 0]``.  Equal to
    ``quat_rotate(heading_inverse_quat(root_quat), v)`` (tested), but a planar rotation costs 4 multiplies per
    vector instead of a quaternion sandwich, which matters at (N, G, B) = (1024, 5, 52).
    """
    x, y = v[..., 0], v[..., 1]
    return torch.stack([cos * x + sin * y, cos * y - sin * x, v[..., 2]], dim=-1)


def to_heading_frame(state: HoiState, origin: torch.Tensor, inv_yaw: torch.Tensor) -> dict[str, torch.Tensor]:
    """Express a world-frame state in a heading frame given by ``origin (..., 3)`` and ``inv_yaw (..., 4)``.

    Returns positions (m) relative to ``origin`` and rotated by ``inv_yaw``, quaternions ``inv_yaw * q``, and
    velocities / interaction vectors rotated by ``inv_yaw``.  Keys: body_pos, body_quat, body_lin_vel,
    body_ang_vel (..., B, ·); obj_pos, obj_quat, obj_lin_vel, obj_ang_vel (..., ·); body_obj_vec (..., B, 3).
    (Reference implementation with quaternions; :func:`compute_observation` uses the planar fast path.)
    """
    ib = inv_yaw.unsqueeze(-2)  # broadcast over bodies
    ob = origin.unsqueeze(-2)
    return {
        "body_pos": R.quat_rotate(ib, state.body_pos - ob),
        "body_quat": R.quat_mul(ib, state.body_quat),
        "body_lin_vel": R.quat_rotate(ib, state.body_lin_vel),
        "body_ang_vel": R.quat_rotate(ib, state.body_ang_vel),
        "obj_pos": R.quat_rotate(inv_yaw, state.obj_pos - origin),
        "obj_quat": R.quat_mul(inv_yaw, state.obj_quat),
        "obj_lin_vel": R.quat_rotate(inv_yaw, state.obj_lin_vel),
        "obj_ang_vel": R.quat_rotate(inv_yaw, state.obj_ang_vel),
        "body_obj_vec": R.quat_rotate(ib, state.body_obj_vec),
    }


def compute_observation(state: HoiState) -> dict[str, torch.Tensor]:
    """The paper's x_t for a batch of states with leading dims ``(...)`` (usually ``(N,)``).

    Args:
      state: world-frame :class:`HoiState`; body 0 is the root (pelvis).
    Returns:
      dict with the keys and per-env shapes of :data:`OBS_LAYOUT` (float tensors, leading dims kept).
    The rotation features are the tangent-normal 6D of ``heading^-1 * q``, i.e. the world x and z axes of each
    frame expressed in the heading frame.
    """
    root = state.body_pos[..., 0, :]
    c, s = heading_cos_sin(state.body_quat[..., 0, :])
    origin = torch.cat([root[..., :2], torch.zeros_like(root[..., 2:])], dim=-1)
    nb = state.body_pos.shape[-2]
    # one planar rotation for every body vector: [pos, lin_vel, ang_vel, obj_vec, x-axis, z-axis] (..., B, 6, 3)
    axes_b = R.tan_norm(state.body_quat).unflatten(-1, (2, 3))
    vb = torch.cat([torch.stack([state.body_pos - origin.unsqueeze(-2), state.body_lin_vel, state.body_ang_vel,
                                 state.body_obj_vec], dim=-2), axes_b], dim=-2)
    vb = heading_rotate(vb, c[..., None, None], s[..., None, None])
    axes_o = R.tan_norm(state.obj_quat).unflatten(-1, (2, 3))
    vo = torch.cat([torch.stack([state.obj_pos - origin, state.obj_lin_vel, state.obj_ang_vel], dim=-2), axes_o], -2)
    vo = heading_rotate(vo, c[..., None], s[..., None])
    return {
        "body_pos": vb[..., 0, :],
        "body_rot": vb[..., 4:6, :].reshape(*vb.shape[:-3], nb, 6),
        "body_lin_vel": vb[..., 1, :],
        "body_ang_vel": vb[..., 2, :],
        "obj_pos": vo[..., 0, :],
        "obj_rot": vo[..., 3:5, :].reshape(*vo.shape[:-2], 6),
        "obj_lin_vel": vo[..., 1, :],
        "obj_ang_vel": vo[..., 2, :],
        "body_obj_vec": vb[..., 3, :],
        "body_obj_dist": state.body_obj_dist.unsqueeze(-1),
        "contact": state.contact.unsqueeze(-1),
    }


# ------------------------------------------------------------------------------------ fused CPU path
_FUSED = None


def fused_kernels():
    """The compiled kernel module :mod:`interprior.sim._fused_numba`, or None where numba is missing or the
    environment variable ``INTERPRIOR_SIM_FUSED=0`` turns the fused path off (the torch kernels run then)."""
    global _FUSED
    if _FUSED is None:
        _FUSED = False
        if os.environ.get("INTERPRIOR_SIM_FUSED", "1") != "0":
            try:
                from interprior.sim import _fused_numba as mod

                _FUSED = mod
            except ImportError:  # numba not installed
                pass
            except Exception as exc:  # pragma: no cover - e.g. no writable numba cache location
                warnings.warn(f"fused sim kernels unavailable ({exc}); using the torch kernels", stacklevel=2)
    return _FUSED or None


def state_arrays(state: HoiState) -> tuple[np.ndarray, ...] | None:
    """The fields of ``state`` as float32 numpy views (zero-copy, strides kept: the kernels read any layout), in
    :class:`HoiState` field order (what the fused kernels take); None if any is not a float32 CPU tensor without grad
    (the fused kernels then do not apply)."""
    out = []
    for f in fields(HoiState):
        t = getattr(state, f.name)
        if t.dtype != torch.float32 or t.device.type != "cpu" or t.requires_grad:
            return None
        out.append(t.numpy())
    # the kernels do not bounds-check: every field must have the layout of HoiState's docstring
    lead, nb = out[0].shape[:1], out[0].shape[1]
    want = [(nb, 3), (nb, 4), (nb, 3), (nb, 3), (3,), (4,), (3,), (3,), (nb, 3), (nb,), (nb,)]
    if any(a.shape != lead + w for a, w in zip(out, want, strict=True)):
        raise ValueError(f"HoiState field shapes {[a.shape for a in out]} do not match (N, B, .) with N, B = "
                         f"{lead[0] if lead else None}, {nb}")
    return tuple(out)


def fused_state_pair(sim: HoiState, ref: HoiState, ref_index: torch.Tensor | None = None):
    """``(sim arrays, ref arrays, ridx)`` for a fused reward kernel (:mod:`interprior.sim._fused_reward`) over a
    simulated state (N,) and a reference: with ``ref_index`` (N,) int64, frames of a reference library ``ref`` (F,)
    (read in place, no gather); else ``ref`` (N,) itself (``ridx = arange(N)``).  None where the fused kernels do
    not apply (no numba, other leading dims, broadcasting or mismatched states, non-float32 / GPU / grad tensors): the
    caller runs its torch code.  Raises IndexError for frames outside [0, F) (the kernels do not bounds-check)."""
    k = fused_kernels() if sim.obj_pos.ndim == 2 and ref.obj_pos.ndim == 2 else None
    sa = state_arrays(sim) if k is not None else None
    ra = state_arrays(ref) if sa is not None else None
    if ra is None or ra[0].shape[1:] != sa[0].shape[1:]:
        return None
    n = sa[0].shape[0]
    if ref_index is None:
        if ra[0].shape[0] != n:
            return None
        return sa, ra, np.arange(n, dtype=np.int64)
    if tuple(ref_index.shape) != (n,) or ref_index.device.type != "cpu":
        return None
    ridx = np.ascontiguousarray(ref_index.numpy(), dtype=np.int64)
    if n and (int(ridx.min()) < 0 or int(ridx.max()) >= ra[0].shape[0]):
        raise IndexError(f"reference frame index out of range [0, {ra[0].shape[0]})")
    return sa, ra, ridx


def observation_vector(state: HoiState, fused: bool = True) -> torch.Tensor:
    """Flat x_t ``(N, observation_size(B))`` of world-frame states with leading dim (N,), :data:`OBS_LAYOUT` order.

    ``fused`` (default) uses the one-pass numba kernel when it applies (numba installed, float32 CPU tensors
    without grad, one leading dim); otherwise, and as the reference, ``flatten_observation(compute_observation(s))``.
    """
    k = fused_kernels() if fused and state.obj_pos.ndim == 2 else None
    arrs = state_arrays(state) if k is not None else None
    if arrs is None:
        return flatten_observation(compute_observation(state))
    n, nb = arrs[0].shape[:2]
    out = torch.empty(n, 20 * nb + 15, dtype=torch.float32)
    k.observation_kernel(*arrs, out.numpy())
    return out


def observation_size(num_bodies: int) -> int:
    """Length of the flattened observation for ``num_bodies`` bodies (52 -> 1055, 39 -> 795)."""
    n = 0
    for shape in OBS_LAYOUT.values():
        k = 1
        for s in shape:
            k *= num_bodies if s == "B" else int(s)
        n += k
    return n


def flatten_observation(obs: dict[str, torch.Tensor], batch_dims: int = 1) -> torch.Tensor:
    """Concatenate an observation dict in :data:`OBS_LAYOUT` order -> ``(..., observation_size(B))``."""
    lead = next(iter(obs.values())).shape[:batch_dims]
    return torch.cat([obs[k].reshape(*lead, -1) for k in OBS_LAYOUT], dim=-1)
