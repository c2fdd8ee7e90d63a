"""Stage I pieces without a simulator: Table B config and its scaling, overrides, bounds loss, networks, PPO update."""

from __future__ import annotations

import math

import pytest
import torch
from interprior.train.config import ExpertConfig, apply_overrides, build_env_config
from interprior.train.ppo import bounds_loss, build_ppo
from tensordict import TensorDict

from interprior.errors import InputError
from interprior.policies.expert import ExpertActor, ExpertCritic

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_table_b_defaults():
    p = ExpertConfig().ppo
    assert (p.gamma, p.lam, p.learning_rate, p.minibatch_size, p.horizon) == (0.99, 0.95, 2e-5, 16384, 32)
    assert (p.actor_loss_coef, p.value_loss_coef, p.bounds_loss_coef) == (1.0, 5.0, 10.0)
    assert p.init_std == pytest.approx(math.exp(-2.9))
    n = ExpertConfig().network
    assert n.actor_hidden == n.critic_hidden == (1024, 1024, 512) and n.activation == "relu"
    env = build_env_config(ExpertConfig(), "smplx_humanoid")
    assert env.max_episode_steps == 300 and env.task == "full" and env.reward == "expert"
    assert env.impulses is not None and env.dynamics is not None
    g1 = build_env_config(ExpertConfig(), "g1_39")
    assert g1.dynamics.friction == (1.0, 3.0) and g1.dynamics.kp_scale == (0.8, 1.2)  # Table D


@pytest.mark.parametrize("envs, n_mb, mb", [(4096, 8, 16384), (8192, 16, 16384), (512, 8, 2048), (64, 8, 256),
                                            (1000, 8, 4000), (16, 2, 256), (3, 1, 96)])
def test_minibatch_scales_with_envs(envs, n_mb, mb):
    cfg = ExpertConfig().resolve(envs)
    assert cfg.ppo.num_mini_batches == n_mb and cfg.ppo.minibatch_size == mb
    assert cfg.ppo.minibatch_size <= 16384 and cfg.ppo.learning_rate == 2e-5  # everything else kept
    assert ExpertConfig().ppo.num_mini_batches == 0  # the original is not modified


def test_overrides_nested_and_errors(tmp_path):
    cfg = apply_overrides(ExpertConfig(), {"ppo": {"horizon": 8}, "network": {"actor_hidden": [32, 16]},
                                           "env": {"impulses": {"prob": 0.5}}})
    assert cfg.ppo.horizon == 8 and cfg.network.actor_hidden == (32, 16)
    env = build_env_config(cfg, "smplx_humanoid")
    assert env.impulses.prob == 0.5 and env.impulses.obj_lin == 0.5  # other fields keep their defaults
    assert build_env_config(apply_overrides(cfg, {"env": {"dynamics": None}}), "g1").dynamics is None
    with pytest.raises(InputError, match="ppo.horizn"):
        apply_overrides(ExpertConfig(), {"ppo": {"horizn": 3}})
    with pytest.raises(InputError, match="env.impulses.pro"):
        build_env_config(apply_overrides(ExpertConfig(), {"env": {"impulses": {"pro": 1}}}), "g1")
    p = cfg.resolve(16).save(tmp_path / "c.json")
    back = ExpertConfig.load(p)
    assert back == cfg.resolve(16)
    assert ExpertConfig().shapes.count == 4  # object-shape augmentation on by default (paper Sec. 3.2)
    shapes = apply_overrides(cfg, {"shapes": {"count": 2, "uniform_scale": [0.95, 1.05]}}).shapes
    assert shapes.count == 2 and shapes.uniform_scale == (0.95, 1.05) and shapes.kinds == ("uniform", "nonuniform")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match="bad.json"):
        ExpertConfig.load(tmp_path / "bad.json")


def test_bounds_loss_hand_computed():
    mu = torch.tensor([[1.2, -1.5, 0.3], [0.0, 1.0, -1.1]])
    # row 0: (1.2 - 1.1)^2 + (-1.1 + 1.5)^2 = 0.01 + 0.16; row 1: inside the bound -> 0
    assert bounds_loss(mu, 1.1).item() == pytest.approx((0.01 + 0.16) / 2, rel=1e-5)
    assert bounds_loss(torch.zeros(4, 7)).item() == 0.0


def test_expert_networks_are_separate_plain_mlps():
    actor, critic = ExpertActor(40, 6), ExpertCritic(40)
    lin = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in lin] == [1024, 1024, 512, 6]
    assert any(isinstance(m, torch.nn.ReLU) for m in actor.net)
    assert critic(torch.zeros(3, 40)).shape == (3, 1) and actor(torch.zeros(3, 40)).shape == (3, 6)
    assert not set(map(id, actor.parameters())) & set(map(id, critic.parameters()))
    x = torch.randn(500, 40) * 3 + 2
    actor.update_normalization(x)
    assert actor.normalizer(x).mean().abs() < 0.05 and (actor.normalizer(x).std() - 1).abs() < 0.05
    with pytest.raises(ValueError, match="width 40"):
        actor(torch.zeros(2, 39))


