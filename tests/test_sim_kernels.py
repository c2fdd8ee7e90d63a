"""Hand-computed checks of the pure sim kernels (observations, goals, masks, rewards, terminations, perturbations)."""

from __future__ import annotations

import math

import pytest
import torch

from interprior.geometry import rotations as R
from interprior.sim import goals as G
from interprior.sim import perturbations as P
from interprior.sim import rewards as RW
from interprior.sim import terminations as T
from interprior.sim.observations import OBS_LAYOUT, compute_observation, flatten_observation, observation_size
from interprior.sim.state import HoiState


def yawq(deg: float) -> torch.Tensor:
    return R.yaw_quat(torch.tensor(math.radians(deg)))


def simple_state(n=1, b=3, yaw=90.0) -> HoiState:
    s = HoiState.zeros((n,), b)
    s.body_pos[:, 0] = torch.tensor([1.0, 2.0, 0.9])
    s.body_quat[:] = yawq(yaw)
    s.body_pos[:, 1] = torch.tensor([1.0, 3.0, 1.0])  # 1 m along world +y = ahead of a 90 deg yaw
    s.body_lin_vel[:, 1] = torch.tensor([0.0, 2.0, 0.0])
    s.obj_pos[:] = torch.tensor([0.0, 2.0, 0.5])  # 1 m along world -x = to the root's left
    s.obj_quat[:] = yawq(yaw)
    s.body_obj_vec[:, 1] = torch.tensor([0.0, 0.5, 0.0])
    s.body_obj_dist[:, 1] = 0.5
    s.contact[:, 2] = 1.0
    return s


def test_observation_heading_frame_hand_computed():
    obs = compute_observation(simple_state())
    torch.testing.assert_close(obs["body_pos"][0, 0], torch.tensor([0.0, 0.0, 0.9]), atol=1e-6, rtol=0)
    torch.testing.assert_close(obs["body_pos"][0, 1], torch.tensor([1.0, 0.0, 1.0]), atol=1e-6, rtol=0)
    torch.testing.assert_close(obs["body_lin_vel"][0, 1], torch.tensor([2.0, 0.0, 0.0]), atol=1e-6, rtol=0)
    torch.testing.assert_close(obs["obj_pos"][0], torch.tensor([0.0, 1.0, 0.5]), atol=1e-6, rtol=0)
    ident6 = torch.tensor([1.0, 0, 0, 0, 0, 1.0])
    torch.testing.assert_close(obs["body_rot"][0, 0], ident6, atol=1e-6, rtol=0)
    torch.testing.assert_close(obs["obj_rot"][0], ident6, atol=1e-6, rtol=0)
    torch.testing.assert_close(obs["body_obj_vec"][0, 1], torch.tensor([0.5, 0.0, 0.0]), atol=1e-6, rtol=0)
    assert obs["contact"][0, :, 0].tolist() == [0.0, 0.0, 1.0]


def test_observation_invariant_to_yaw_and_planar_translation():
    g = torch.Generator().manual_seed(0)
    n, b = 8, 52
    s = HoiState.zeros((n,), b)
    for f in ("body_pos", "body_lin_vel", "body_ang_vel", "obj_pos", "obj_lin_vel", "obj_ang_vel", "body_obj_vec"):
        getattr(s, f).copy_(torch.randn(getattr(s, f).shape, generator=g))
    s.body_quat.copy_(R.quat_normalize(torch.randn(n, b, 4, generator=g)))
    s.obj_quat.copy_(R.quat_normalize(torch.randn(n, 4, generator=g)))
    q = yawq(37.0)
    t = torch.tensor([3.0, -2.0, 0.0])
    moved = s.clone()
    for f in ("body_pos", "obj_pos"):
        setattr(moved, f, R.quat_rotate(q, getattr(s, f)) + t)
    for f in ("body_lin_vel", "body_ang_vel", "obj_lin_vel", "obj_ang_vel", "body_obj_vec"):
        setattr(moved, f, R.quat_rotate(q, getattr(s, f)))
    moved.body_quat = R.quat_mul(q, s.body_quat)
    moved.obj_quat = R.quat_mul(q, s.obj_quat)
    a, c = compute_observation(s), compute_observation(moved)
    for k in OBS_LAYOUT:
        torch.testing.assert_close(a[k], c[k], atol=1e-4, rtol=0)


