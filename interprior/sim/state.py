"""The human-object state shared by observations, goals, rewards and terminations.

One small dataclass of named torch tensors, so no kernel ever slices magic column ranges.  Every field has
arbitrary leading dimensions ``(...)`` (``(N,)`` for N environments, ``(N, G)`` for G goal frames) and then
its own trailing shape; ``B`` is the number of human / robot rigid bodies (52 for the SMPL-X humanoid, 39
for the 39-body G1).  All quantities are in the **world frame** (z-up, metres, seconds, wxyz quaternions):
the heading-frame normalisation happens in :mod:`interprior.sim.observations` and
:mod:`interprior.sim.goals`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch


def vec_norm(v: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last axis, ``sqrt(sum(v * v))``: (..., 3) -> (...).

    Measured 30-100x faster than ``torch.linalg.vector_norm(dim=-1)`` on (1024, 52, 3) CPU tensors (torch 2.13),
    whose reduction kernel is slow for a short last axis.
    """
    return (v * v).sum(-1).sqrt()


@dataclass
class HoiState:
    """Human + object + interaction state, world frame.

    Fields (shape after the leading dims ``...``):
      body_pos (B, 3) m; body_quat (B, 4) wxyz; body_lin_vel (B, 3) m/s; body_ang_vel (B, 3) rad/s;
      obj_pos (3,) m; obj_quat (4,) wxyz; obj_lin_vel (3,) m/s; obj_ang_vel (3,) rad/s;
      body_obj_vec (B, 3) m: from each body origin to the nearest object surface point;
      body_obj_dist (B,) m: signed distance of each body origin to the object (negative inside);
      contact (B,) float in {0, 1}: the body touches the object (floor contacts excluded).
    """

    body_pos: torch.Tensor
    body_quat: torch.Tensor
    body_lin_vel: torch.Tensor
    body_ang_vel: torch.Tensor
    obj_pos: torch.Tensor
    obj_quat: torch.Tensor
    obj_lin_vel: torch.Tensor
    obj_ang_vel: torch.Tensor
    body_obj_vec: torch.Tensor
    body_obj_dist: torch.Tensor
    contact: torch.Tensor

    @property
    def num_bodies(self) -> int:
        return int(self.body_pos.shape[-2])

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return tuple(self.obj_pos.shape[:-1])

    def map(self, fn) -> HoiState:
        """Apply ``fn`` to every tensor (e.g. indexing the leading dims, ``.to(device)``)."""
        return HoiState(**{f.name: fn(getattr(self, f.name)) for f in fields(self)})

    def index(self, idx) -> HoiState:
        """Index the leading dimensions: ``state.index(env_ids)``."""
        return self.map(lambda t: t[idx])

    def to(self, *args, **kwargs) -> HoiState:
        return self.map(lambda t: t.to(*args, **kwargs))

    def clone(self) -> HoiState:
        return self.map(lambda t: t.clone())

    @staticmethod
    def stack(states: list[HoiState], dim: int = 0) -> HoiState:
        return HoiState(**{f.name: torch.stack([getattr(s, f.name) for s in states], dim) for f in fields(HoiState)})

    @staticmethod
    def zeros(batch_shape: tuple[int, ...], num_bodies: int, dtype=torch.float32, device=None) -> HoiState:
        """An all-zero state with identity quaternions."""
        z = lambda *s: torch.zeros(*batch_shape, *s, dtype=dtype, device=device)  # noqa: E731
        bq, oq = z(num_bodies, 4), z(4)
        bq[..., 0] = 1.0
        oq[..., 0] = 1.0
        return HoiState(
            body_pos=z(num_bodies, 3), body_quat=bq, body_lin_vel=z(num_bodies, 3), body_ang_vel=z(num_bodies, 3),
            obj_pos=z(3), obj_quat=oq, obj_lin_vel=z(3), obj_ang_vel=z(3),
            body_obj_vec=z(num_bodies, 3), body_obj_dist=z(num_bodies), contact=z(num_bodies),
        )


def state_from_sequence(seq, dtype=torch.float32, device=None) -> HoiState:
    """A reference :class:`HoiState` with leading dim (T,) from a :class:`interprior.reference.schema.Sequence`.

    Interaction terms come from ``seq.contact`` when present: ``nearest`` (world vectors) and
    ``signed_distance``; otherwise the vector from each body to the object origin stands in (documented
    approximation, distance = its length).  Contact labels {-1, 0, 1} become {0, 0, 1}; use
    :func:`contact_labels` for the tri-state labels the contact reward wants.
    """
    t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype, device=device)  # noqa: E731
    h, o = seq.human, seq.object
    body_pos = t(h.body_pos)
    c = seq.contact
    if c is not None and c.nearest is not None:
        vec = t(c.nearest)
    else:
        vec = t(o.pos)[:, None, :] - body_pos
    if c is not None and c.signed_distance is not None:
        dist = t(c.signed_distance)
    else:
        dist = vec_norm(vec)
    contact = (t(c.body) > 0).to(dtype) if c is not None else torch.zeros_like(dist)
    return HoiState(
        body_pos=body_pos, body_quat=t(h.body_quat), body_lin_vel=t(h.body_lin_vel), body_ang_vel=t(h.body_ang_vel),
        obj_pos=t(o.pos), obj_quat=t(o.quat), obj_lin_vel=t(o.lin_vel), obj_ang_vel=t(o.ang_vel),
        body_obj_vec=vec, body_obj_dist=dist, contact=contact,
    )


def contact_labels(seq, dtype=torch.float32, device=None) -> torch.Tensor:
    """Tri-state reference contact labels (T, B) in {-1 no contact, 0 unknown, 1 contact}; zeros if absent."""
    if seq.contact is None:
        return torch.zeros(seq.human.body_pos.shape[:2], dtype=dtype, device=device)
    return torch.as_tensor(np.asarray(seq.contact.body), dtype=dtype, device=device)
