"""Goal conditioning (paper Sec. 3.1, supplementary C): horizons, body-wise masks, masked residual encoding.

* Horizons (C.1): short-horizon offsets K = {1, 2, 4, 16} frames and one long-horizon offset L in [1, 128] that is
  drawn at episode start, decremented every control step and redrawn when it reaches zero.
* Masks (C.2): one Bernoulli bit per rigid body and channel: ``human`` (the body's position, rotation and
  velocities), ``interaction`` (the body's D and C entries, revealed together) and ``object`` (the object's
  pose and velocities).  Visibility probabilities 0.1 / 0.1 / 0.5.  Masks persist in time: each bit is redrawn
  with probability ``p_reset`` = 0.01 per step (a first-order Markov chain whose stationary law is the
  Bernoulli itself) and kept otherwise.
* Task masks (C.3): snapshot, trajectory, contact and full (the expert's unmasked reference).
* Masked residual encoding: ``y~ = m * Delta(y_{t+k}, x_t)``; Delta = subtraction for Euclidean terms and the log
  map for rotations, all expressed in x_t's root-centric heading frame (see :mod:`interprior.sim.observations`).

Goal tensors carry a goal axis ``G = len(K) + 1`` (the short offsets in order, then L).  All kernels are batched
over ``(N, G, B)`` with no Python loop over environments or bodies.  :func:`library_goal_tokens` (what the env
calls) runs the fused numba kernel on the CPU (:mod:`interprior.sim._fused_numba`: gathers the goal frames from
the reference library and writes both token sets in one pass); :func:`goal_residual` + :func:`goal_tokens` are
the reference implementation and the fallback (tested equal).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from interprior.geometry import rotations as R
from interprior.sim.observations import fused_kernels, heading_cos_sin, heading_rotate, state_arrays
from interprior.sim.state import HoiState

SHORT_OFFSETS: tuple[int, ...] = (1, 2, 4, 16)
MAX_LONG_HORIZON = 128
#: Features per human body in the residual: dpos 3, drot (log map) 3, dlin_vel 3, dang_vel 3.
HUMAN_FEATURES = 12
#: Features of the object: the same four 3-vectors.
OBJECT_FEATURES = 12
#: Features per body of the interaction residual: dvec 3, ddist 1, dcontact 1.
INTERACTION_FEATURES = 5
TASKS = ("full", "random", "snapshot", "trajectory", "contact")


@dataclass(frozen=True)
class MaskConfig:
    """Visibility probabilities of supplementary C.2 and the per-step redraw probability."""

    p_human: float = 0.1
    p_interaction: float = 0.1
    p_object: float = 0.5
    p_reset: float = 0.01


@dataclass
class GoalMasks:
    """Boolean goal masks: human (N, G, B), interaction (N, G, B), object (N, G); True = revealed."""

    human: torch.Tensor
    interaction: torch.Tensor
    object: torch.Tensor

    def map(self, fn) -> GoalMasks:
        return GoalMasks(**{f.name: fn(getattr(self, f.name)) for f in fields(self)})


# ------------------------------------------------------------------------------------------ horizons
def sample_long_horizon(n: int, max_horizon: int = MAX_LONG_HORIZON, generator=None, device=None) -> torch.Tensor:
    """Uniform integer offsets L in [1, max_horizon] (frames), shape (n,) int64."""
    return torch.randint(1, max_horizon + 1, (n,), generator=generator, device=device)


def step_long_horizon(L: torch.Tensor, max_horizon: int = MAX_LONG_HORIZON, generator=None) -> torch.Tensor:
    """One control step of the long-horizon counter: L - 1, redrawn uniformly in [1, max_horizon] where it hits 0."""
    L = L - 1
    fresh = sample_long_horizon(L.shape[0], max_horizon, generator, L.device)
    return torch.where(L <= 0, fresh, L)


def goal_offsets(L: torch.Tensor, short: tuple[int, ...] = SHORT_OFFSETS) -> torch.Tensor:
    """Frame offsets (N, G) = [K..., L] for each environment."""
    k = torch.as_tensor(short, dtype=L.dtype, device=L.device).expand(L.shape[0], len(short))
    return torch.cat([k, L[:, None]], dim=1)


def goal_frame_indices(t: torch.Tensor, offsets: torch.Tensor, seq_len: torch.Tensor) -> torch.Tensor:
    """Reference frame index of each goal, (N, G): ``t + offset`` clipped to the last frame ``seq_len - 1``."""
    return torch.minimum(t[:, None] + offsets, (seq_len - 1)[:, None])


# ---------------------------------------------------------------------------------------------- masks
def _bernoulli(shape, p: float, generator, device) -> torch.Tensor:
    return torch.rand(shape, generator=generator, device=device) < p


def sample_masks(n: int, num_goals: int, num_bodies: int, cfg: MaskConfig = MaskConfig(), generator=None,
                 device=None) -> GoalMasks:
    """Independent body-wise Bernoulli masks (C.2) for n envs, G goals and B bodies."""
    return GoalMasks(
        human=_bernoulli((n, num_goals, num_bodies), cfg.p_human, generator, device),
        interaction=_bernoulli((n, num_goals, num_bodies), cfg.p_interaction, generator, device),
        object=_bernoulli((n, num_goals), cfg.p_object, generator, device),
    )


def redraw_positions(n: int, p: float, generator=None, device=None) -> torch.Tensor:
    """Sorted positions (K,) int64 in [0, n) of a Bernoulli(p) process over n slots: each slot is picked
    independently with probability p.  Drawn as geometric gaps (``floor(log(1 - u) / log(1 - p))`` failures before
    each success, u uniform), i.e. ~n p random numbers instead of n."""
    if n <= 0 or p <= 0.0:
        return torch.zeros(0, dtype=torch.long, device=device)
    if p >= 1.0:
        return torch.arange(n, device=device)
    log_q = float(np.log1p(-p))
    out, start = [], -1
    while True:
        m = int(n * p + 6.0 * np.sqrt(n * p) + 16)  # enough gaps to pass n almost always; else draw more
        u = torch.rand(m, generator=generator, dtype=torch.float64, device=device)
        # clamped to n before the integer cast: for tiny p a gap can exceed int64 (any gap >= n ends the draw)
        gaps = torch.floor(torch.log1p(-u) / log_q).clamp_max(float(n)).to(torch.long) + 1
        pos = start + torch.cumsum(gaps, 0)
        out.append(pos[pos < n])
        if int(pos[-1]) >= n:
            return torch.cat(out)
        start = int(pos[-1])


def step_masks(masks: GoalMasks, cfg: MaskConfig = MaskConfig(), generator=None) -> GoalMasks:
    """Temporal persistence: every bit is redrawn from its Bernoulli with probability ``p_reset``, else kept.

    The redrawn bits are picked as a Bernoulli(``p_reset``) process (:func:`redraw_positions`, ~``p_reset`` random
    numbers per bit) and get fresh Bernoulli(p) values; the rest are copied: the same law as one uniform per bit
    (redraw iff ``u < p_reset``), at 1 % of its random numbers (a 1024-env humanoid step draws ~5 k instead of
    530 k: 3.9 -> 0.4 ms of CPU per step, median of 30 on the shared 2-core box; the copies are most of the rest).
    """

    def mix(old, p):
        new = old.clone(memory_format=torch.contiguous_format)  # flat view below
        flat = new.view(-1)
        pos = redraw_positions(flat.numel(), cfg.p_reset, generator, old.device)
        flat[pos] = torch.rand(pos.numel(), generator=generator, device=old.device) < p
        return new

    return GoalMasks(mix(masks.human, cfg.p_human), mix(masks.interaction, cfg.p_interaction),
                     mix(masks.object, cfg.p_object))


def reset_masks(masks: GoalMasks, env_ids: torch.Tensor, cfg: MaskConfig = MaskConfig(), generator=None) -> GoalMasks:
    """Fresh Bernoulli masks for the environments ``env_ids`` (episode reset); the others are kept."""
    _, g, b = masks.human.shape
    fresh = sample_masks(len(env_ids), g, b, cfg, generator, masks.human.device)
    out = masks.map(torch.clone)
    out.human[env_ids], out.interaction[env_ids], out.object[env_ids] = fresh.human, fresh.interaction, fresh.object
    return out


def task_masks(task: str, base: GoalMasks, contact_bodies: torch.Tensor | None = None) -> GoalMasks:
    """Masks for an inference task (C.3), built from body-wise sampled ``base`` masks; the last goal is L.

    * ``full``: everything revealed (the expert's full reference).
    * ``random``: ``base`` unchanged (training, C.2).
    * ``snapshot``: short-horizon previews fully masked, the long-horizon snapshot keeps ``base``.
    * ``trajectory``: short-horizon previews keep ``base``; the long-horizon snapshot is retained.
    * ``contact``: only the snapshot; reveals the contact and SDF entries (interaction) and the human bodies
      flagged in ``contact_bodies`` (N, B) bool, plus the object pose; short previews masked.
    """
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    if task == "random":
        return base
    if task == "full":
        return base.map(torch.ones_like)
    short = torch.zeros_like(base.object)
    short[:, :-1] = True  # goal axis: K offsets then L
    if task == "snapshot":
        return GoalMasks(base.human & ~short[..., None], base.interaction & ~short[..., None], base.object & ~short)
    if task == "trajectory":
        return base
    if contact_bodies is None:
        raise ValueError("task 'contact' needs contact_bodies (N, B) bool")
    long_only = ~short
    cb = contact_bodies[:, None, :] & long_only[..., None]
    return GoalMasks(human=cb.clone(), interaction=cb.clone(), object=long_only.clone())


# ----------------------------------------------------------------------------------- residual encoding
def goal_residual(goal: HoiState, current: HoiState) -> dict[str, torch.Tensor]:
    """Delta(y_{t+k}, x_t) in x_t's heading frame.

    Args:
      goal: world-frame goal states with leading dims (N, G).
      current: world-frame current state with leading dim (N,).
    Returns:
      human (N, G, B, 12) = [dpos m, drot rad (log map of q_goal q_cur^-1), dlin_vel m/s, dang_vel rad/s];
      object (N, G, 12) in the same layout; interaction (N, G, B, 5) = [dvec m, ddist m, dcontact].
    All 3-vectors are rotated into the heading frame by one planar rotation (:func:`heading_rotate`).
    """
    c, s = heading_cos_sin(current.body_quat[:, 0])
    cb = lambda x: x[:, None]  # noqa: E731  current broadcast over goals
    drot_b = R.quat_to_axis_angle(R.quat_mul(goal.body_quat, R.quat_conjugate(cb(current.body_quat))))
    drot_o = R.quat_to_axis_angle(R.quat_mul(goal.obj_quat, R.quat_conjugate(cb(current.obj_quat))))
    cb4, sb4 = c[:, None, None, None], s[:, None, None, None]
    vb = heading_rotate(torch.stack([goal.body_pos - cb(current.body_pos), drot_b,
                                     goal.body_lin_vel - cb(current.body_lin_vel),
                                     goal.body_ang_vel - cb(current.body_ang_vel)], -2), cb4, sb4)  # (N, G, B, 4, 3)
    vo = torch.stack([goal.obj_pos - cb(current.obj_pos), drot_o, goal.obj_lin_vel - cb(current.obj_lin_vel),
                      goal.obj_ang_vel - cb(current.obj_ang_vel)], -2)
    vo = heading_rotate(vo, c[:, None, None], s[:, None, None])  # (N, G, 4, 3)
    dvec = heading_rotate(goal.body_obj_vec - cb(current.body_obj_vec), c[:, None, None], s[:, None, None])
    inter = torch.cat([dvec, (goal.body_obj_dist - cb(current.body_obj_dist)).unsqueeze(-1),
                       (goal.contact - cb(current.contact)).unsqueeze(-1)], dim=-1)
    return {"human": vb.flatten(-2), "object": vo.flatten(-2), "interaction": inter}


def encode_residual(d: dict[str, torch.Tensor], masks: GoalMasks, offsets: torch.Tensor) -> dict[str, torch.Tensor]:
    """Mask a :func:`goal_residual` (computed once, masked several ways); keys as :func:`encode_goals`."""
    mh, mi, mo = (m.to(d["human"].dtype) for m in (masks.human, masks.interaction, masks.object))
    return {
        "goal_human": d["human"] * mh[..., None],
        "goal_object": d["object"] * mo[..., None],
        "goal_interaction": d["interaction"] * mi[..., None],
        "mask_human": mh,
        "mask_object": mo,
        "mask_interaction": mi,
        "goal_offset": offsets.to(d["human"].dtype),
    }


def encode_goals(goal: HoiState, current: HoiState, masks: GoalMasks, offsets: torch.Tensor) -> dict[str, torch.Tensor]:
    """The goal set G_t = {(m * Delta(y_{t+k}, x_t), m)}: the policy's goal input as a dict.

    Keys and shapes: goal_human (N, G, B, 12), goal_object (N, G, 12), goal_interaction (N, G, B, 5), masked
    (zero where hidden); mask_human (N, G, B), mask_object (N, G), mask_interaction (N, G, B) as float {0, 1};
    goal_offset (N, G) float, the offset in frames (the long horizon L varies).
    """
    return encode_residual(goal_residual(goal, current), masks, offsets)


def goal_tokens(d: dict[str, torch.Tensor], masks: GoalMasks, offsets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Masked and fully revealed goal tokens (N, G, F) from one residual, in :func:`flatten_goals` layout.

    Builds the full token once and multiplies it by a per-feature mask (each body's bit repeated over its
    features; the mask columns carry the bits; the offset column is kept), which is cheaper than encoding and
    flattening twice.  Equal to ``flatten_goals(encode_residual(d, masks, offsets))`` and to the same with
    ``task_masks("full", masks)`` (tested).
    """
    n, g = offsets.shape
    dt, dev = d["human"].dtype, d["human"].device
    ones_b = torch.ones(n, g, d["human"].shape[2], dtype=dt, device=dev)
    full = torch.cat([d["human"].reshape(n, g, -1), d["object"], d["interaction"].reshape(n, g, -1), ones_b,
                      torch.ones(n, g, 1, dtype=dt, device=dev), ones_b, offsets.to(dt)[..., None]], dim=-1)
    mh, mi, mo = (m.to(dt) for m in (masks.human, masks.interaction, masks.object))
    mask = torch.cat([mh.repeat_interleave(HUMAN_FEATURES, dim=-1), mo[..., None].expand(n, g, OBJECT_FEATURES),
                      mi.repeat_interleave(INTERACTION_FEATURES, dim=-1), mh, mo[..., None], mi,
                      torch.ones(n, g, 1, dtype=dt, device=dev)], dim=-1)
    return full * mask, full


def token_residual(full: torch.Tensor, num_bodies: int) -> dict[str, torch.Tensor]:
    """The residual dict of :func:`goal_residual` as views into fully revealed tokens ``full`` (N, G, 19 B + 14)."""
    b = num_bodies
    return {"human": full[..., :12 * b].unflatten(-1, (b, HUMAN_FEATURES)),
            "object": full[..., 12 * b:12 * b + OBJECT_FEATURES],
            "interaction": full[..., 12 * b + 12:17 * b + 12].unflatten(-1, (b, INTERACTION_FEATURES))}


#: Goal token dtypes (``EnvConfig.goal_dtype``): float32, or bfloat16 (half the bytes; see :func:`library_goal_tokens`).
TOKEN_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}


