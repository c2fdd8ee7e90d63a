"""After the batched solve: sparse object refinement of the frames still inside the object, and the hard floor.

After the whole-batch solve, a few per cent of the frames can keep a collision sample deeper than the tolerance
inside the object (measured on the benchmark clips: the one-sided SDF penalty converges slowly where a rigid body
sits deep in an object and neighbouring samples' gradients disagree).  Running more iterations on every frame
fixes them but costs the whole batch per iteration; here each round

1. evaluates the least clearance ``min_p (sdf(p) - r_p)`` of every frame (all collision samples, swept-sphere
   radii included),
2. takes the frames below ``SolverConfig.refine_below`` (m), dilated by ``refine_pad`` free frames and two more
   *pinned* frames on each side (held at the previous solution, so position, velocity and acceleration stay
   continuous with the untouched frames),
3. solves that sub-problem (contiguous windows, never coupled to one another) with the same terms and the stance
   anchors of the main solve plus one-sided joint-speed rows (``refine_dof_speed``: a window that moves a limb far
   must not do it in the 2-3 frames next to its pinned border), ``refine_iterations`` Gauss-Newton steps, and
   writes the free frames back.

The cost is proportional to the number of refined frames.  Frames never loop in Python.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from interprior.retarget import kinematics as K

PIN_FRAMES = 2  # pinned border frames per side (second differences reach two frames)
PIN_WEIGHT = 30.0  # per variable (m or rad); squared 900 against smoothness weights of ~2


def frame_clearance(tree: K.KinematicTree, prob, x: torch.Tensor, frames: torch.Tensor | None = None,
                    compiled: bool = False) -> torch.Tensor:
    """``(M,)`` m: least clearance ``sdf(centre) - radius`` over the collision samples of each frame of ``x``
    (``frames (M,)`` sorted frame indices, default all) against the problem's object (+inf where no sample is
    within the object's bounding sphere); ``compiled``: numba FK (:func:`interprior.retarget.kinematics.forward`)."""
    from interprior.retarget.solver import _radius, object_near

    f = torch.arange(len(x)) if frames is None else frames
    rad = _radius(prob)
    fk = K.forward(tree, x[f], prob.root_ref[f], compiled)
    pc = K.points_world(fk, prob.col_body, prob.col_local, compiled)
    near, local = object_near(pc, prob.obj_pos[f], prob.obj_rot[f], None if prob.obj_box is None else prob.obj_box[f],
                              prob.obj_radius, rad, compiled)  # fmt: skip
    out = torch.full((len(f),), float("inf"), dtype=x.dtype)
    if len(near[0]):
        sd, _ = prob.sdf(local, f[near[0]])
        out.scatter_reduce_(0, near[0], sd - rad[near[1]], reduce="amin")
    return out


def _dilate(mask: torch.Tensor, k: int) -> torch.Tensor:
    """``mask (T,)`` bool dilated by ``k`` frames on each side."""
    if k <= 0 or not bool(mask.any()):
        return mask.clone()
    m = mask.to(torch.float32)[None, None]
    return torch.nn.functional.max_pool1d(m, 2 * k + 1, stride=1, padding=k)[0, 0] > 0


def _window_starts(sel: torch.Tensor, seq_starts: np.ndarray | None) -> np.ndarray:
    """Positions (in the sub-problem) where a new window starts: the start of every run of ``sel (T,)`` and every
    original sequence start inside a run."""
    idx = torch.nonzero(sel)[:, 0].numpy()
    new = np.ones(len(idx), bool)
    new[1:] = np.diff(idx) > 1
    if seq_starts is not None and len(seq_starts):
        new |= np.isin(idx, np.asarray(seq_starts))
    return np.flatnonzero(new)


def _slice(prob, idx: torch.Tensor, x: torch.Tensor, anchors: torch.Tensor | None, pin: torch.Tensor,
           starts: np.ndarray):
    """The sub-problem of frames ``idx`` (M,) warm-started (and pinned) at ``x[idx]``."""
    per_frame = ("targets", "root_ref", "stance", "stance_drift", "hand_contact", "hand_target", "obj_pos",
                 "obj_rot", "obj_box")  # fmt: skip
    kw = {k: getattr(prob, k)[idx] for k in per_frame if getattr(prob, k) is not None}
    fn = prob.sdf

    def sdf(points: torch.Tensor, frames: torch.Tensor):
        return fn(points, idx[frames])

    return dataclasses.replace(prob, **kw, sdf=sdf, x0=x[idx].clone(), starts=starts, pin_w=pin,
                               stance_anchor=None if anchors is None else anchors[idx], info={})  # fmt: skip


def reseed(x: torch.Tensor, bad: torch.Tensor, seq_starts: np.ndarray | None) -> torch.Tensor:
    """``x (T, n)`` with every ``bad (T,)`` frame replaced by the linear interpolation (in frame index) between the
    nearest good frames before and after it in the same sequence (the one good side where only one exists;
    unchanged where its sequence has no good frame).  A stuck frame then restarts next to a solution that is
    outside the object instead of from inside it."""
    T = len(x)
    seq = torch.zeros(T, dtype=torch.int64)
    if seq_starts is not None and len(seq_starts):
        st = torch.as_tensor(np.asarray(seq_starts, np.int64))
        seq[st[(st > 0) & (st < T)]] = 1
    seq = torch.cumsum(seq, 0)
    t = torch.arange(T)
    good = ~bad
    prev = torch.cummax(torch.where(good, t, torch.full_like(t, -1)), 0).values
    nxt = torch.flip(torch.cummin(torch.flip(torch.where(good, t, torch.full_like(t, T)), [0]), 0).values, [0])
    ok_p = (prev >= 0) & (seq[prev.clamp(min=0)] == seq)
    ok_n = (nxt < T) & (seq[nxt.clamp(max=T - 1)] == seq)
    p, q = prev.clamp(min=0), nxt.clamp(max=T - 1)
    w = torch.where(ok_p & ok_n, (t - p).to(x.dtype) / (q - p).clamp(min=1).to(x.dtype),
                    torch.where(ok_n, 1.0, 0.0).to(x.dtype))
    seeded = x[p] * (1 - w)[:, None] + x[q] * w[:, None]
    use = bad & (ok_p | ok_n)
    return torch.where(use[:, None], seeded, x)


