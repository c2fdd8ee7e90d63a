"""Stage I trainer: the InterMimic+ full-reference imitation expert with PPO (paper Sec. 3.2).

Wires :mod:`interprior.sim` (HoiVecEnv with the expert reward ``r = r_track * r_energy * r_h + r_ter``, RSI with
pose noise, sparse impulses, dynamics randomisation (Table D for the G1, plus the Table C factor of
:mod:`interprior.train.g1_terms`); actor input = x_t + the fully revealed future references at offsets
{1, 2, 4, 16, L}) + :mod:`interprior.policies.expert` + :class:`interprior.train.ppo.InterMimicPPO`.

Run folder ``out/``:
  * ``config.json``: the resolved :class:`~interprior.train.config.ExpertConfig` (also inside every checkpoint);
  * ``checkpoints/model_<iteration>.pt`` (atomic; the last ``keep_checkpoints`` kept; ``--resume`` continues from
    the newest one that loads, e.g. after a SIGKILL);
  * ``metrics.json``: one row per iteration (env-steps, steps/s, episode length, tracking reward, losses, timings);
  * ``tb/``: tensorboard scalars; ``learning_curves.png`` at the end.

Threads: torch runs on ``cfg.torch_threads`` (1) beside the simulator's native threads (measurements.md §6).
"""

from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import numpy as np
import torch
from interprior.train.config import ExpertConfig, build_env_config
from interprior.train.ddp import DistInfo, any_rank

from interprior.errors import InputError

CKPT_RE = re.compile(r"model_(\d+)\.pt$")


def checkpoint_paths(run_dir: str | Path) -> list[Path]:
    """Checkpoints of a run, oldest first."""
    d = Path(run_dir) / "checkpoints"
    found = [(int(m.group(1)), p) for p in d.glob("model_*.pt") if (m := CKPT_RE.search(p.name))]
    return [p for _, p in sorted(found)]


def load_checkpoint(run_dir: str | Path) -> tuple[dict, Path] | tuple[None, None]:
    """The newest checkpoint that loads (restricted ``torch.load(weights_only=True)``), or (None, None)."""
    from interprior.safe_load import load_torch

    for p in reversed(checkpoint_paths(run_dir)):
        try:
            return load_torch(p), p
        except Exception:  # noqa: BLE001 - a damaged file: fall back to the previous checkpoint
            continue
    return None, None


def build_expert_env(cfg: ExpertConfig, num_envs: int | None = None, env_overrides: dict | None = None, seed: int = 0):
    """(HoiVecEnv, rsl_rl VecEnv adapter, RunReferences) of a run; ``env_overrides`` on top of ``cfg.env``."""
    from interprior.train.config import apply_overrides
    from interprior.train.references import build_run_scene, load_run_references, make_action_map

    from interprior.sim.env import HoiVecEnv
    from interprior.sim.rsl_rl import RslRlVecEnv

    refs = load_run_references(cfg.corpus, cfg.embodiment, cfg.sequences)
    scene, lib = build_run_scene(refs, cfg.skeleton, cfg.shapes)
    run_cfg = cfg.resolve(num_envs)
    env_cfg = build_env_config(run_cfg, refs.embodiment)
    env_cfg = apply_overrides(env_cfg, {"seed": int(seed), **(env_overrides or {})}, "env_overrides")
    if cfg.action_mode == "residual":
        from interprior.train.references import make_residual_action_map

        amap = make_residual_action_map(scene, lib, refs.embodiment, cfg.residual_scale)
    elif cfg.action_mode == "absolute":
        amap = make_action_map(scene, refs.embodiment, cfg.action_scale)
    else:
        raise InputError("config", "action_mode", f"expected absolute | residual, got {cfg.action_mode!r}")
    env = HoiVecEnv(scene, lib, env_cfg, amap)
    if cfg.action_mode == "residual":
        amap.bind(env)
    if refs.embodiment.startswith("g1") and cfg.g1_table_c:
        from interprior.train.g1_terms import TableCVecEnv

        return env, TableCVecEnv(env), refs
    return env, RslRlVecEnv(env, actor_goal="goal_full"), refs


def build_networks(cfg: ExpertConfig, obs_dim: int, num_actions: int):
    from interprior.policies.expert import ExpertActor, ExpertCritic

    n = cfg.network
    return (ExpertActor(obs_dim, num_actions, n.actor_hidden, n.activation, n.normalize_obs),
            ExpertCritic(obs_dim, n.critic_hidden, n.activation, n.normalize_obs))