@pytest.mark.parametrize("b", [52, 39])
def test_observation_shapes_match_paper(b):
    obs = compute_observation(HoiState.zeros((4,), b))
    assert obs["body_pos"].shape == (4, b, 3) and obs["body_obj_vec"].shape == (4, b, 3)
    assert obs["contact"].shape == (4, b, 1)
    flat = flatten_observation(obs)
    assert flat.shape == (4, observation_size(b))
    assert observation_size(b) == b * (3 + 6 + 3 + 3 + 3 + 1 + 1) + 15


def test_goal_residual_hand_computed():
    cur = simple_state()
    goal = cur.map(lambda x: x[:, None].repeat_interleave(2, 1).clone())  # (1, 2, ...)
    goal.body_pos[0, 0, 1] += torch.tensor([0.0, 1.0, 0.0])  # 1 m further ahead (world +y)
    goal.body_quat[0, 1, 0] = yawq(120.0)  # 30 deg more yaw
    goal.obj_pos[0, 1] += torch.tensor([-1.0, 0.0, 0.0])
    goal.contact[0, 1, 1] = 1.0
    d = G.goal_residual(goal, cur)
    assert d["human"].shape == (1, 2, 3, G.HUMAN_FEATURES)
    torch.testing.assert_close(d["human"][0, 0, 1, :3], torch.tensor([1.0, 0.0, 0.0]), atol=1e-6, rtol=0)
    torch.testing.assert_close(d["human"][0, 1, 0, 3:6], torch.tensor([0.0, 0.0, math.pi / 6]), atol=1e-5, rtol=0)
    torch.testing.assert_close(d["object"][0, 1, :3], torch.tensor([0.0, 1.0, 0.0]), atol=1e-6, rtol=0)
    assert d["interaction"][0, 1, 1, 4] == 1.0
    masks = G.GoalMasks(human=torch.zeros(1, 2, 3, dtype=torch.bool), interaction=torch.zeros(1, 2, 3, dtype=torch.bool),
                        object=torch.tensor([[False, True]]))
    enc = G.encode_goals(goal, cur, masks, torch.tensor([[1, 5]]))
    assert enc["goal_human"].abs().sum() == 0 and enc["goal_interaction"].abs().sum() == 0
    torch.testing.assert_close(enc["goal_object"][0, 1, :3], torch.tensor([0.0, 1.0, 0.0]), atol=1e-6, rtol=0)
    assert G.flatten_goals(enc).shape == (1, 2, 19 * 3 + 14)
    torch.testing.assert_close(G.masked_goal_distance(enc), torch.tensor([1.0]), atol=1e-6, rtol=0)


def test_long_horizon_counts_down_and_resamples():
    g = torch.Generator().manual_seed(1)
    L = torch.tensor([3, 1, 128])
    L1 = G.step_long_horizon(L, generator=g)
    assert L1[0] == 2 and L1[2] == 127 and 1 <= L1[1] <= 128
    s = G.sample_long_horizon(100_000, generator=g)
    assert s.min() == 1 and s.max() == 128
    assert abs(s.float().mean().item() - 64.5) < 0.5
    off = G.goal_offsets(torch.tensor([7, 9]))
    assert off.tolist() == [[1, 2, 4, 16, 7], [1, 2, 4, 16, 9]]
    idx = G.goal_frame_indices(torch.tensor([0, 95]), off, torch.tensor([100, 100]))
    assert idx.tolist() == [[1, 2, 4, 16, 7], [96, 97, 99, 99, 99]]


