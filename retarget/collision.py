"""Geometry of the solver's contact terms (torch): which collision samples can touch the object (grid-box culling,
optionally fused in numba), the exact sphere-box distance of the self-collision pairs (the torch reference rows;
the compiled path is :func:`interprior.retarget._rows_numba.self_collision_kernel`) and the object step guard.

World frame z-up, metres; object-frame positions are ``R' (p - o)`` for the object pose ``(o, R)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from interprior.retarget import kinematics as K


def box_distance(q: torch.Tensor, half: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Signed distance (m, negative inside) of box-frame points ``q (..., 3)`` to boxes of half extents
    ``half (..., 3)`` m, and the unit outward normal (box frame)."""
    d = q.abs() - half
    out = d.clamp(min=0)
    outside = (out * out).sum(-1).sqrt()
    inside = d.max(-1).values.clamp(max=0)
    n_in = torch.nn.functional.one_hot(d.argmax(-1), 3).to(q.dtype)
    n = torch.where((outside > 0)[..., None], out / outside.clamp(min=1e-12)[..., None], n_in) * torch.sign(q)
    return outside + inside, n


def _sphere_box_rows(fk, sw, self_pairs, self_boxes, margin):
    """Self-collision rows of the sphere-box pairs where a sphere is closer than ``margin`` to a box primitive of
    another body (exact box distance: sphere proxies of a box round its edges by 0.4 r, which let forearms sink
    1-2 cm into the G1 torso box on the benchmark clips): ``(frames (M,), sphere body (M,), box body (M,),
    sphere centre (M,3) m, world box normal (M,3), residual (M,) m)``; the row's Jacobian is the normal times the
    centre's motion on the sphere body minus the same point's motion on the box body."""
    sb, _, sr = self_pairs[:3]
    box_body, box_pos, box_rot, box_half, sa, kb = self_boxes
    bb = box_body[kb]
    rb = fk.rot[:, bb] @ box_rot[kb].to(sw.dtype)  # (T, M, 3, 3) box axes in world
    ob = fk.pos[:, bb] + (fk.rot[:, bb] @ box_pos[kb].to(sw.dtype)[:, :, None])[..., 0]
    c = sw[:, sa]
    q = ((c - ob)[..., None, :] @ rb)[..., 0, :]  # box frame
    dist, n = box_distance(q, box_half[kb].to(sw.dtype))
    gap = dist - sr[sa]
    tt, qq = torch.nonzero(gap < margin, as_tuple=True)
    nw = (rb[tt, qq] @ n[tt, qq, :, None])[..., 0]
    return tt, sb[sa[qq]], bb[qq], c[tt, qq], nw, gap[tt, qq] - margin


def _object_step_scale(d: torch.Tensor, frames: torch.Tensor, change: torch.Tensor, allowed: torch.Tensor
                       ) -> torch.Tensor:
    """``(T,)`` factors <= 1 on the step ``d (T, n)`` so that no watched sample moves inward (predicted clearance
    change ``change (M,)`` = ``J (M, n) . d[frames]``) by more than ``allowed (M,)`` m in one iteration.  A sample that would jump
    deep into a thin part (a table top entered through its edge) lands where the SDF gradient points to the far
    faces and gets stuck between them; stopped at the surface, its gradient still points back out."""
    inward = -change
    ratio = torch.where(inward > allowed, allowed / inward.clamp(min=1e-12), torch.ones_like(inward))
    return torch.ones(len(d), dtype=d.dtype).scatter_reduce_(0, frames, ratio, reduce="amin")


def object_near(pc: torch.Tensor, obj_pos: torch.Tensor, obj_rot: torch.Tensor, obj_box: torch.Tensor | None,
                obj_radius: float, reach: torch.Tensor, compiled: bool = False
                ) -> tuple[tuple[torch.Tensor, torch.Tensor], torch.Tensor]:
    """The samples ``pc (T,P,3)`` m (world) that can be within ``reach (P,)`` m of the object posed at ``obj_pos
    (T,3)`` m / ``obj_rot (T,3,3)``: ``((frame (M,), sample (M,)), object-frame position (M,3) m)``, frame-major, by
    :func:`near_object`'s rule.  ``compiled`` (and a grid box): transform and box test fused in one numba pass
    (:func:`interprior.retarget._kin_numba.object_near_kernel`) instead of the (T,P,3) torch temporaries."""
    kern = K.compiled_kernels() if compiled and obj_box is not None else None
    if kern is None:
        local = (pc - obj_pos[:, None]) @ obj_rot  # object frame, row vectors
        near = near_object(_BoxOnly(obj_box, obj_radius), local, reach)
        return near, local[near]
    dt = np.float32 if pc.dtype == torch.float32 else np.float64
    args = tuple(np.ascontiguousarray(a.numpy(), dtype=dt) for a in (pc, obj_pos, obj_rot, obj_box,
                                                                       torch.broadcast_to(reach, pc.shape[1:2])))
    counts = np.empty(len(pc), np.int64)
    kern.object_near_kernel(*args, counts)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    m = int(counts.sum())
    frames, samples = torch.empty(m, dtype=torch.int64), torch.empty(m, dtype=torch.int64)
    local = torch.empty(m, 3, dtype=pc.dtype)
    kern.object_near_fill_kernel(*args, offsets, frames.numpy(), samples.numpy(), local.numpy())
    return (frames, samples), local


@dataclass
class _BoxOnly:
    """The two fields of :class:`Problem` that :func:`near_object` reads."""

    obj_box: torch.Tensor | None
    obj_radius: float


def near_object(prob, local: torch.Tensor, reach) -> tuple[torch.Tensor, torch.Tensor]:
    """``(frame, sample)`` indices of the object-frame samples ``local (T,P,3)`` m that can be within ``reach`` m
    of the object: inside its SDF grid box grown by ``reach`` (outside, the lookup is at least the padding plus
    the distance to the box), else inside its bounding sphere (``obj_radius + reach``).  The box is several
    times smaller than the sphere for flat or long objects, so fewer samples go to the SDF lookup."""
    reach = torch.as_tensor(reach, dtype=local.dtype)
    if reach.ndim:  # per sample (P,)
        reach = reach[None, :, None]
    if prob.obj_box is not None:
        lo, hi = prob.obj_box[:, None, 0] - reach, prob.obj_box[:, None, 1] + reach
        return torch.nonzero(((local > lo) & (local < hi)).all(-1), as_tuple=True)
    r = reach[..., 0] if reach.ndim else reach
    return torch.nonzero((local * local).sum(-1) < (prob.obj_radius + r) ** 2, as_tuple=True)