class EpisodeStats:
    """Running per-env return / length; finished episodes are collected until :meth:`pop`."""

    def __init__(self, n: int):
        self.ret, self.len = torch.zeros(n), torch.zeros(n)
        self.done_len: list[float] = []
        self.done_ret: list[float] = []

    def add(self, rew: torch.Tensor, dones: torch.Tensor) -> None:
        self.ret += rew
        self.len += 1
        d = dones.bool()
        if d.any():
            self.done_len += self.len[d].tolist()
            self.done_ret += self.ret[d].tolist()
            self.ret[d], self.len[d] = 0.0, 0.0

    def pop(self) -> dict[str, float]:
        out = {"episode_length": float(np.mean(self.done_len)) if self.done_len else float("nan"),
               "episode_return": float(np.mean(self.done_ret)) if self.done_ret else float("nan"),
               "episodes": float(len(self.done_len))}
        self.done_len, self.done_ret = [], []
        return out


class ExpertTrainer:
    """One Stage I run (see module doc).  ``dist`` from :func:`interprior.train.ddp.init_distributed`."""

    def __init__(self, cfg: ExpertConfig, resume: bool = False, dist: DistInfo | None = None, console=None):
        from interprior.train.ppo import build_ppo
        from rich.console import Console

        self.dist = dist or DistInfo()
        torch.set_num_threads(max(1, int(cfg.torch_threads)))
        torch.manual_seed(cfg.seed + self.dist.rank)
        self.console = console or Console()
        self.out = Path(cfg.out)
        self.env, self.venv, self.refs = build_expert_env(cfg, cfg.num_envs, seed=cfg.seed + 1000 * self.dist.rank)
        self.cfg = cfg.resolve(cfg.num_envs)
        obs = self.venv.get_observations().select("policy")
        self.actor, self.critic = build_networks(self.cfg, obs["policy"].shape[-1], self.venv.num_actions)
        self.alg = build_ppo(self.actor, self.critic, obs, self.venv.num_envs, self.venv.num_actions, self.cfg.ppo,
                             self.dist.multi_gpu_cfg())
        self.iteration, self.env_steps, self.history, self.resumed_from = 0, 0, [], None
        if resume:
            self._resume()
        if self.dist.enabled:
            self.alg.broadcast_parameters()
        self.obs = obs
        self.stats = EpisodeStats(self.venv.num_envs)
        self.writer = None
        if self.dist.is_main:
            (self.out / "checkpoints").mkdir(parents=True, exist_ok=True)
            self.cfg.save(self.out / "config.json")
            self.cfg.save(self.out / "checkpoints" / "config.json")
            if self.refs.skipped:
                self.console.print(f"[yellow]skipped {len(self.refs.skipped)} sequence(s) with another object: "
                                   f"{self.refs.skipped[:3]}")

    # ------------------------------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        s = self.alg.save()
        s.update({"iteration": self.iteration, "env_steps": self.env_steps, "history": self.history,
                  "config": self.cfg.to_dict(), "env_generator": self.env.gen.get_state(),
                  "torch_rng": torch.get_rng_state(), "obs_dim": int(self.actor.in_dim),
                  "num_actions": int(self.actor.out_dim), "embodiment": self.refs.embodiment,
                  "sequence_ids": [s_.sequence_id for s_ in self.refs.sequences]})
        return s

    def save(self) -> Path | None:
        if not self.dist.is_main:
            return None
        from interprior.atomic import atomic_path, atomic_write_text

        path = self.out / "checkpoints" / f"model_{self.iteration:06d}.pt"
        with atomic_path(path, suffix=".pt") as tmp:
            torch.save(self.state_dict(), tmp)
        for old in checkpoint_paths(self.out)[:-max(1, self.cfg.keep_checkpoints)]:
            old.unlink(missing_ok=True)
        atomic_write_text(self.out / "metrics.json", json.dumps(self.history, indent=0))
        return path

    def _resume(self) -> None:
        state, path = load_checkpoint(self.out)
        if state is None:
            self.console.print(f"[yellow]--resume: no checkpoint under {self.out / 'checkpoints'}; starting fresh")
            return
        self.alg.load(state, None, strict=True)
        self.iteration, self.env_steps = int(state["iteration"]), int(state["env_steps"])
        self.history = list(state.get("history", []))
        if "env_generator" in state and self.dist.rank == 0:
            self.env.gen.set_state(state["env_generator"])
        if "torch_rng" in state:
            torch.set_rng_state(state["torch_rng"])
        self.resumed_from = path
        self.console.print(f"resumed from {path} (iteration {self.iteration}, {self.env_steps:,} env-steps)")
        self.env.reset()  # start fresh episodes: the simulator state is not part of a checkpoint

    # ------------------------------------------------------------------------------------------- training
    def collect(self) -> dict[str, float]:
        """One rollout of ``horizon`` steps per env into the PPO storage."""
        logs: dict[str, list[float]] = {}
        rewards = []
        with torch.inference_mode():
            obs = self.venv.get_observations().select("policy")
            for _ in range(self.cfg.ppo.horizon):
                actions = self.alg.act(obs)
                td, rew, dones, extras = self.venv.step(actions)
                obs = td.select("policy")
                self.alg.process_env_step(obs, rew, dones, extras)
                self.stats.add(rew, dones)
                rewards.append(float(rew.mean()))
                for k, v in extras["log"].items():
                    logs.setdefault(k.strip("/"), []).append(float(v))
            self.alg.compute_returns(obs)
        out = {k.replace("/", "_"): float(np.mean(v)) for k, v in logs.items()}
        out["reward"] = float(np.mean(rewards))
        out["track"] = out.get("reward_track", float("nan"))
        return out

    def train_iteration(self) -> dict[str, float]:
        t0 = time.perf_counter()
        row = self.collect()
        t1 = time.perf_counter()
        self.alg.train_mode()
        losses = self.alg.update()
        t2 = time.perf_counter()
        steps = self.cfg.ppo.horizon * self.venv.num_envs * self.dist.world_size
        self.env_steps += steps
        self.iteration += 1
        row.update(self.stats.pop())
        row.update({f"loss_{k}": v for k, v in losses.items()})
        row.update({"iteration": self.iteration, "env_steps": self.env_steps, "collect_s": t1 - t0,
                    "update_s": t2 - t1, "steps_per_s": steps / max(t2 - t0, 1e-9),
                    "collect_steps_per_s": steps / max(t1 - t0, 1e-9)})
        return row

    def _log(self, row: dict) -> None:
        if self.writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(self.out / "tb"))
        for k, v in row.items():
            if isinstance(v, float) and math.isfinite(v) and k != "iteration":
                self.writer.add_scalar(k, v, self.iteration)
        self.console.print(
            f"it {self.iteration:5d}/{self.cfg.max_iterations} | {row['env_steps']:>11,} env-steps | "
            f"{row['steps_per_s']:7,.0f} steps/s (collect {row['collect_s']:.2f} s, update {row['update_s']:.2f} s) | "
            f"ep len {row['episode_length']:6.1f} | track {row['track']:.3f} | reward {row['reward']:+.3f} | "
            f"value {row['loss_value']:.3f}", highlight=False, soft_wrap=True)

    def train(self) -> dict:
        """Run until ``max_iterations`` (or ``max_minutes``); returns a summary of the first and last rows."""
        start = time.perf_counter()
        last_saved = self.iteration
        try:
            while self.iteration < self.cfg.max_iterations:
                row = self.train_iteration()
                row["wall_s"] = time.perf_counter() - start
                self.history.append(row)
                if self.dist.is_main:
                    self._log(row)
                stop = self.cfg.max_minutes > 0 and row["wall_s"] > 60 * self.cfg.max_minutes
                stop = any_rank(stop, self.dist)
                if self.iteration % max(1, self.cfg.save_interval) == 0 or stop:
                    self.save()
                    last_saved = self.iteration
                if stop:
                    break
            if last_saved != self.iteration:
                self.save()
        finally:
            if self.writer is not None:
                self.writer.close()
        if self.dist.is_main and self.history:
            from interprior.train.evaluate import plot_learning_curves

            plot_learning_curves(self.history, self.out / "learning_curves.png")
        return {"iterations": self.iteration, "env_steps": self.env_steps,
                "first": self.history[0] if self.history else {}, "last": self.history[-1] if self.history else {}}


def train_expert(cfg: ExpertConfig, resume: bool = False, console=None) -> dict:
    """Train (or resume) a Stage I expert; handles torchrun process groups."""
    from interprior.train.ddp import init_distributed, shutdown

    info = init_distributed()
    try:
        return ExpertTrainer(cfg, resume=resume, dist=info, console=console).train()
    finally:
        shutdown(info)