def refine_object(tree: K.KinematicTree, prob, cfg, x: torch.Tensor, anchors: torch.Tensor | None
                  ) -> tuple[torch.Tensor, dict]:
    """``cfg.refine_rounds`` rounds of the refinement above on solution ``x (T, 6+D)``; ``anchors (T,F,S,3)`` the
    main solve's stance targets.  Returns the refined ``x`` and a log (frames refined per round, least clearance
    before and after)."""
    from interprior.retarget.solver import _solve

    sub_cfg = dataclasses.replace(cfg, iterations=cfg.refine_iterations, warmup_iterations=0,
                                  object_in_warmup=True, object_step=cfg.refine_object_step,
                                  dof_speed=cfg.refine_dof_speed, w_dof_speed=cfg.refine_w_dof_speed)  # fmt: skip
    log = {"frames": [], "clearance_before": None, "clearance_after": None}
    clear = frame_clearance(tree, prob, x, compiled=cfg.kernels)
    log["clearance_before"] = float(clear.min())
    for rnd in range(cfg.refine_rounds):
        bad = clear < cfg.refine_below
        if not bool(bad.any()):
            break
        if cfg.refine_reseed:
            x = reseed(x, _dilate(bad, min(1, cfg.refine_pad)), prob.starts)  # stays inside the free frames
        free = _dilate(bad, cfg.refine_pad)
        sel = _dilate(free, PIN_FRAMES)
        idx = torch.nonzero(sel)[:, 0]
        pin = torch.where(free[idx], 0.0, PIN_WEIGHT).to(x.dtype)
        sub = _slice(prob, idx, x, anchors, pin, _window_starts(sel, prob.starts))
        if rnd >= cfg.refine_relax_after:  # still stuck: non-penetration wins, the hand target lets go there
            sub.hand_contact = sub.hand_contact & ~_dilate(bad, 1)[idx, None]
            log["relaxed"] = log.get("relaxed", 0) + int(bad.sum())
        xs, _ = _solve(tree, sub, sub_cfg)
        keep = free[idx]
        x = x.clone()
        x[idx[keep]] = xs[keep]
        log["frames"].append(int(keep.sum()))
        clear[idx[keep]] = frame_clearance(tree, prob, x, idx[keep], cfg.kernels)  # only the refined frames changed
    log["clearance_after"] = float(clear.min())
    return x, log


# ------------------------------------------------------------------------------------------ hard floor
def lift_above_floor(tree: K.KinematicTree, x: torch.Tensor, prob, radius: int = 4, compiled: bool = False,
                     clearance: float = 0.0) -> tuple:
    """Hard floor: raise the root of every frame whose lowest collision sample is below z = ``clearance`` m by that
    depth,
    through a running max (+-``radius`` frames) and a centred mean (+-radius/2) so the correction is smooth and
    still at least the depth on every frame.  Never crosses a sequence start.  ``compiled``: numba FK.
    Returns (x, lift (T,) m)."""
    from interprior.retarget.solver import _radius

    T = x.shape[0]
    fk = K.forward(tree, x, prob.root_ref, compiled)
    low = (fk.pos[:, prob.col_body, 2] + (fk.rot[:, prob.col_body, 2, :] * prob.col_local).sum(-1) - _radius(prob)).min(1).values  # swept-sphere clearance
    need = torch.clamp(clearance - low, min=0)
    if not bool((need > 0).any()):
        return x, need
    seq = torch.zeros(T, dtype=torch.int64)
    if prob.starts is not None and len(prob.starts):
        st = torch.as_tensor(np.asarray(prob.starts, np.int64))
        seq[st[(st > 0) & (st < T)]] = 1
        seq = torch.cumsum(seq, 0)
    t = torch.arange(T)

    def shifted(v: torch.Tensor, sh: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``v[t + sh]`` and whether that frame exists in the same sequence."""
        j = t + sh
        jc = j.clamp(0, T - 1)
        return v[jc], (j >= 0) & (j < T) & (seq[jc] == seq)

    rm = need.clone()  # running max over +-radius frames (loop over offsets, vectorised over frames)
    for k in [o for r in range(1, radius + 1) for o in (r, -r)]:
        v, ok = shifted(need, k)
        rm = torch.maximum(rm, torch.where(ok, v, torch.zeros_like(v)))
    acc, cnt = rm.clone(), torch.ones(T, dtype=x.dtype)
    for k in [o for r in range(1, max(radius // 2, 1) + 1) for o in (r, -r)]:
        v, ok = shifted(rm, k)
        acc = acc + torch.where(ok, v, torch.zeros_like(v))
        cnt = cnt + ok.to(x.dtype)
    lift = torch.maximum(acc / cnt, need)
    x = x.clone()
    x[:, 2] += lift
    return x, lift
