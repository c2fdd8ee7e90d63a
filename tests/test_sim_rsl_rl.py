"""The rsl_rl adapter runs a real PPO iteration of rsl-rl-lib on the G1 + box env."""

from __future__ import annotations

import numpy as np
import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner

from interprior.sim.control import action_map_for
from interprior.sim.env import EnvConfig, HoiVecEnv
from interprior.sim.reset import MotionLibrary
from interprior.sim.rsl_rl import RslRlVecEnv
from interprior.sim.scene import BoxObject, build_embodiment_scene
from tests.test_sim_env import g1_reference


def test_rsl_rl_adapter_runs_ppo(tmp_path):
    torch.manual_seed(0)
    scene = build_embodiment_scene("g1_39", BoxObject())
    lib = MotionLibrary.from_sequences([g1_reference(scene, 30)], scene, "hinge")
    env = HoiVecEnv(scene, lib, EnvConfig(num_envs=8, nthread=1, max_episode_steps=20),
                    action_map_for(scene, "joint", scale=0.25, offset=lib.qpos[0, scene.actuator_qpos_adr]))
    venv = RslRlVecEnv(env)
    assert isinstance(venv, VecEnv)
    td = venv.get_observations()
    assert td["policy"].shape == (8, 39 * 20 + 15 + 5 * (19 * 39 + 14)) and td["goal"].shape == (8, 5 * (19 * 39 + 14))
    obs, rew, dones, extras = venv.step(torch.zeros(8, 29))
    assert rew.shape == (8,) and dones.shape == (8,) and extras["time_outs"].shape == (8,)
    assert "/reward/track" in extras["log"]
    cfg = {
        "num_steps_per_env": 8, "save_interval": 1000, "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "algorithm": {"class_name": "PPO", "num_learning_epochs": 1, "num_mini_batches": 2, "learning_rate": 1e-4},
        "actor": {"class_name": "MLPModel", "hidden_dims": [32, 32], "distribution_cfg": {
            "class_name": "GaussianDistribution", "init_std": 0.3}},
        "critic": {"class_name": "MLPModel", "hidden_dims": [32, 32]},
    }
    runner = OnPolicyRunner(venv, cfg, log_dir=None, device="cpu")
    before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    runner.learn(num_learning_iterations=2)
    after = list(runner.alg.actor.parameters())
    assert any(not torch.allclose(a, b) for a, b in zip(after, before, strict=True))
    assert np.isfinite(rew.numpy()).all()
