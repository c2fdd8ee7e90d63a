"""bfloat16 goal tokens (``EnvConfig.goal_dtype``): the fused kernel's bfloat16 tokens are its float32 tokens
rounded to nearest even, bit for bit; they stay within bfloat16 rounding of the torch reference; the env, the
rsl_rl adapter, the post-training reward and an expert actor under bf16 autocast see the same inputs up to that
rounding.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from interprior.sim import goals as G
from interprior.sim import observations as O
from interprior.sim.env import observation_and_goals
from tests.test_sim_fused import ATOL, case

pytest.importorskip("numba")

BF16 = torch.bfloat16


def bits(t: torch.Tensor) -> torch.Tensor:
    return t.view(torch.int16)


@pytest.mark.parametrize("b", [52, 39, 17])
@pytest.mark.parametrize("task", G.TASKS)
def test_bf16_tokens_are_the_float32_tokens_rounded(b, task):
    cur, lib, idx, base, off = case(b, seed=11 + G.TASKS.index(task))
    masks = G.task_masks(task, base, lib.contact[idx[:, -1]] > 0.5)
    goal, full, _ = G.library_goal_tokens(cur, lib, idx, masks, off)
    goal16, full16, res16 = G.library_goal_tokens(cur, lib, idx, masks, off, dtype=BF16)
    assert goal16.dtype == full16.dtype == BF16 and full16.shape == full.shape
    assert torch.equal(bits(full16), bits(full.to(BF16)))
    # masked: the same values (a hidden entry is +0.0 where torch's x * 0 may give -0.0)
    assert torch.equal(goal16.float(), goal.to(BF16).float())
    assert (goal16 is full16) == (task == "full")
    # within bfloat16 rounding (8 significant bits) of the torch reference
    ref_goal, ref_full = G.goal_tokens(G.goal_residual(lib.index(idx), cur), masks, off)
    torch.testing.assert_close(full16.float(), ref_full, atol=ATOL, rtol=2.0**-8)
    torch.testing.assert_close(goal16.float(), ref_goal, atol=ATOL, rtol=2.0**-8)
    # the residual views are views into the bfloat16 full tokens
    assert res16["human"].dtype == BF16 and res16["human"].untyped_storage().data_ptr() == full16.data_ptr()


def test_bf16_rounding_hand_computed():
    """Position residuals of chosen values (heading = identity, current body at the origin): ties round to even,
    above-half rounds up, a value beyond bfloat16's max finite (3.39e38) becomes inf, small ones keep 8 bits."""
    b = 39
    cur, lib, idx, masks, off = case(b, n=1, frames=4, seed=1)
    cur.body_quat[0, 0] = torch.tensor([1.0, 0.0, 0.0, 0.0])  # heading identity: dpos x = lib x - cur x
    cur.body_pos[0] = 0.0
    values = [1.0 + 2**-8, 1.0 + 3 * 2**-8, 1.0 + 2**-8 + 2**-20, -1.0 - 2**-8, 3.4e38, 1e-3]
    expect = [1.0, 1.015625, 1.0078125, -1.0, float("inf"), 0.00099945068359375]
    idx[:] = 2
    lib.body_pos[2, : len(values), 0] = torch.tensor(values)
    _, full16, _ = G.library_goal_tokens(cur, lib, idx, G.task_masks("full", masks), off, dtype=BF16)
    got = full16[0, 0, : 12 * len(values) : 12].float()
    assert got.tolist() == expect
    assert full16[0, 4, -1].item() == off[0, 4].item()  # the offset (an integer <= 128) is exact
    assert torch.all(full16[0, :, 17 * b + 12:19 * b + 13].float() == 1.0)  # mask columns


def test_bf16_tokens_nan_inf_and_fallback(monkeypatch):
    cur, lib, idx, masks, off = case(39, n=6, frames=20)
    cur.body_pos[2, 7, 0] = float("nan")
    cur.body_lin_vel[3, 0, 2] = float("inf")
    goal, full, _ = G.library_goal_tokens(cur, lib, idx, masks, off)
    goal16, full16, _ = G.library_goal_tokens(cur, lib, idx, masks, off, dtype=BF16)
    torch.testing.assert_close(full16.float(), full.to(BF16).float(), atol=0, rtol=0, equal_nan=True)
    torch.testing.assert_close(goal16.float(), goal.to(BF16).float(), atol=0, rtol=0, equal_nan=True)
    assert torch.isnan(goal16[2]).any() and torch.isfinite(goal16[[0, 1, 4, 5]].float()).all()
    # without numba: the torch reference kernels, then rounded
    monkeypatch.setattr(O, "_FUSED", False)
    tg, tf, tres = G.library_goal_tokens(cur, lib, idx, masks, off, dtype=BF16)
    assert tg.dtype == tf.dtype == tres["human"].dtype == BF16
    torch.testing.assert_close(tf.float(), full16.float(), atol=ATOL, rtol=2.0**-8, equal_nan=True)
    monkeypatch.undo()
    cur, lib, idx, masks, off = case(39, n=5, frames=20)  # the env kernel, both paths
    args = (masks.human, masks.interaction, masks.object, off, "random")
    fused, _ = observation_and_goals(cur, lib, *args, goal_index=idx, fused=True, goal_dtype=BF16)
    ref, _ = observation_and_goals(cur, lib.index(idx), *args, fused=False, goal_dtype=BF16)
    assert fused["obs"].dtype == torch.float32 and fused["goal"].dtype == ref["goal"].dtype == BF16
    for k in ("goal", "goal_full"):
        torch.testing.assert_close(fused[k].float(), ref[k].float(), atol=ATOL, rtol=2.0**-8)
    with pytest.raises(ValueError, match="goal token dtype"):
        G.token_dtype("float16")