def _ppo(num_envs=16, horizon=4, bounds=10.0):
    from interprior.train.config import PPOConfig

    actor, critic = ExpertActor(5, 2, (32, 32)), ExpertCritic(5, (32, 32))
    obs = TensorDict({"policy": torch.zeros(num_envs, 5)}, batch_size=[num_envs])
    pc = PPOConfig(horizon=horizon, num_mini_batches=2, learning_rate=1e-3, num_learning_epochs=2,
                   bounds_loss_coef=bounds)
    return build_ppo(actor, critic, obs, num_envs, 2, pc), actor


def _rollout(alg, rew_fn, num_envs=16, horizon=4):
    g = torch.Generator().manual_seed(0)
    for _ in range(horizon):
        obs = TensorDict({"policy": torch.randn(num_envs, 5, generator=g)}, batch_size=[num_envs])
        a = alg.act(obs)
        alg.process_env_step(obs, rew_fn(a), torch.zeros(num_envs, dtype=torch.long), {"time_outs": torch.zeros(num_envs)})
    alg.compute_returns(TensorDict({"policy": torch.zeros(num_envs, 5)}, batch_size=[num_envs]))


def test_ppo_update_follows_advantage_and_bounds():
    torch.manual_seed(0)
    alg, actor = _ppo()
    # reward = first action component: PPO must raise the mean of action 0
    x = torch.randn(64, 5)
    before = actor(x)[:, 0].mean().item()
    for _ in range(15):
        _rollout(alg, lambda a: a[:, 0].float())
        losses = alg.update()
    assert set(losses) >= {"value", "surrogate", "bounds", "kl"}
    assert actor(x)[:, 0].mean().item() > before + 0.05
    # means far outside the soft bound are pulled back by the bounds loss even with zero advantages
    alg, actor = _ppo()
    with torch.no_grad():
        actor.net[-1].bias.fill_(3.0)
    for _ in range(5):
        _rollout(alg, lambda a: torch.zeros(a.shape[0]))
        losses = alg.update()
    assert losses["bounds"] > 0 and actor(x).mean().item() < 3.0 - 0.01


def test_bf16_autocast_inference_keeps_float32_actions():
    alg, _ = _ppo()
    obs = TensorDict({"policy": torch.randn(16, 5)}, batch_size=[16])
    a = alg.act(obs)
    assert a.dtype == torch.float32 and alg.transition.values.dtype == torch.float32


def test_table_c_penalties_hand_computed():
    from interprior.train.g1_terms import TableCWeights, feet_distance_reward, g1_penalties, table_c_factor

    d = torch.tensor([0.3, 0.1, 0.6, 1.5])
    want = torch.tensor([1.0, 0.5 * math.exp(-10.0) + 0.5, 0.5 + 0.5 * math.exp(-10.0), 0.5 + 0.5 * math.exp(-50.0)])
    torch.testing.assert_close(feet_distance_reward(d, 0.2, 0.5), want)
    n, j = 1, 3
    up = torch.tensor([[[1.0, 0, 0, 0], [1.0, 0, 0, 0]]])
    tilt = torch.tensor([[[math.cos(0.25), math.sin(0.25), 0, 0], [1.0, 0, 0, 0]]])  # left foot rolled 0.5 rad
    kw = dict(tau_pd=torch.tensor([[10.0, -50.0, 1.0]]), tau_max=torch.tensor([20.0, 20.0, 20.0]),
              q=torch.tensor([[0.0, 2.0, -0.1]]), q_lo=-torch.ones(j), q_hi=torch.ones(j),
              qdot=torch.tensor([[1.0, 2.0, 0.0]]), tau=torch.tensor([[3.0, 4.0, 0.0]]),
              action=torch.ones(n, 2), prev_action=torch.zeros(n, 2), root_ang_vel=torch.tensor([[0.0, 0.0, 2.0]]),
              root_lin_vel=torch.tensor([[1.0, 0.0, 0.0]]), feet_pos=torch.tensor([[[0.0, 0.15, 0.0], [0.0, -0.15, 0.0]]]))
    p = g1_penalties(feet_quat=up, **kw)
    assert p["torque_limits"].item() == 1 and p["dof_pos_limits"].item() == 1
    assert p["energy"].item() == pytest.approx(math.hypot(3.0, 8.0)) and p["dof_vel"].item() == pytest.approx(5.0)
    assert p["action_rate"].item() == 2 and p["torque"].item() == pytest.approx(5.0)
    assert p["ang_vel"].item() == 4 and p["base_vel"].item() == 1
    assert p["feet_distance"].item() == pytest.approx(0.0, abs=1e-6) and p["feet_orientation"].item() == pytest.approx(0)
    pt = g1_penalties(feet_quat=tilt, **kw)
    assert pt["feet_orientation"].item() == pytest.approx(math.sqrt(math.sin(0.5)), rel=1e-5)
    w = TableCWeights()
    total = 2 * 1 + 5 * 1 + 1e-4 * math.hypot(3, 8) + 4e-4 * 5 + 0.1 * 2 + 2e-3 * 5 + 0.01 * 4 + 0.1 * 1
    assert table_c_factor(p, w).item() == pytest.approx(math.exp(-total), rel=1e-5)