def test_sampled_masks_match_probabilities_and_persist():
    g = torch.Generator().manual_seed(2)
    cfg = G.MaskConfig()
    n, ng, b = 2048, 5, 52
    m = G.sample_masks(n, ng, b, cfg, g)
    # binomial standard errors: human/interaction sqrt(.09/5.3e5)=4e-4, object sqrt(.25/10240)=5e-3
    assert abs(m.human.float().mean().item() - 0.1) < 0.002
    assert abs(m.interaction.float().mean().item() - 0.1) < 0.002
    assert abs(m.object.float().mean().item() - 0.5) < 0.025
    nxt = G.step_masks(m, cfg, g)
    flips = (nxt.human != m.human).float().mean().item()
    expected = cfg.p_reset * 2 * 0.1 * 0.9  # redraw AND land on the other value
    assert abs(flips - expected) < 0.0004
    for _ in range(50):
        nxt = G.step_masks(nxt, cfg, g)
    assert abs(nxt.human.float().mean().item() - 0.1) < 0.003  # the Bernoulli is stationary
    kept = (nxt.human == m.human).float().mean().item()
    # after 51 steps a bit differs with prob 2p(1-p)(1 - (1-p_reset)^51) (std 3.3e-4 here)
    assert abs((1 - kept) - 0.18 * (1 - 0.99**51)) < 0.002


