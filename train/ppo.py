"""PPO for the InterMimic+ expert on rsl-rl-lib's machinery (paper Sec. 3.2, supplementary E, Table B).

What comes from ``rsl_rl`` (5.5.1) unchanged: :class:`rsl_rl.storage.RolloutStorage` (rollout buffers, shuffled
minibatches), ``PPO.act`` / ``process_env_step`` (transition recording, bootstrapping on time-outs),
``PPO.compute_returns`` (GAE with gamma / lambda, advantage normalisation), the Gaussian distribution
(``rsl_rl.modules.distribution.GaussianDistribution``, here with a fixed std), gradient averaging across processes
(``PPO.reduce_parameters`` / ``broadcast_parameters``, used by :mod:`interprior.train.ddp`) and ``save``/``load``.

What :class:`InterMimicPPO` changes, and why it overrides ``update`` instead of calling it: rsl_rl's update builds
its loss inline (surrogate + value + entropy), so the **action-bounds loss** of Table B (weight 10; rl_games'
``bound_loss``: ``sum_j relu(mu_j - 1.1)^2 + relu(-1.1 - mu_j)^2``) and the separate actor-loss weight cannot be
added from outside.  The override keeps rsl_rl's structure (same minibatch generator, clipped surrogate, clipped
value loss, gradient clipping, normaliser update) and adds the bounds term.  The LR is constant (Table B: 2e-5, no
KL-adaptive schedule).  **bf16 autocast** (CPU AMX: PPO update of 16,384 samples 1.36 s vs 15.2 s fp32,
measurements.md §5) wraps the network forward passes in both :meth:`act` and :meth:`update`; distributions, losses
and the optimiser stay in float32.

The plain networks of :mod:`interprior.policies.expert` are wrapped by :class:`RslRlModel`, which gives them the
model interface rsl_rl's PPO and storage call (``forward(obs: TensorDict, masks, hidden_state, stochastic_output)``,
``get_output_log_prob``, ``output_distribution_params``, ...), reading one observation group of the TensorDict.
"""

from __future__ import annotations

import contextlib

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.modules.distribution import GaussianDistribution
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict
from torch import nn


def autocast(enabled: bool):
    """bf16 autocast on the CPU (a no-op context when disabled)."""
    if not enabled:
        return contextlib.nullcontext()
    return torch.autocast(device_type="cpu", dtype=torch.bfloat16)


def bounds_loss(mu: torch.Tensor, soft_bound: float = 1.1) -> torch.Tensor:
    """Mean over the batch of ``sum_j relu(mu_j - b)^2 + relu(-b - mu_j)^2``: mu (M, A) action means, b unitless."""
    high = torch.clamp_min(mu - soft_bound, 0.0) ** 2
    low = torch.clamp_max(mu + soft_bound, 0.0) ** 2
    return (high + low).sum(-1).mean()


class RslRlModel(nn.Module):
    """An rsl_rl-compatible model around a plain network ``net((M, D)) -> (M, out)`` reading group ``obs_group``.

    ``distribution``: a :class:`GaussianDistribution` for the actor, None for the critic.  Network outputs are cast
    to float32 before the distribution (bf16 autocast stays inside the network).
    """

    is_recurrent = False

    def __init__(self, net: nn.Module, obs_group: str = "policy", distribution: GaussianDistribution | None = None):
        super().__init__()
        self.net, self.obs_group, self.distribution = net, obs_group, distribution

    def forward(self, obs: TensorDict, masks=None, hidden_state=None, stochastic_output: bool = False) -> torch.Tensor:
        out = self.net(obs[self.obs_group]).float()
        if self.distribution is None:
            return out
        if stochastic_output:
            self.distribution.update(out)
            return self.distribution.sample()
        return out

    # -- the parts of rsl_rl's model interface PPO and the storage use ------------------------------------------
    def reset(self, dones=None, hidden_state=None) -> None:
        pass

    def get_hidden_state(self):
        return None

    def detach_hidden_state(self, dones=None) -> None:
        pass

    @property
    def output_mean(self) -> torch.Tensor:
        return self.distribution.mean

    @property
    def output_std(self) -> torch.Tensor:
        return self.distribution.std

    @property
    def output_entropy(self) -> torch.Tensor:
        return self.distribution.entropy

    @property
    def output_distribution_params(self) -> tuple[torch.Tensor, ...]:
        return self.distribution.params

    def get_output_log_prob(self, outputs: torch.Tensor) -> torch.Tensor:
        return self.distribution.log_prob(outputs)

    def get_kl_divergence(self, old, new) -> torch.Tensor:
        return self.distribution.kl_divergence(old, new)

    def update_normalization(self, obs: TensorDict) -> None:
        if hasattr(self.net, "update_normalization"):
            self.net.update_normalization(obs[self.obs_group])


