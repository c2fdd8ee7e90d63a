"""rsl_rl adapter: :class:`interprior.sim.env.HoiVecEnv` as an ``rsl_rl.env.VecEnv`` (rsl-rl-lib >= 5).

Observation groups of the returned ``TensorDict`` (batch size N, all flattened per env):

  * ``policy``: x_t + the goals named by ``actor_goal`` (default ``goal_full``: the expert's full reference);
  * ``obs``: x_t alone (N, Dx); ``goal`` (N, G*F) masked goals; ``goal_full`` (N, G*F) unmasked goals.

Use ``obs_groups={"actor": ["policy"], "critic": ["policy"]}`` for the Stage I expert, or e.g.
``{"student": ["obs", "goal"], "teacher": ["obs", "goal_full"]}`` for distillation.  ``extras["time_outs"]`` marks
truncations (bootstrapped by PPO); ``extras["log"]`` holds the mean of every reward factor and termination.
"""

from __future__ import annotations

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict


class RslRlVecEnv(VecEnv):
    def __init__(self, env, actor_goal: str = "goal_full"):
        if actor_goal not in ("goal", "goal_full"):
            raise ValueError(f"actor_goal must be 'goal' or 'goal_full', got {actor_goal!r}")
        self.env = env
        self.actor_goal = actor_goal
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = int(env.cfg.max_episode_steps)
        self.device = "cpu"
        self.cfg = env.cfg.to_dict()

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length_buf = value.to(torch.long)

    def _td(self, obs: dict[str, torch.Tensor]) -> TensorDict:
        n = self.num_envs
        goal, full = obs["goal"].reshape(n, -1), obs["goal_full"].reshape(n, -1)
        actor = torch.cat([obs["obs"], full if self.actor_goal == "goal_full" else goal], dim=-1)
        return TensorDict({"policy": actor, "obs": obs["obs"], "goal": goal, "goal_full": full}, batch_size=[n])

    def get_observations(self) -> TensorDict:
        return self._td(self.env.get_observations())

    def step(self, actions: torch.Tensor):
        obs, rew, terminated, truncated, info = self.env.step(actions.detach().cpu())
        dones = (terminated | truncated).to(torch.long)
        log = {f"/reward/{k}": v.float().mean() for k, v in info["reward_terms"].items()}
        log.update({f"/termination/{k}": v.float().mean() for k, v in info["terminations"].items()})
        # "reward_terms": the per-env (N,) reward factors, for callers that score episodes (rsl_rl reads the others)
        extras = {"time_outs": info["time_outs"], "log": log, "reward_terms": info["reward_terms"]}
        return self._td(obs), rew, dones, extras