def _g1_envs(goal_dtypes, **kw):
    from interprior.sim.control import action_map_for
    from interprior.sim.env import EnvConfig, HoiVecEnv
    from interprior.sim.reset import MotionLibrary
    from interprior.sim.scene import BoxObject, build_embodiment_scene
    from tests.test_sim_env import g1_reference

    scene = build_embodiment_scene("g1_39", BoxObject((0.2, 0.2, 0.2)))
    lib = MotionLibrary.from_sequences([g1_reference(scene, 12)], scene, "hinge")
    amap = action_map_for(scene, "joint", offset=lib.qpos[0, scene.actuator_qpos_adr])
    return [HoiVecEnv(scene, lib, EnvConfig(num_envs=6, nthread=1, seed=2, goal_dtype=d, **kw), amap)
            for d in goal_dtypes]


def test_env_and_rsl_rl_with_bf16_tokens():
    """Two G1 envs, float32 and bfloat16 tokens, same seed and actions (resets included): the same simulation, the
    bfloat16 observations are the float32 ones rounded; the rsl_rl policy group is float32 with the goal columns
    rounded; the post-training reward (masked goal distance in float32 from the bfloat16 residual) is within
    rounding of the float32 env's."""
    from interprior.sim.rsl_rl import RslRlVecEnv

    tau = 6.0  # splits this clip's masked L goal distances (~1-16)
    e32, e16 = _g1_envs(("float32", "bfloat16"), reward="post_training", task="random", goal_threshold=tau)
    v32, v16 = RslRlVecEnv(e32), RslRlVecEnv(e16)
    td32, td16 = v32.get_observations(), v16.get_observations()
    dx = td32["obs"].shape[1]
    succ = torch.zeros(6, dtype=torch.long)
    for step in range(14):  # the 12-frame clip ends: every env is reset on the way
        assert td16["policy"].dtype == torch.float32 and td16["goal"].dtype == td16["goal_full"].dtype == BF16
        assert torch.equal(td16["obs"], td32["obs"])
        assert torch.equal(bits(td16["goal_full"]), bits(td32["goal_full"].to(BF16)))
        assert torch.equal(td16["goal"].float(), td32["goal"].to(BF16).float())
        rounded = torch.cat([td32["policy"][:, :dx], td32["policy"][:, dx:].to(BF16).float()], -1)
        assert torch.equal(td16["policy"], rounded)
        a = 0.05 * torch.randn(6, 29, generator=torch.Generator().manual_seed(step))
        td32, r32, d32, x32 = v32.step(a)
        td16, r16, d16, x16 = v16.step(a)
        assert torch.equal(d32, d16)
        dist = [G.masked_goal_distance(G.encode_residual({k: v.float() for k, v in e._goal_enc[0].items()},
                                                          e._goal_enc[1], G.goal_offsets(e.L))) for e in (e32, e16)]
        torch.testing.assert_close(dist[1], dist[0], atol=1e-4, rtol=2.0**-7)
        succ += x32["reward_terms"]["goal"] > 0
        clear = (dist[0] - tau).abs() > 0.05 * tau  # not within rounding of the threshold
        assert torch.equal(x16["reward_terms"]["goal"][clear], x32["reward_terms"]["goal"][clear])
        torch.testing.assert_close(r16[clear], r32[clear], atol=1e-5, rtol=1e-5)
    assert 0 < int(succ.sum()) < 6 * 14  # both outcomes of the sparse goal reward occurred
    space = e16.single_observation_space
    assert space["goal"].shape == tuple(e16._obs["goal"].shape[1:]) and space["goal"].dtype == np.float32


def test_expert_actor_input_within_bf16_rounding():
    """The expert's input with bfloat16 tokens: the actor (running normaliser fitted on the rollout, bf16 autocast
    as in training) moves by about as much as bf16 autocast already moves it from float32 (measured on the bench
    clips: 0.93-0.94x in mean, 1.1-1.2x in max), i.e. the tokens' rounding is of the network's own bf16 rounding."""
    from interprior.train.ppo import autocast

    from interprior.policies.expert import ExpertActor
    from interprior.sim.rsl_rl import RslRlVecEnv

    e32, e16 = _g1_envs(("float32", "bfloat16"), task="full")
    v32, v16 = RslRlVecEnv(e32), RslRlVecEnv(e16)
    p32, p16 = [v32.get_observations()["policy"]], [v16.get_observations()["policy"]]
    for step in range(8):
        a = 0.05 * torch.randn(6, 29, generator=torch.Generator().manual_seed(step))
        p32.append(v32.step(a)[0]["policy"])
        p16.append(v16.step(a)[0]["policy"])
    p32, p16 = torch.cat(p32), torch.cat(p16)
    torch.manual_seed(0)
    actor = ExpertActor(p32.shape[1], 29)
    with torch.no_grad():
        actor.net[-1].weight.mul_(100)  # undo the small-output init: actions of a trained policy's size
    actor.update_normalization(p32)
    actor.eval()
    with torch.no_grad():
        ref = actor(p32)
        with autocast(True):
            a32, a16 = actor(p32).float(), actor(p16).float()
    own = (a32 - ref).abs()  # what bf16 autocast alone does
    tok = (a16 - a32).abs()  # what the bf16 tokens add
    assert 0 < tok.mean() <= 1.5 * own.mean() and tok.max() <= 2.0 * own.max()