class InterMimicPPO(PPO):
    """rsl_rl PPO + action-bounds loss, actor-loss weight and bf16 autocast (see module doc)."""

    def __init__(self, actor: RslRlModel, critic: RslRlModel, storage: RolloutStorage, *, bounds_loss_coef: float = 10.0,
                 soft_bound: float = 1.1, actor_loss_coef: float = 1.0, bf16: bool = True, **kwargs):
        kwargs.setdefault("schedule", "fixed")
        super().__init__(actor, critic, storage, use_mixed_precision=bf16, **kwargs)
        self.bounds_loss_coef, self.soft_bound, self.actor_loss_coef = bounds_loss_coef, soft_bound, actor_loss_coef

    def act(self, obs: TensorDict) -> torch.Tensor:
        with torch.inference_mode(), autocast(self.use_mixed_precision):
            return super().act(obs)

    def update(self) -> dict[str, float]:  # noqa: C901 - mirrors rsl_rl's PPO.update with the bounds term added
        sums = {"value": 0.0, "surrogate": 0.0, "bounds": 0.0, "entropy": 0.0, "kl": 0.0, "clip_fraction": 0.0}
        n = 0
        for batch in self.storage.mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
            if self.normalize_advantage_per_mini_batch:
                with torch.no_grad():
                    batch.advantages = (batch.advantages - batch.advantages.mean()) / (batch.advantages.std() + 1e-8)
            with autocast(self.use_mixed_precision):
                self.actor(batch.observations, stochastic_output=True)
                values = self.critic(batch.observations).float()
            log_prob = self.actor.get_output_log_prob(batch.actions)
            mu = self.actor.output_mean
            entropy = self.actor.output_entropy
            with torch.no_grad():
                kl = self.actor.get_kl_divergence(batch.old_distribution_params, self.actor.output_distribution_params)
            ratio = torch.exp(log_prob - torch.squeeze(batch.old_actions_log_prob))
            adv = torch.squeeze(batch.advantages)
            surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - self.clip_param, 1.0 + self.clip_param)).mean()
            if self.use_clipped_value_loss:
                v_clip = batch.values + (values - batch.values).clamp(-self.clip_param, self.clip_param)
                value_loss = torch.max((values - batch.returns).pow(2), (v_clip - batch.returns).pow(2)).mean()
            else:
                value_loss = (batch.returns - values).pow(2).mean()
            b_loss = bounds_loss(mu, self.soft_bound)
            loss = (self.actor_loss_coef * surrogate + self.value_loss_coef * value_loss
                    + self.bounds_loss_coef * b_loss - self.entropy_coef * entropy.mean())
            self.optimizer.zero_grad()
            loss.backward()
            if self.is_multi_gpu:
                self.reduce_parameters()
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            self.optimizer.step()
            sums["value"] += value_loss.item()
            sums["surrogate"] += surrogate.item()
            sums["bounds"] += b_loss.item()
            sums["entropy"] += entropy.mean().item()
            sums["kl"] += kl.mean().item()
            sums["clip_fraction"] += ((ratio - 1.0).abs() > self.clip_param).float().mean().item()
            n += 1
        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)
        self.critic.update_normalization(obs)
        self.storage.clear()
        return {k: v / max(n, 1) for k, v in sums.items()}


def build_ppo(actor_net: nn.Module, critic_net: nn.Module, obs: TensorDict, num_envs: int, num_actions: int, ppo_cfg,
              multi_gpu_cfg: dict | None = None, obs_group: str = "policy") -> InterMimicPPO:
    """Wrap the plain networks and build :class:`InterMimicPPO` with its rollout storage from a resolved
    :class:`interprior.train.config.PPOConfig` (``num_mini_batches`` set)."""
    dist = GaussianDistribution(num_actions, init_std=ppo_cfg.init_std, learn_std=ppo_cfg.learn_std)
    actor = RslRlModel(actor_net, obs_group, dist)
    critic = RslRlModel(critic_net, obs_group, None)
    storage = RolloutStorage("rl", num_envs, ppo_cfg.horizon, obs.select(obs_group), [num_actions], "cpu")
    return InterMimicPPO(
        actor, critic, storage, bounds_loss_coef=ppo_cfg.bounds_loss_coef, soft_bound=ppo_cfg.soft_bound,
        actor_loss_coef=ppo_cfg.actor_loss_coef, bf16=ppo_cfg.bf16, num_learning_epochs=ppo_cfg.num_learning_epochs,
        num_mini_batches=max(1, ppo_cfg.num_mini_batches), clip_param=ppo_cfg.clip_param, gamma=ppo_cfg.gamma,
        lam=ppo_cfg.lam, value_loss_coef=ppo_cfg.value_loss_coef, entropy_coef=ppo_cfg.entropy_coef,
        learning_rate=ppo_cfg.learning_rate, max_grad_norm=ppo_cfg.max_grad_norm,
        use_clipped_value_loss=ppo_cfg.use_clipped_value_loss, multi_gpu_cfg=multi_gpu_cfg, device="cpu")