def token_dtype(name: str | torch.dtype) -> torch.dtype:
    """The torch dtype of a goal-token dtype name in :data:`TOKEN_DTYPES` (or a dtype listed there)."""
    if isinstance(name, torch.dtype) and name in TOKEN_DTYPES.values():
        return name
    if name not in TOKEN_DTYPES:
        raise ValueError(f"goal token dtype must be one of {tuple(TOKEN_DTYPES)}, got {name!r}")
    return TOKEN_DTYPES[name]


def library_goal_tokens(current: HoiState, library: HoiState, index: torch.Tensor, masks: GoalMasks,
                        offsets: torch.Tensor, fused: bool = True, dtype: torch.dtype | None = None):
    """Goal tokens of the reference frames ``index`` (N, G) int64 of ``library`` (world-frame states, leading dim
    F frames) relative to ``current`` (N,): ``(goal, full, residual)`` with goal / full (N, G, 19 B + 14) masked by
    ``masks`` / fully revealed (:func:`goal_tokens`) and ``residual`` the :func:`goal_residual` dict (views into
    ``full`` on the fused path, in the tokens' dtype).  ``offsets`` (N, G) frames.

    ``dtype``: the tokens' dtype; None = the states' (float32 on the fused path), ``torch.bfloat16`` = the float32
    tokens rounded to nearest even (``.to(torch.bfloat16)`` of them, bit for bit on the fused path; half the bytes
    to write, the memory traffic that bounds this kernel at large N).
    ``fused`` (default) runs the one-pass numba kernel where it applies (numba installed, float32 CPU tensors
    without grad, float32 or bfloat16 tokens); else gathers ``library.index(index)`` and runs the torch kernels (the
    reference).  On the fused path with every mask bit revealed (task ``full``) ``goal`` *is* ``full`` (one tensor,
    written once).
    """
    k = fused_kernels() if fused and dtype in (None, torch.float32, torch.bfloat16) else None
    cur = state_arrays(current) if k is not None else None
    lib = state_arrays(library) if cur is not None else None
    if lib is None or index.device.type != "cpu":
        res = goal_residual(library.index(index), current)
        goal, full = goal_tokens(res, masks, offsets)
        if dtype is not None and dtype != full.dtype:
            goal, full = goal.to(dtype), full.to(dtype)
            res = token_residual(full, res["human"].shape[-2])
        return goal, full, res
    n, g = index.shape
    nb, frames = cur[0].shape[1], lib[0].shape[0]
    if n and (int(index.min()) < 0 or int(index.max()) >= frames):  # the kernel does not bounds-check
        raise IndexError(f"goal frame index out of range [0, {frames})")
    shapes = [tuple(t.shape) for t in (masks.human, masks.interaction, masks.object, offsets)]
    if lib[0].shape[1] != nb or cur[0].shape[0] != n or shapes != [(n, g, nb), (n, g, nb), (n, g), (n, g)]:
        raise ValueError(f"library_goal_tokens: current {cur[0].shape[:2]} and library {lib[0].shape[:2]} (., bodies), "
                         f"index {(n, g)}; masks human/interaction/object and offsets have shapes {shapes}")
    # every bit revealed (task "full", the expert's input): the masked tokens are the full ones, written once
    # (numpy's all(): torch's bool all() over a (1024, 5, 52) mask took 0.8-3 ms on one thread here, numpy ~8 us)
    revealed = all(bool(m.numpy().all()) for m in (masks.object, masks.interaction, masks.human))
    half = dtype == torch.bfloat16
    full = torch.empty(n, g, 19 * nb + 14, dtype=torch.bfloat16 if half else torch.float32)
    goal = full if revealed else torch.empty_like(full)
    as_np = lambda t, dt: np.ascontiguousarray(t.numpy(), dtype=dt)  # noqa: E731
    if half:  # bfloat16 bits through uint16 views; the float32 outputs are unused
        f32, b16 = np.empty((0, 0, 0), np.float32), (goal.view(torch.uint16).numpy(), full.view(torch.uint16).numpy())
        outs = (f32, f32, *b16)
    else:
        u16 = np.empty((0, 0, 0), np.uint16)
        outs = (goal.numpy(), full.numpy(), u16, u16)
    k.goal_kernel(*cur, *lib, as_np(index, np.int64), as_np(masks.human, np.bool_),
                  as_np(masks.interaction, np.bool_), as_np(masks.object, np.bool_), as_np(offsets, np.int64),
                  *outs, not revealed, half)
    return goal, full, token_residual(full, nb)


def masked_goal_distance(goal_obs: dict[str, torch.Tensor], goal_index: int = -1) -> torch.Tensor:
    """L1 norm of the masked residual of one goal (default: the long-horizon L), (N,); 0 when all is hidden."""
    return (goal_obs["goal_human"][:, goal_index].abs().sum(dim=(-1, -2))
            + goal_obs["goal_object"][:, goal_index].abs().sum(dim=-1)
            + goal_obs["goal_interaction"][:, goal_index].abs().sum(dim=(-1, -2)))


def flatten_goals(goal_obs: dict[str, torch.Tensor]) -> torch.Tensor:
    """Concatenate a goal dict per goal -> (N, G, F) tokens (residuals, masks, offset), F = 19 B + 14."""
    n, g = goal_obs["goal_offset"].shape
    parts = [goal_obs[k].reshape(n, g, -1) for k in ("goal_human", "goal_object", "goal_interaction", "mask_human",
                                                     "mask_object", "mask_interaction", "goal_offset")]
    return torch.cat(parts, dim=-1)
