"""Whole-sequence retargeting as one batched Gauss-Newton problem over all frames.

Decision variables per frame ``x_t = [root_pos (3) m, root_rotvec (3) rad, dof_pos (D) rad]`` with the root
orientation ``R_t = R_pelvis,t exp(rotvec_t)`` (root orientation from the source pelvis; the rotation vector is a
small, regularised correction).  The cost, summed over frames t:

* keypoints: ``w_k (p_k(x_t) - target_k,t)`` per world axis group (targets = scaled human keypoints);
* stance (source foot planted): every sole point's xy equals its mean over the stance run plus the source toe's
  own (scaled) creep within the run -- no sliding beyond the source's -- and its z equals 0 (flat on the floor);
* floor: one-sided ``z - r < 0`` on every robot collision sample (swept sphere of radius r) in every frame;
* hand contact: on source contact frames the robot hand point goes to the source hand position expressed in the
  object frame (unscaled) and mapped back through the (scaled-trajectory) object pose;
* object: one-sided ``sd(p) - r < margin`` on robot collision samples, through the object's SDF, from the first
  iteration (a warm-up without it left bodies 17 cm deep in the objects, which the penalty then undid slowly);
* self-collision: one-sided sphere-sphere clearance on limb/torso proxy pairs;
* priors: small pull of dofs to zero and of the root rotation vector to zero;
* smoothness: squared first and second differences of x over time (couples frames);
* joint speed (off in the main solve, on in the object refinement): one-sided first-difference rows on every dof
  beyond ``dof_speed`` rad/frame, folded into the smoothness operator as per-variable weights.

Each iteration builds all residual Jacobians analytically (:mod:`interprior.retarget.kinematics`; rows added
straight into the per-frame blocks by compiled kernels, :mod:`interprior.retarget.normal_eq`), forms the
block-banded normal equations (blocks of size n = 6 + D, bandwidth 2n from the second differences) and solves
them with conjugate gradients preconditioned by the per-frame blocks (:mod:`interprior.retarget.pcg`, batched
Cholesky); cost is linear in T
(measured: scipy's banded Cholesky took 0.65 s per solve at T = 153, PCG a few ms).  Joint limits are hard:
each step is projected onto the box.  Frames never loop in Python.

After the batch solve, :mod:`interprior.retarget.refine` re-solves only the frames still inside the object (the
sparse refinement, a few per cent of the frames) and applies the hard floor projection.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from interprior.retarget import kinematics as K
from interprior.retarget.collision import (
    _object_step_scale,
    _sphere_box_rows,
    box_distance,
    near_object,
    object_near,
)
from interprior.retarget.normal_eq import NormalEquations
from interprior.retarget.pcg import _dot, _smooth_diag, _smooth_grad, _solve_pcg, smoothness_weights

__all__ = ["Problem", "SolverConfig", "solve", "box_distance", "near_object", "object_near", "smoothness_weights",
           "_dot", "_object_step_scale", "_smooth_diag", "_smooth_grad", "_solve_pcg", "_sphere_box_rows"]  # fmt: skip

#: object-frame points (M,3) and their frame indices (M,) -> (signed distance (M,) m, unit outward gradient (M,3))
SdfFn = Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


@dataclass
class SolverConfig:
    iterations: int = 6
    warmup_iterations: int = 2  # keypoints only, before the stance anchors are frozen
    w_keypoint: float = 1.0
    w_stance: float = 40.0  # 25 -> 40 with the refinement: foot sliding back to the 25-without-refinement figure
    w_floor: float = 20.0
    w_hand: float = 8.0  # measured on the benchmark clips: 4 -> 8 halves the contact error, penetration unchanged
    w_object: float = 20.0
    object_margin: float = 0.008  # m, clearance kept at the solver samples (the surface between them sags in)
    object_in_warmup: bool = True  # object term active from the first iteration (no deep embedding to undo)
    object_step: float = 0.0  # m: most inward motion per iteration of a watched sample beyond the margin (0 = off)
    object_zone: float = 0.1  # m: samples within this clearance of the margin are watched by the step guard
    w_self: float = 20.0
    self_margin: float = 0.01  # m
    w_dof_prior: float = 0.03
    w_rot_prior: float = 0.05
    w_vel: float = 0.2  # per frame difference (m or rad)
    w_acc: float = 1.5
    damping: float = 1e-4
    max_step: float = 0.6  # rad/m per frame and iteration (trust region)
    limit_margin: float = 1e-4  # rad inside the joint range
    w_limit: float = 3.0
    dof_speed: float = 0.2  # rad per frame (6 rad/s at 30 Hz): one-sided joint-speed rows beyond it (0 weight = off)
    w_dof_speed: float = 0.0  # main solve
    refine_dof_speed: float = 0.15  # the same in the object refinement's windows (interprior.retarget.refine)
    refine_w_dof_speed: float = 3.0
    limit_band: float = 0.02  # rad
    floor_projection: bool = True  # final hard floor: lift frames whose lowest collision sample is below z = 0
    # m: the hard floor's target height.  The projection works on float32 solver samples and the output is stored in
    # float32 (6e-8 m resolution at 1 m), so a sample lifted to exactly 0 reads 1-2e-7 m below the floor in the
    # metric's float64 FK; 1 um keeps the stored result on or above the floor.
    floor_clearance: float = 1e-6
    cg_iterations: int = 15  # PCG iterations per Gauss-Newton step (8 during the warm-up)
    refine_rounds: int = 4  # sparse object refinement rounds (interprior.retarget.refine), 0 = off
    refine_iterations: int = 4  # Gauss-Newton iterations per round, only on frames still inside the object
    refine_below: float = -0.001  # m: frames whose least sample clearance is below this are refined
    refine_pad: int = 4  # free frames on each side of a refined frame (1 until the joint-speed rows; see docs)
    refine_reseed: bool = True  # restart refined frames from the interpolation of their clean neighbours
    refine_object_step: float = 0.02  # m: the step guard (object_step) during the refinement only
    refine_relax_after: int = 2  # from this round on, frames still inside drop their hand-contact target
    float32: bool = True  # kinematics and Jacobians in float32 (normal equations accumulate in float64)
    kernels: bool = True  # compiled row kernels (interprior.retarget.normal_eq); False = the torch reference path


@dataclass
class Problem:
    """Inputs of one sequence, all float64 torch on CPU.

    ``kp_body (K,)``, ``kp_local (K,3)`` m: robot keypoints; ``targets (T,K,3)`` m world; ``kp_w (K,3)`` weights;
    ``root_ref (T,3,3)``; ``stance (T,F)`` bool per foot, ``stance_drift (T,F,2)`` m the scaled source toe xy minus its
    stance-run mean (a planted foot may creep exactly as much as the source's does, under 1 cm/frame), ``sole_body (F,)``, ``sole_local (F,S,3)`` m;
    ``hand_kp (H,)`` keypoint index of each hand, ``hand_contact (T,H)`` bool, ``hand_target (T,H,3)`` m world;
    ``col_body (P,)``, ``col_local (P,3)`` m, ``col_radius (P,)`` m: collision samples (swept spheres: the clearance
    of a sample is its centre's distance minus its radius; None = radius 0); ``obj_pos (T,3)``, ``obj_rot (T,3,3)``, ``sdf``:
    object pose and SDF (None: no object terms); ``self_pairs``: sphere proxies ``(body (Q,), centre (Q,3) m, radius (Q,) m)``
    and the pairs to keep apart ``(a (M,), b (M,))`` as sphere indices; ``x0 (T, 6+D)`` optional warm start.
    """

    kp_body: torch.Tensor
    kp_local: torch.Tensor
    targets: torch.Tensor
    kp_w: torch.Tensor
    root_ref: torch.Tensor
    stance: torch.Tensor
    stance_drift: torch.Tensor
    sole_body: torch.Tensor
    sole_local: torch.Tensor
    hand_kp: torch.Tensor
    hand_contact: torch.Tensor
    hand_target: torch.Tensor
    col_body: torch.Tensor
    col_local: torch.Tensor
    obj_pos: torch.Tensor | None = None
    obj_rot: torch.Tensor | None = None
    sdf: SdfFn | None = None
    obj_radius: float = 0.0  # m, bounding radius of the object about its frame origin (+ margin)
    obj_box: torch.Tensor | None = None  # (T,2,3) m object-frame box of the SDF grid (low, high corners)
    self_pairs: tuple[torch.Tensor, ...] | None = None
    self_boxes: tuple[torch.Tensor, ...] | None = None  # sphere-box pairs (robot.RobotModel.self_boxes)
    x0: torch.Tensor | None = None
    col_radius: torch.Tensor | None = None  # (P,) m
    stance_anchor: torch.Tensor | None = None  # (T,F,S,3) m sole targets given from the start (else from warm-up)
    pin_w: torch.Tensor | None = None  # (T,) weight pulling every variable of a frame to x0 (refinement borders)
    starts: np.ndarray | None = None  # frame indices where a new sequence starts (batched sequences)
    info: dict = field(default_factory=dict)


def _run_ids(mask: torch.Tensor, seq_starts: np.ndarray | None = None) -> torch.Tensor:
    """Contiguous True runs of ``mask (T,)`` numbered 0,1,...; -1 where False.  A run never continues across a
    sequence start in ``seq_starts`` (frame indices), so batched sequences never share a stance anchor."""
    m = mask.to(torch.int64)
    starts = torch.cat([m[:1], (m[1:] - m[:-1]).clamp(min=0)])
    if seq_starts is not None and len(seq_starts):
        idx = torch.as_tensor(np.asarray(seq_starts, dtype=np.int64))
        idx = idx[(idx > 0) & (idx < len(m))]
        starts[idx] = m[idx]
    ids = torch.cumsum(starts, 0) - 1
    return torch.where(mask, ids, torch.full_like(ids, -1))


def _one_sided(value: torch.Tensor, limit: float) -> torch.Tensor:
    """Active-set weight 1 where ``value < limit`` else 0."""
    return (value < limit).to(value.dtype)


def _stance_anchors(ps: torch.Tensor, run: list[torch.Tensor], drift: torch.Tensor) -> list[torch.Tensor]:
    """Per foot, targets ``(T, S, 3)`` of the sole points ``ps (T, F, S, 3)``: the stance-run mean of xy plus the
    source creep ``drift (T, F, 2)``, and z = 0; rows off stance are unused."""
    T, nf, ns, _ = ps.shape
    out = []
    for f in range(nf):
        ids = run[f]
        m = (ids >= 0).to(ps.dtype)
        nrun = max(int(ids.max()) + 1, 1)
        sums = torch.zeros(nrun, ns, 2, dtype=ps.dtype).index_add_(0, ids.clamp(min=0), ps[:, f, :, :2] * m[:, None, None])
        cnt = torch.zeros(nrun, dtype=ps.dtype).index_add_(0, ids.clamp(min=0), m)
        mean = sums / cnt.clamp(min=1)[:, None, None]
        xy = mean[ids.clamp(min=0)] + drift[:, f, None, :]
        out.append(torch.cat([xy, torch.zeros(T, ns, 1, dtype=ps.dtype)], -1))
    return out


def solve(tree: K.KinematicTree, prob: Problem, cfg: SolverConfig) -> tuple[torch.Tensor, dict]:
    """Retarget one sequence (or a batch, see ``Problem.starts``).  Returns ``x (T, 6+D)`` and a log of
    per-iteration costs.  Runs torch single-threaded (restored afterwards): its tensors are small and intra-op
    threads measured 8x slower wall time on a loaded 2-core machine; parallelism is one worker per core."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        dt = torch.float32 if cfg.float32 else torch.float64
        tree_c, prob_c = K.tree_as(tree, dt), _cast(prob, dt)
        x, log = _solve(tree_c, prob_c, cfg)
        anchors = log.pop("stance_anchor")
        if cfg.refine_rounds and prob_c.sdf is not None:
            from interprior.retarget.refine import refine_object

            x, log["refine"] = refine_object(tree_c, prob_c, cfg, x, anchors)
        lift = torch.zeros(len(x), dtype=dt)
        if cfg.floor_projection:
            from interprior.retarget.refine import lift_above_floor

            x, lift = lift_above_floor(tree_c, x, prob_c, compiled=cfg.kernels, clearance=cfg.floor_clearance)
        log.update(floor_lift_max_m=float(lift.max()) if len(x) else 0.0, floor_lift_frames=int((lift > 0).sum()))
        return x.to(torch.float64), log
    finally:
        torch.set_num_threads(threads)


def _cast(prob: Problem, dtype: torch.dtype) -> Problem:
    """``prob`` with every floating tensor in ``dtype`` (the SDF callable's outputs too)."""
    import dataclasses

    def c(v):
        if isinstance(v, torch.Tensor) and v.is_floating_point():
            return v.to(dtype)
        if isinstance(v, tuple):
            return tuple(c(a) for a in v)
        return v

    out = dataclasses.replace(prob, **{f.name: c(getattr(prob, f.name)) for f in dataclasses.fields(prob)
                                       if f.name not in ("sdf", "info", "starts")})  # fmt: skip
    if prob.sdf is not None:
        fn = prob.sdf

        def sdf(points, frames):
            sd, grad = fn(points, frames)
            return sd.to(dtype), grad.to(dtype)

        out.sdf = sdf
    return out


def _solve(tree: K.KinematicTree, prob: Problem, cfg: SolverConfig) -> tuple[torch.Tensor, dict]:
    T, n = prob.targets.shape[0], tree.num_vars
    DT = prob.targets.dtype
    lo, hi = tree.lower + cfg.limit_margin, tree.upper - cfg.limit_margin
    if prob.x0 is not None:
        x = prob.x0.clone()
    else:
        x = torch.zeros(T, n, dtype=DT)
        x[:, 0:3] = prob.targets[:, 0]
    x[:, 6:] = torch.maximum(torch.minimum(x[:, 6:], hi), lo)
    nf, ns = prob.sole_local.shape[:2]
    sole_body = prob.sole_body.repeat_interleave(ns)
    sole_local = prob.sole_local.reshape(-1, 3)
    run = [_run_ids(prob.stance[:, f], prob.starts) for f in range(nf)]
    rad = _radius(prob)
    log: list[float] = []
    anchors = None if prob.stance_anchor is None else list(prob.stance_anchor.unbind(1))
    mv, ma = smoothness_weights(T, cfg.w_vel, cfg.w_acc, prob.starts)
    mv_t, ma_t = torch.from_numpy(mv), torch.from_numpy(ma)
    cg: list[int] = []
    obj_log: list[tuple[int, float]] = []
    for _it in range(cfg.iterations):
        fk = K.forward(tree, x, prob.root_ref, cfg.kernels)
        ne = NormalEquations(tree, fk, cfg.kernels)
        # keypoints
        pk = K.points_world(fk, prob.kp_body, prob.kp_local, cfg.kernels)
        ne.points(pk, prob.kp_body, prob.targets, (cfg.w_keypoint * prob.kp_w)[None])
        # stance: sole points planted and on the floor (z = 0).  The anchor of each stance run is the run mean
        # of the sole points after the warm-up iterations (feet then follow the scaled source feet), frozen so
        # the rest is a fixed-target least-squares problem.
        ps = K.points_world(fk, sole_body, sole_local, cfg.kernels).reshape(T, nf, ns, 3)
        if anchors is None and _it == cfg.warmup_iterations:
            anchors = _stance_anchors(ps, run, prob.stance_drift)
        if anchors is not None:
            ws = cfg.w_stance * torch.stack([(r >= 0) for r in run], 1).to(DT)  # (T, F)
            ne.points(ps.reshape(T, -1, 3), sole_body, torch.stack(anchors, 1).reshape(T, -1, 3),
                      ws.repeat_interleave(ns, 1)[..., None])  # fmt: skip
        full = _it >= cfg.warmup_iterations  # warm-up: keypoints, hands and priors only
        # floor: every collision point above z = 0 (sparse active set)
        obj_on = prob.sdf is not None and (full or cfg.object_in_warmup)
        pc = K.points_world(fk, prob.col_body, prob.col_local, cfg.kernels) if (full or obj_on) else None
        if full:
            tt, pp = torch.nonzero(pc[..., 2] < rad, as_tuple=True)
            ez = torch.zeros(len(tt), 3, dtype=DT)
            ez[:, 2] = 1.0
            ne.directional(tt, prob.col_body[pp], pc[tt, pp], ez, pc[tt, pp, 2] - rad[pp], cfg.w_floor)
        # hand contact in the object frame
        if prob.hand_contact.any():
            ne.points(pk[:, prob.hand_kp], prob.kp_body[prob.hand_kp], prob.hand_target,
                      cfg.w_hand * prob.hand_contact.to(DT)[..., None])  # fmt: skip
        # object non-penetration through the SDF (sparse active set)
        guard = None  # (rows near the object, allowed inward motion (m)) for the step guard
        if obj_on:
            near, local = object_near(pc, prob.obj_pos, prob.obj_rot, prob.obj_box, prob.obj_radius,
                                      rad + cfg.object_margin, cfg.kernels)  # fmt: skip
            sd_near, grad_near = prob.sdf(local, near[0])
            sd_near = sd_near - rad[near[1]]  # clearance of the swept sphere
            # rows: samples inside the margin; with the step guard also those within object_zone of it
            zone = sd_near < cfg.object_margin + (cfg.object_zone if cfg.object_step > 0 else 0.0)
            tt, pp = near[0][zone], near[1][zone]
            r = sd_near[zone] - cfg.object_margin
            act = r < 0
            obj_log.append((int(act.sum()), float(sd_near.min()) if len(sd_near) else 0.0))
            if len(tt):
                nw = torch.einsum("mij,mj->mi", prob.obj_rot[tt], grad_near[zone])  # world gradient
                rows = (tt, prob.col_body[pp], pc[tt, pp], nw)  # d clearance/dx = nw . dp/dx
                ne.directional(*(v[act] for v in rows), r[act], cfg.w_object)
                if cfg.object_step > 0:
                    guard = (rows, r.clamp(min=0.0) + cfg.object_step)
        # self-collision sphere pairs (sparse active set)
        if prob.self_pairs is not None and full and ne.kern is not None:
            ne.self_collision(prob.self_pairs, prob.self_boxes, cfg.self_margin, cfg.w_self)
        elif prob.self_pairs is not None and full:
            sb, sl, sr, ia, ib = prob.self_pairs
            sw = K.points_world(fk, sb, sl)
            pa, pb = sw[:, ia], sw[:, ib]
            dv = pa - pb
            dist = (dv * dv).sum(-1).sqrt().clamp(min=1e-9)
            gap = dist - sr[ia] - sr[ib]
            tt, qq = torch.nonzero(gap < cfg.self_margin, as_tuple=True)
            if len(tt):
                u = dv[tt, qq] / dist[tt, qq, None]
                ne.directional(tt, sb[ia][qq], pa[tt, qq], u, gap[tt, qq] - cfg.self_margin, cfg.w_self,
                               sb[ib][qq], pb[tt, qq])  # fmt: skip
            if prob.self_boxes is not None:
                tt, ba, bb, p, nw, r = _sphere_box_rows(fk, sw, prob.self_pairs, prob.self_boxes, cfg.self_margin)
                ne.directional(tt, ba, p, nw, r, cfg.w_self, bb, p)
        # joint-limit awareness: one-sided pull back inside [lo + band, hi - band] so the Gauss-Newton step
        # redistributes motion to free joints instead of pushing into a limit it will be clamped at
        over = torch.clamp(x[:, 6:] - (hi - cfg.limit_band), min=0) + torch.clamp(x[:, 6:] - (lo + cfg.limit_band), max=0)
        ne.add_diag(slice(6, n), cfg.w_limit * over, cfg.w_limit * (over != 0).to(DT))
        if prob.pin_w is not None:  # refinement: border frames held at their previous solution
            pw = prob.pin_w[:, None].expand(T, n)
            ne.add_diag(slice(0, n), pw * (x - prob.x0), pw)
        # priors: dofs towards zero, root rotation correction towards the source pelvis
        ne.add_diag(slice(6, n), cfg.w_dof_prior * x[:, 6:], torch.full_like(x[:, 6:], cfg.w_dof_prior))
        ne.add_diag(slice(3, 6), cfg.w_rot_prior * x[:, 3:6], torch.full_like(x[:, 3:6], cfg.w_rot_prior))
        xd = x.to(torch.float64)
        mv_it, vel_g, vel_cost = _dof_speed_rows(xd, mv, cfg)
        sg = _smooth_grad(xd, mv_t if mv_it is mv else torch.from_numpy(mv_it), ma_t) + vel_g
        # logged cost: the smoothness term with its own weights plus the joint-speed rows' cost (sg holds both)
        smooth = sg if mv_it is mv else _smooth_grad(xd, mv_t, ma_t)
        log.append(ne.cost + vel_cost + float((xd * smooth).sum()))
        ne.finish()
        H = ne.H
        H.diagonal(dim1=1, dim2=2).add_(cfg.damping)
        d, cg_it = _solve_pcg(H.numpy(), (ne.g.to(torch.float64) + sg).numpy(), mv_it, ma,
                              max_iter=cfg.cg_iterations if full else 8)
        d = torch.from_numpy(d).to(DT)
        cg.append(cg_it)
        norm = (d * d).sum(-1, keepdim=True).sqrt()
        d = d * torch.clamp(cfg.max_step / norm.clamp(min=1e-12), max=1.0)
        if guard is not None:
            rows, allowed = guard
            d = d * _object_step_scale(d, rows[0], ne.directional_dot(*rows, d), allowed)[:, None]
        x = x + d
        x[:, 6:] = torch.maximum(torch.minimum(x[:, 6:], hi), lo)
    anchor = torch.stack(anchors, 1) if anchors is not None else None
    return x, {"cost": log, "cg_iterations": cg, "object_rows_min_clearance": obj_log, "stance_anchor": anchor}


def _dof_speed_rows(x: torch.Tensor, mv: np.ndarray, cfg: SolverConfig) -> tuple[np.ndarray, torch.Tensor, float]:
    """One-sided joint-speed rows ``w (dq - clamp(dq, -v, v))`` on the per-frame dof differences ``dq`` of
    ``x (T, n)`` float64 beyond ``v = cfg.dof_speed`` rad/frame (never across a sequence start, where ``mv`` is 0).
    They are first differences, so they join the smoothness operator: returns the per-variable first-difference
    weights ``(T-1, n)`` (``mv`` itself when no row is active), the constant part of their gradient ``(T, n)`` and
    their cost.  Measured on the benchmark clips: the sparse object refinement moves an arm by up to 1 rad
    inside a window pinned at its borders, and without these rows that transition happened within 2-3 frames
    (11 rad/s peaks)."""
    T, n = x.shape
    zero = torch.zeros(T, n, dtype=x.dtype)
    if cfg.w_dof_speed <= 0 or T < 2:
        return mv, zero, 0.0
    dq = x[1:, 6:] - x[:-1, 6:]
    lim = dq.clamp(-cfg.dof_speed, cfg.dof_speed)
    act = (dq != lim) & torch.from_numpy(mv > 0)[:, None]
    if not bool(act.any()):
        return mv, zero, 0.0
    w2 = cfg.w_dof_speed**2
    wv = np.repeat(mv[:, None], n, 1)
    wv[:, 6:] += w2 * act.numpy()
    c = torch.where(act, lim, torch.zeros_like(lim)) * w2  # gradient of w2 (dq - lim)^2 / 2 minus its dq part
    zero[1:, 6:] -= c
    zero[:-1, 6:] += c
    return wv, zero, float((w2 * torch.where(act, dq - lim, torch.zeros_like(dq)) ** 2).sum())


def _radius(prob: Problem) -> torch.Tensor:
    """``(P,)`` m swept-sphere radii of the collision samples (zeros when the problem carries none)."""
    if prob.col_radius is None:
        return torch.zeros(len(prob.col_body), dtype=prob.col_local.dtype)
    return prob.col_radius.to(prob.col_local.dtype)
