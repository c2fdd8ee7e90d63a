"""Gymnasium-style vector environment for human-object interaction on MuJoCo (all three training stages).

``HoiVecEnv(scene, library, cfg)`` steps ``cfg.num_envs`` copies of a :class:`~interprior.sim.scene.Scene` at
30 Hz (2 x 1/60 s physics steps), tracking references from a :class:`~interprior.sim.reset.MotionLibrary`.

``reset() -> (obs, info)`` and ``step(action) -> (obs, reward, terminated, truncated, info)`` with torch tensors
of leading dim N and **dict observations**:

  * ``obs``  (N, Dx): the paper's x_t flattened (:data:`interprior.sim.observations.OBS_LAYOUT` order);
  * ``goal`` (N, G, F): masked residual goals for offsets K = {1, 2, 4, 16} and L, masks per ``cfg.task``
    (:func:`interprior.sim.goals.flatten_goals`, F = 19 B + 14);
  * ``goal_full`` (N, G, F): the same goals fully revealed (the expert's and the encoder's input).

Finished environments are reset inside ``step`` (same-step auto-reset, as rsl_rl expects); the observation
returned for them is the first one of the new episode and ``info["final_obs"]`` holds the last one.
Reward modes: ``expert`` (Sec. 3.2), ``post_training`` (Sec. 3.4), ``getup`` (D.3, with fall-free episodes).
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from interprior.geometry import rotations as R
from interprior.sim import goals as G
from interprior.sim import rewards as RW
from interprior.sim.backend import make_backend
from interprior.sim.control import ActionMap
from interprior.sim.object_variants import assign_variants, floor_lift
from interprior.sim.observations import observation_vector
from interprior.sim.perturbations import (
    DynamicsRandomization,
    ImpulseConfig,
    sample_dynamics,
    sample_impulses,
)
from interprior.sim.reset import MotionLibrary, ResetNoise, interaction_from_sdf, noisy_reset_state
from interprior.sim.state import HoiState
from interprior.sim.terminations import TerminationConfig, compute_terminations


@dataclass
class EnvConfig:
    num_envs: int = 64
    task: str = "random"  # goal masks of "goal": full | random | snapshot | trajectory | contact
    reward: str = "expert"  # expert | post_training | getup
    mask: G.MaskConfig = field(default_factory=G.MaskConfig)
    short_offsets: tuple[int, ...] = G.SHORT_OFFSETS
    max_long_horizon: int = G.MAX_LONG_HORIZON
    max_episode_steps: int = 300
    reset_noise: ResetNoise = field(default_factory=ResetNoise)
    impulses: ImpulseConfig | None = None
    dynamics: DynamicsRandomization | None = None
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    tracking: RW.TrackingWeights = field(default_factory=RW.TrackingWeights)
    w_ter: float = 30.0
    goal_threshold: float = 1.0  # tau of the sparse goal reward (masked L1 residual)
    r_succ: float = 1.0
    backend: str = "cpu"
    nthread: int = 0  # C backend threads (0 = all CPUs)
    seed: int = 0
    hand_fingertips: dict[str, tuple[str, ...]] | None = None  # hand -> (thumb tip, other tips...) body names
    compile: bool = False  # torch.compile the observation/goal kernel (see _maybe_compile)
    goal_dtype: str = "float32"  # obs["goal"] / obs["goal_full"] dtype: float32 | bfloat16 (goals.TOKEN_DTYPES)

    def to_dict(self) -> dict:
        return asdict(self)


# read_state wraps MuJoCo's read-only output views with torch.from_numpy (zero-copy; never written to)
warnings.filterwarnings("ignore", message="The given NumPy array is not writable")

SMPLX_FINGERTIPS = {"L": ("L_Thumb3", "L_Index3", "L_Middle3", "L_Ring3", "L_Pinky3"),
                    "R": ("R_Thumb3", "R_Index3", "R_Middle3", "R_Ring3", "R_Pinky3")}


def observation_and_goals(state: HoiState, goal_state: HoiState, mask_human, mask_interaction, mask_object,
                          offsets: torch.Tensor, task: str, goal_index: torch.Tensor | None = None, fused: bool = False,
                          goal_dtype: torch.dtype | None = None):
    """Pure kernel of one env step's policy input: x_t, masked goals (``task``) and fully revealed goals.

    ``goal_state``: world-frame goal states (N, G); or, with ``goal_index`` (N, G) int64, the reference library
    (leading dim F frames) whose frames ``goal_index`` are the goals (no gathered copy on the fused path).
    ``fused``: one-pass numba kernels where they apply (CPU float32, :mod:`interprior.sim._fused_numba`, tested
    equal to the torch kernels); else the torch reference kernels.  ``goal_dtype``: the tokens' dtype (None: the
    states'; ``torch.bfloat16``: the float32 tokens rounded, :func:`interprior.sim.goals.library_goal_tokens`).
    Returns ({"obs": (N, Dx), "goal": (N, G, F), "goal_full": (N, G, F)}, (goal residual dict, task masks)).
    """
    x = observation_vector(state, fused)
    if goal_index is None:  # pre-gathered goals: a library of N * G frames
        goal_index = torch.arange(offsets.numel(), device=offsets.device).view(offsets.shape)
        goal_state = goal_state.map(lambda t: t.flatten(0, 1))
    base = G.GoalMasks(mask_human, mask_interaction, mask_object)
    contact_goal = goal_state.contact[goal_index[:, -1]] > 0.5 if task == "contact" else None
    masks = G.task_masks(task, base, contact_goal)
    goal, full, res = G.library_goal_tokens(state, goal_state, goal_index, masks, offsets, fused, goal_dtype)
    return {"obs": x, "goal": goal, "goal_full": full}, (res, masks)


def hand_groups(names: list[str], hands: set[str]) -> torch.Tensor:
    """(H, B) bool: the hand bodies grouped by side (``L_``/``left`` and ``R_``/``right`` name prefixes; a hand
    body of neither side forms its own group)."""
    def side(b: str) -> str:
        low = b.lower()
        return "L" if low.startswith(("l_", "left")) else "R" if low.startswith(("r_", "right")) else b

    sides = sorted({side(b) for b in names if b in hands})
    return torch.tensor([[b in hands and side(b) == s for b in names] for s in sides], dtype=torch.bool).reshape(
        len(sides), len(names))


def _maybe_compile(fn, enabled: bool):
    """The step kernel: ``torch.compile`` of the torch path of ``fn`` when asked and available, else ``fn`` with
    the fused numba kernels (which fall back to torch per call where they do not apply: GPU, no numba).

    Measured on the 2-core CPU box (N = 1024, 52 bodies): compiling :func:`observation_and_goals` gave 47-51 vs
    56-98 us/env eager torch after a 30 s compile; the fused numba kernels are several times faster than both
    (``benchmarks/bench_sim.py``), so compiling is off by default."""
    if not enabled:
        return functools.partial(fn, fused=True)
    try:
        return torch.compile(functools.partial(fn, fused=False), dynamic=False)
    except Exception as exc:  # pragma: no cover - depends on the toolchain
        warnings.warn(f"torch.compile unavailable ({exc}); using eager kernels", stacklevel=2)
        return functools.partial(fn, fused=True)


class HoiVecEnv:
    """See module doc.  ``action_map`` turns policy actions into PD targets (default: identity joint targets)."""

    def __init__(self, scene, library: MotionLibrary, cfg: EnvConfig = EnvConfig(), action_map: ActionMap | None = None):
        self.scene, self.lib, self.cfg = scene, library, cfg
        self.num_envs = n = cfg.num_envs
        self.backend = make_backend(scene, n, cfg.backend, **({"nthread": cfg.nthread} if cfg.backend == "cpu" else {}))
        m = scene.model
        self.action_map = action_map or ActionMap("joint", np.ones(m.nu), np.zeros(m.nu))
        self.num_actions = self.action_map.action_dim
        self.gen = torch.Generator().manual_seed(cfg.seed)
        names = scene.body_names
        hands = set(scene.meta.get("hand_bodies") or [b for b in names if "hand" in b.lower() or "wrist" in b.lower()
                                                       or any(f in b for f in ("Index", "Middle", "Ring", "Pinky", "Thumb"))])
        self.hand_mask = torch.tensor([b in hands for b in names])
        self.hand_groups = hand_groups(names, hands)  # (H, B): one row per hand, for the contact termination
        keys = set(scene.meta.get("key_bodies") or names)
        self.key_mask = torch.tensor([b in keys for b in names])
        tips = cfg.hand_fingertips if cfg.hand_fingertips is not None else (
            SMPLX_FINGERTIPS if all(t in names for v in SMPLX_FINGERTIPS.values() for t in v) else {})
        self.tip_idx = torch.tensor([[names.index(t) for t in v] for v in tips.values()], dtype=torch.long) if tips else None
        self.torso_idx = next((i for i, b in enumerate(names) if b.lower() in ("torso", "torso_link", "chest")), 0)
        self.seq = torch.zeros(n, dtype=torch.long)
        self.t = torch.zeros(n, dtype=torch.long)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long)
        self.L = G.sample_long_horizon(n, cfg.max_long_horizon, self.gen)
        self.masks = G.sample_masks(n, len(cfg.short_offsets) + 1, scene.num_bodies, cfg.mask, self.gen)
        self.missing = torch.zeros(n, dtype=torch.long)
        self._act_dof = scene.actuator_dof_adr
        self.variant = None  # (N,) object shape per env (scene.variants, shape randomisation)
        if scene.variants is not None and cfg.backend != "cpu":
            warnings.warn(f"object-shape variants need the C backend's per-simulation model fields; backend "
                          f"{cfg.backend!r} simulates the original shape only", stacklevel=2)
        elif scene.variants is not None:
            self.variant = assign_variants(n, scene.variants.count, self.gen)
            self.backend.apply_object_variants(self.variant.numpy())
            self._variant_sdf = scene.variants.sdf.to("cpu")
        if cfg.dynamics is not None:
            self.backend.apply_dynamics(sample_dynamics(n, cfg.dynamics, self.gen))
        self._obs: dict[str, torch.Tensor] | None = None
        # bodies read each step: the embodiment's, then the object; with the subtree-CoM body of each (cvel point)
        read = list(scene.body_ids) + ([scene.object_body_id] if scene.object_body_id >= 0 else [])
        self._read_ids = torch.as_tensor(read, dtype=torch.long)
        self._read_root = torch.as_tensor(m.body_rootid[read], dtype=torch.long)
        self._sdf = scene.sdf.to("cpu") if scene.sdf is not None else None
        self._fused_read = None  # one-pass numba state read (C backend, object in the scene; read_state's default)
        from interprior.sim.observations import fused_kernels

        if fused_kernels() is not None and scene.object_body_id >= 0 and (scene.sdf is None or not scene.sdf.batched):
            try:
                from interprior.sim._fused_state import FusedStateReader
            except Exception as exc:  # pragma: no cover - e.g. no writable numba cache location
                warnings.warn(f"fused state read unavailable ({exc}); using the torch path", stacklevel=2)
            else:  # f16 grid(s) -> f32 once; with object variants each env reads its own shape's grid
                sdf, gidx = (scene.sdf, None) if self.variant is None else (scene.variants.sdf, self.variant)
                self._fused_read = FusedStateReader(read, m.body_rootid[read], scene.num_bodies, m.nbody,
                                                    m.nsensordata, scene.contact_adr, sdf, gidx)
        self._kernel = functools.partial(_maybe_compile(observation_and_goals, cfg.compile),
                                         goal_dtype=G.token_dtype(cfg.goal_dtype))

    # ------------------------------------------------------------------------------------------- spaces
    @property
    def single_observation_space(self):
        """gymnasium ``Dict`` space of one env's observation (obs (Dx,), goal / goal_full (G, F)); float32 boxes
        (bfloat16 tokens, ``EnvConfig.goal_dtype``, have no numpy dtype: their values are float32-representable)."""
        from gymnasium import spaces

        b, g = self.scene.num_bodies, len(self.cfg.short_offsets) + 1
        from interprior.sim.observations import observation_size

        box = lambda *shape: spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)  # noqa: E731
        f = 19 * b + 14
        return spaces.Dict({"obs": box(observation_size(b)), "goal": box(g, f), "goal_full": box(g, f)})

    @property
    def single_action_space(self):
        """gymnasium ``Box`` of one env's action (unbounded; the PD targets are clipped to the joint ranges)."""
        from gymnasium import spaces

        return spaces.Box(-np.inf, np.inf, shape=(self.num_actions,), dtype=np.float32)

    # ------------------------------------------------------------------------------------------- state
    def read_state(self, fused: bool = True) -> HoiState:
        """The simulated world-frame state of every env as a float32 :class:`HoiState` (N,), backed by new arrays.

        ``fused``: the one-pass numba kernel (:class:`interprior.sim._fused_state.FusedStateReader`, tested equal)
        where it applies (C backend, object in the scene, numba); else, and as the reference, the torch code below.
        """
        sc, f = self.scene, self.backend.fields()
        if fused and self._fused_read is not None:
            st = self._fused_read(f)
            if st is not None:
                return st
        ids = self._read_ids
        # Gather the rows first: the backend's live numpy views are read-only, the gathered copy is not.
        def tt(a, idx):
            if isinstance(a, np.ndarray):
                return torch.from_numpy(a[:, np.asarray(idx)])
            return a[:, torch.as_tensor(idx, device=a.device)]

        xpos, xquat = tt(f["xpos"], ids).float(), tt(f["xquat"], ids).float()
        cvel, com = tt(f["cvel"], ids).float(), tt(f["subtree_com"], self._read_root).float()
        ang = cvel[..., :3]
        lin = cvel[..., 3:] + torch.linalg.cross(ang, xpos - com, dim=-1)  # velocity of each body origin
        nb = sc.num_bodies
        st = HoiState.zeros((self.num_envs,), nb)
        st.body_pos, st.body_quat, st.body_lin_vel, st.body_ang_vel = xpos[:, :nb], xquat[:, :nb], lin[:, :nb], ang[:, :nb]
        if sc.object_body_id >= 0:
            st.obj_pos, st.obj_quat, st.obj_lin_vel, st.obj_ang_vel = xpos[:, nb], xquat[:, nb], lin[:, nb], ang[:, nb]
            if sc.contact_adr is not None:
                st.contact = (tt(f["sensordata"], sc.contact_adr) > 0).float()
            if self.variant is not None:
                st = interaction_from_sdf(st, self._variant_sdf, self.variant)
            elif sc.sdf is not None:
                st = interaction_from_sdf(st, self._sdf)
        return st

    def reference(self, offset: torch.Tensor | int = 0) -> tuple[HoiState, torch.Tensor]:
        """Reference state and contact labels at ``t + offset`` for every env (offset (N,) or (N, G) frames)."""
        off = torch.as_tensor(offset)
        tt = self.t + off if off.ndim <= 1 else self.t[:, None] + off
        seq = self.seq if tt.ndim == 1 else self.seq[:, None].expand_as(tt)
        idx = self.lib.global_index(seq, tt)
        return self.lib.state.index(idx), self.lib.labels[idx]

    # ---------------------------------------------------------------------------------------- episodes
    def _reset_ids(self, ids: torch.Tensor) -> None:
        if len(ids) == 0:
            return
        seq, frame = self.lib.sample_starts(len(ids), self.gen)
        self.seq[ids], self.t[ids] = seq, frame
        self.episode_length_buf[ids] = 0
        self.missing[ids] = 0
        self.L[ids] = G.sample_long_horizon(len(ids), self.cfg.max_long_horizon, self.gen)
        self.masks = G.reset_masks(self.masks, ids, self.cfg.mask, self.gen)
        qpos, qvel = noisy_reset_state(self.lib, self.scene, self.lib.global_index(seq, frame), self.cfg.reset_noise,
                                       self.gen)
        if self.variant is not None:  # a scaled shape starts resting where the original would (no floor overlap)
            oa = self.scene.object_qpos_adr
            qpos[:, oa + 2] += floor_lift(self.scene.variants.support, self.variant[ids].numpy(), qpos[:, oa:oa + 3],
                                          qpos[:, oa + 3:oa + 7])
        self.backend.set_state(ids.numpy(), qpos, qvel)

    def _goal_frames(self, ids=slice(None)) -> tuple[torch.Tensor, torch.Tensor]:
        """Goal offsets (n, G) frames and their library indices (n, G) of the envs ``ids``."""
        offsets = G.goal_offsets(self.L[ids], self.cfg.short_offsets)
        seq, t = self.seq[ids], self.t[ids]
        return offsets, self.lib.global_index(seq[:, None].expand_as(offsets), t[:, None] + offsets)

    def _observe(self, state: HoiState) -> dict[str, torch.Tensor]:
        offsets, index = self._goal_frames()
        obs, self._goal_enc = self._kernel(state, self.lib.state, self.masks.human, self.masks.interaction,
                                           self.masks.object, offsets, self.cfg.task, goal_index=index)
        self._goal_index = index  # (N, G) library frames of this step's goals (the hand reward reads their labels)
        return obs

    def _observe_reset(self, state: HoiState, obs: dict[str, torch.Tensor], ids: torch.Tensor) -> dict:
        """``obs`` with the rows of the just-reset envs ``ids`` recomputed from ``state``, in place (the other rows
        are already this step's).  A second full pass per step cost as much as the first one whenever any env
        reset; with most envs resetting, one full pass is cheaper than the gather.  The goal encodings and labels
        of the reset rows are not needed until the next step recomputes them."""
        if 4 * len(ids) >= self.num_envs:
            return self._observe(state)
        offsets, index = self._goal_frames(ids)
        sub, _ = self._kernel(state.index(ids), self.lib.state, self.masks.human[ids], self.masks.interaction[ids],
                              self.masks.object[ids], offsets, self.cfg.task, goal_index=index)
        for k, v in sub.items():
            if k == "goal" and obs["goal"] is obs["goal_full"]:
                continue  # one tensor (task full): written once
            obs[k][ids] = v
        return obs

    def reset(self, seed: int | None = None):
        if seed is not None:
            self.gen.manual_seed(seed)
        self._reset_ids(torch.arange(self.num_envs))
        self._state = self.read_state()
        self._obs = self._observe(self._state)
        return self._obs, {}

    def get_observations(self) -> dict[str, torch.Tensor]:
        if self._obs is None:
            self.reset()
        return self._obs

    # -------------------------------------------------------------------------------------------- step
    def _hand_reward(self, state: HoiState) -> torch.Tensor:
        if self.tip_idx is None:
            return torch.ones(self.num_envs)
        # a hand is "about to interact" if any of its tips is labelled in contact at the short-horizon goal frames
        # (set by _observe for this step), read from the library in place
        short = self._goal_index[:, : len(self.cfg.short_offsets)]
        return RW.library_hand_reward(state.body_obj_vec, self.tip_idx, short, self.lib.labels)

    def _rewards(self, state: HoiState, ctrl_torque, qvel) -> tuple[torch.Tensor, dict, dict]:
        # each env's reference frame in the library, read in place by the fused reward kernels (no gathered copy)
        ref, labels, ridx = self.lib.state, self.lib.labels, self.lib.global_index(self.seq, self.t)
        term, self.missing = compute_terminations(state, ref, labels, self.hand_groups, self.key_mask, self.missing,
                                                  self.cfg.termination, ref_index=ridx)
        r_energy = RW.energy_reward(ctrl_torque, qvel, self.cfg.tracking.energy)
        r_hand = self._hand_reward(state)
        parts = {"energy": r_energy, "hand": r_hand}
        kind = self.cfg.reward
        if kind == "expert":
            tr = RW.tracking_reward(state, ref, labels, self.hand_mask, self.cfg.tracking, ref_index=ridx)
            parts.update(tr)
            rew = RW.expert_reward(tr["track"], r_energy, r_hand, term["any"], self.cfg.w_ter)
        elif kind == "post_training":
            res, masks = self._goal_enc
            res = {k: v.float() for k, v in res.items()}  # bfloat16 tokens (goal_dtype): sum in float32
            dist = G.masked_goal_distance(G.encode_residual(res, masks, G.goal_offsets(self.L, self.cfg.short_offsets)))
            r_goal = RW.sparse_goal_reward(dist, self.cfg.goal_threshold, self.cfg.r_succ)
            parts["goal"] = r_goal
            term = {**term, "any": term["fall"]}
            rew = RW.post_training_reward(r_energy, r_hand, r_goal, term["any"], self.cfg.w_ter)
        elif kind == "getup":
            up = R.quat_rotate(state.body_quat[:, self.torso_idx], torch.tensor([0.0, 0.0, 1.0]).expand(self.num_envs, 3))
            rew = RW.getup_reward(state.body_pos[:, 0, 2], up) * r_energy
            term = {k: torch.zeros_like(v) for k, v in term.items()}
        else:
            raise ValueError(f"EnvConfig.reward must be expert | post_training | getup, got {kind!r}")
        return rew, term, parts

    def step(self, action: torch.Tensor):
        ctrl = self.action_map(action).double().numpy()
        if self.cfg.impulses is not None:
            imp = sample_impulses(self.num_envs, self.episode_length_buf, self.cfg.impulses, self.gen)
            ids = torch.nonzero(imp.mask).flatten().numpy()
            if len(ids):
                self.backend.add_velocity(ids, self.scene.root_dof_adr, imp.root_lin[ids].double().numpy())
                if self.scene.object_body_id >= 0:
                    self.backend.add_velocity(ids, self.scene.object_dof_adr, torch.cat(
                        [imp.obj_lin[ids], imp.obj_ang[ids]], -1).double().numpy())
        self.backend.step(ctrl)
        self.t += 1
        self.episode_length_buf += 1
        state = self.read_state()
        f = self.backend.fields()
        torque = torch.as_tensor(f["qfrc_actuator"][:, self._act_dof], dtype=torch.float32)
        qvel = torch.as_tensor(f["qvel"][:, self._act_dof], dtype=torch.float32)
        self.L = G.step_long_horizon(self.L, self.cfg.max_long_horizon, self.gen)
        self.masks = G.step_masks(self.masks, self.cfg.mask, self.gen)
        self._obs = self._observe(state)  # goals of the new step, used by the post-training reward
        rew, term, parts = self._rewards(state, torque, qvel)
        terminated = term["any"]
        truncated = (self.t >= self.lib.seq_len[self.seq] - 1) | (self.episode_length_buf >= self.cfg.max_episode_steps)
        done = terminated | truncated
        info = {"terminations": term, "reward_terms": parts, "time_outs": truncated & ~terminated}
        ids = torch.nonzero(done).flatten()
        if len(ids):
            info["final_obs"] = {k: v[ids].clone() for k, v in self._obs.items()}
            info["final_ids"] = ids
            self._reset_ids(ids)
            state = self.read_state()
            self._obs = self._observe_reset(state, self._obs, ids)
        self._state = state
        return self._obs, rew, terminated, truncated, info