def test_redraw_positions_is_a_bernoulli_process():
    """step_masks picks its redrawn bits by geometric gaps: every slot independently with probability p."""
    g = torch.Generator().manual_seed(4)
    n, p, reps = 5000, 0.01, 400
    counts = torch.zeros(n)
    sizes = []
    for _ in range(reps):
        pos = G.redraw_positions(n, p, g)
        assert pos.dtype == torch.long and (pos[1:] > pos[:-1]).all() and (pos >= 0).all() and (pos < n).all()
        counts[pos] += 1
        sizes.append(len(pos))
    sizes = torch.tensor(sizes, dtype=torch.float64)
    # K ~ Binomial(5000, 0.01): mean 50, variance 49.5; over 400 draws the mean has std 0.35
    assert abs(sizes.mean().item() - 50) < 1.5 and abs(sizes.var().item() - 49.5) < 12
    # every slot equally likely (no bias towards the start or the end of the array): halves and ends agree
    first, last = counts[: n // 2].mean().item(), counts[n // 2:].mean().item()
    assert abs(first - reps * p) < 0.3 and abs(last - reps * p) < 0.3
    assert abs(counts[:200].mean().item() - reps * p) < 1.0 and abs(counts[-200:].mean().item() - reps * p) < 1.0
    assert G.redraw_positions(10, 0.0, g).numel() == 0 and G.redraw_positions(7, 1.0, g).tolist() == list(range(7))
    dense = torch.stack([torch.bincount(G.redraw_positions(8, 0.9, g), minlength=8) for _ in range(2000)])
    assert dense.max() == 1 and abs(dense.float().mean().item() - 0.9) < 0.01  # high p: gaps of 1 mostly


def test_task_masks():
    g = torch.Generator().manual_seed(3)
    base = G.sample_masks(64, 5, 52, G.MaskConfig(0.5, 0.5, 0.5), g)
    snap = G.task_masks("snapshot", base)
    assert not snap.human[:, :4].any() and not snap.object[:, :4].any()
    assert torch.equal(snap.human[:, 4], base.human[:, 4])
    full = G.task_masks("full", base)
    assert full.human.all() and full.object.all()
    cb = torch.zeros(64, 52, dtype=torch.bool)
    cb[:, [17, 36]] = True
    con = G.task_masks("contact", base, cb)
    assert con.object[:, 4].all() and not con.object[:, :4].any()
    assert con.interaction[:, 4].sum(-1).eq(2).all() and torch.equal(con.human, con.interaction)
    with pytest.raises(ValueError):
        G.task_masks("bogus", base)


def test_tracking_reward_hand_computed():
    ref = simple_state(2, 4)
    sim = ref.clone()
    labels = torch.tensor([[1.0, -1.0, 0.0, 0.0], [1.0, -1.0, 0.0, 0.0]])
    hand = torch.tensor([True, False, False, False])
    sim.contact[:] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    r = RW.tracking_reward(sim, ref, labels, hand)
    torch.testing.assert_close(r["track"], torch.ones(2))
    sim.body_pos[1] += torch.tensor([0.1, 0.0, 0.0])  # every body 0.1 m off
    sim.obj_quat[1] = R.quat_mul(yawq(90.0), ref.obj_quat[1])
    sim.contact[1, 0] = 0.0  # the labelled hand contact is missing
    r = RW.tracking_reward(sim, ref, labels, hand)
    torch.testing.assert_close(r["body"][1], torch.tensor(math.exp(-30 * 0.01)), rtol=1e-5, atol=0)
    torch.testing.assert_close(r["object"][1], torch.tensor(math.exp(-0.1 * (math.pi / 2) ** 2)), rtol=1e-5, atol=0)
    # hand error 1 (1 labelled hand body), other 0 (1 labelled), all 0.5
    torch.testing.assert_close(r["contact"][1], torch.tensor(math.exp(-5 * 1 - 3 * 0.5)), rtol=1e-5, atol=0)
    assert r["track"][0] == 1.0


def test_energy_hand_goal_getup_rewards():
    e = RW.energy_reward(torch.tensor([[10.0, -20.0]]), torch.tensor([[2.0, 1.0]]), weight=0.01)
    torch.testing.assert_close(e, torch.tensor([math.exp(-0.01 * 40)]))
    thumb = torch.tensor([[[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]])  # hand 1: thumb 5 cm left of the surface
    thumb[0, 0] = torch.tensor([0.05, 0.0, 0.0])
    wrap = -thumb[:, :, None, :].repeat(1, 1, 4, 1)  # fingers on the opposite side: e_h = 0
    same = thumb[:, :, None, :].repeat(1, 1, 4, 1)  # fingers on the thumb's side: e_h = 1
    active = torch.tensor([[True, False]])
    torch.testing.assert_close(RW.hand_reward(thumb, wrap, active), torch.tensor([1.0]))
    w = 5.0 * math.exp(-0.05 / 0.1)
    torch.testing.assert_close(RW.hand_reward(thumb, same, active), torch.tensor([math.exp(-w)]), rtol=1e-5, atol=0)
    torch.testing.assert_close(RW.hand_reward(thumb, same, ~active | True), torch.tensor([math.exp(-w) ** 2]),
                               rtol=1e-5, atol=0)
    assert RW.sparse_goal_reward(torch.tensor([0.1, 0.3]), 0.2, 5.0).tolist() == [5.0, 0.0]
    up = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    torch.testing.assert_close(RW.getup_reward(torch.tensor([0.8, 0.35]), up), torch.tensor([1.0, 0.25]))
    torch.testing.assert_close(RW.expert_reward(torch.tensor([0.5]), torch.tensor([0.5]), torch.tensor([1.0]),
                                                torch.tensor([True])), torch.tensor([0.25 - 30.0]))
    torch.testing.assert_close(RW.post_training_reward(torch.tensor([0.5]), torch.tensor([1.0]), torch.tensor([5.0]),
                                                       torch.tensor([False])), torch.tensor([5.5]))


def test_terminations():
    ref = simple_state(3, 4)
    sim = ref.clone()
    sim.body_pos[0, :, 2] -= 0.8  # root at 0.1 m: fall (and a 0.8 m body error)
    sim.obj_pos[1] += torch.tensor([0.6, 0.0, 0.0])
    labels = torch.zeros(3, 4)
    labels[2, 0] = 1.0
    hand = torch.tensor([True, False, False, False])
    sim.contact[2, 0] = 0.0
    counter = torch.zeros(3, dtype=torch.long)
    keyb = torch.ones(4, dtype=torch.bool)
    for i in range(11):
        out, counter = T.compute_terminations(sim, ref, labels, hand, keyb, counter)
        assert not out["hand_contact"][2] or i == 10
    assert counter.tolist() == [0, 0, 11] and out["hand_contact"][2]
    assert out["fall"].tolist() == [True, False, False] and out["body"].tolist() == [True, False, False]
    assert out["object"].tolist() == [False, True, False] and out["any"].all()


def test_impulses_and_dynamics_samplers():
    g = torch.Generator().manual_seed(4)
    imp = P.sample_impulses(20000, 0, P.ImpulseConfig(prob=0.05), g)
    assert abs(imp.mask.float().mean().item() - 0.05) < 0.006
    assert (imp.root_lin[~imp.mask] == 0).all() and imp.root_lin.abs().max() <= 0.5
    pushed = P.sample_impulses(4, torch.tensor([0, 119, 120, 240]), P.ImpulseConfig(interval=120, planar=True), g)
    assert pushed.mask.tolist() == [False, False, True, True] and (pushed.root_lin[:, 2] == 0).all()
    d = P.sample_dynamics(10000, P.G1_TABLE_D, g)
    assert d["friction"].min() >= 1.0 and d["friction"].max() <= 3.0 and d["base_com_offset"].shape == (10000, 3)
    assert abs(d["kp_scale"].mean().item() - 1.0) < 0.01


def test_fast_heading_path_equals_quaternion_reference():
    from interprior.sim.observations import heading_frame, to_heading_frame

    g = torch.Generator().manual_seed(5)
    s = HoiState.zeros((16,), 52)
    for f in ("body_pos", "body_lin_vel", "body_ang_vel", "obj_pos", "obj_lin_vel", "obj_ang_vel", "body_obj_vec"):
        getattr(s, f).copy_(torch.randn(getattr(s, f).shape, generator=g))
    s.body_quat.copy_(R.quat_normalize(torch.randn(16, 52, 4, generator=g)))
    s.obj_quat.copy_(R.quat_normalize(torch.randn(16, 4, generator=g)))
    obs = compute_observation(s)
    ref = to_heading_frame(s, *heading_frame(s.body_pos[:, 0], s.body_quat[:, 0]))
    for k in ("body_pos", "body_lin_vel", "body_ang_vel", "obj_pos", "obj_lin_vel", "obj_ang_vel", "body_obj_vec"):
        torch.testing.assert_close(obs[k], ref[k], atol=1e-5, rtol=0)
    torch.testing.assert_close(obs["body_rot"], R.tan_norm(ref["body_quat"]), atol=1e-5, rtol=0)
    torch.testing.assert_close(obs["obj_rot"], R.tan_norm(ref["obj_quat"]), atol=1e-5, rtol=0)


def test_goal_tokens_equal_flattened_encodings():
    g = torch.Generator().manual_seed(6)
    cur = HoiState.zeros((3,), 7)
    goal = HoiState.zeros((3, 5), 7)
    for s in (cur, goal):
        for f in ("body_pos", "body_lin_vel", "obj_pos", "body_obj_vec", "body_obj_dist", "contact"):
            getattr(s, f).copy_(torch.randn(getattr(s, f).shape, generator=g))
        s.body_quat.copy_(R.quat_normalize(torch.randn(s.body_quat.shape, generator=g)))
    masks = G.sample_masks(3, 5, 7, G.MaskConfig(0.5, 0.5, 0.5), g)
    off = G.goal_offsets(torch.tensor([3, 50, 128]))
    res = G.goal_residual(goal, cur)
    masked, full = G.goal_tokens(res, masks, off)
    torch.testing.assert_close(masked, G.flatten_goals(G.encode_residual(res, masks, off)))
    torch.testing.assert_close(full, G.flatten_goals(G.encode_residual(res, G.task_masks("full", masks), off)))


def test_missing_hand_contact_is_judged_per_hand():
    """Bodies: 0 L_Wrist, 1 L_Index3, 2 R_Wrist, 3 R_Index3, 4 Pelvis.  The reference has the left index finger and
    the right wrist in contact."""
    from interprior.sim.env import hand_groups

    names = ["L_Wrist", "L_Index3", "R_Wrist", "R_Index3", "Pelvis"]
    groups = hand_groups(names, {"L_Wrist", "L_Index3", "R_Wrist", "R_Index3"})
    assert groups.tolist() == [[True, True, False, False, False], [False, False, True, True, False]]
    labels = torch.tensor([[0, 1, 1, -1, 0]] * 4, dtype=torch.float32)
    sim = torch.tensor([[1, 0, 0, 1, 0],  # each hand touches with another body than the labelled one: fine
                        [1, 1, 0, 0, 0],  # right hand touches nothing: missing
                        [0, 0, 0, 0, 1],  # only the pelvis touches: missing
                        [0, 1, 1, 0, 0]], dtype=torch.float32)
    assert T.missing_hand_contact(sim, labels, groups).tolist() == [False, True, True, False]
    # a hand the reference does not have in contact never counts
    assert not T.missing_hand_contact(sim, torch.zeros_like(labels), groups).any()
    # a (B,) mask is one hand: any of its bodies touching is enough
    assert T.missing_hand_contact(sim, labels, groups.any(0)).tolist() == [False, False, True, False]
