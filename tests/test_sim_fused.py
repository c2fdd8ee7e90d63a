"""The fused numba kernels (interprior.sim._fused_numba) equal the torch reference kernels.

Random world-frame states for humanoid-sized (52 bodies) and G1-sized (39 bodies) inputs, every task mask,
the log-map edge cases (identity and sign-flipped relative rotations), non-contiguous inputs, the fallbacks
(no numba, float64, autograd) and the env's fused step kernel against its torch path.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import torch

from interprior.geometry import rotations as R
from interprior.sim import goals as G
from interprior.sim import observations as O
from interprior.sim.env import observation_and_goals
from interprior.sim.state import HoiState

pytest.importorskip("numba")

ATOL = 1e-5


def random_state(lead: tuple[int, ...], b: int, g: torch.Generator, scale: float = 2.0) -> HoiState:
    s = HoiState.zeros(lead, b)
    for f in ("body_pos", "body_lin_vel", "body_ang_vel", "obj_pos", "obj_lin_vel", "obj_ang_vel", "body_obj_vec",
              "body_obj_dist"):
        getattr(s, f).copy_(scale * torch.randn(getattr(s, f).shape, generator=g))
    s.body_quat.copy_(R.quat_normalize(torch.randn(*lead, b, 4, generator=g)))
    s.obj_quat.copy_(R.quat_normalize(torch.randn(*lead, 4, generator=g)))
    s.contact.copy_((torch.rand(*lead, b, generator=g) < 0.3).float())
    return s


def case(b: int, n: int = 37, frames: int = 100, seed: int = 0):
    """Current states (n,), a library (frames,), goal indices (n, 5), sampled masks and offsets.

    Library frames 0..n-1 are the current states themselves (goal 0 = identity relative rotation: the log map's
    small-angle branch), frames n..2n-1 the same with every quaternion negated (q and -q: standardisation)."""
    g = torch.Generator().manual_seed(seed)
    cur = random_state((n,), b, g)
    lib = random_state((frames,), b, g)
    for f in ("body_pos", "body_quat", "body_lin_vel", "body_ang_vel", "obj_pos", "obj_quat", "obj_lin_vel",
              "obj_ang_vel", "body_obj_vec", "body_obj_dist", "contact"):
        getattr(lib, f)[:n] = getattr(cur, f)
        getattr(lib, f)[n:2 * n] = getattr(cur, f)
    lib.body_quat[n:2 * n] *= -1
    lib.obj_quat[n:2 * n] *= -1
    idx = torch.randint(0, frames, (n, 5), generator=g)
    idx[:, 0] = torch.arange(n)
    idx[:, 1] = torch.arange(n, 2 * n)
    L = G.sample_long_horizon(n, generator=g)
    masks = G.sample_masks(n, 5, b, G.MaskConfig(0.5, 0.5, 0.5), generator=g)
    return cur, lib, idx, masks, G.goal_offsets(L)


def test_fused_kernels_are_available():
    assert O.fused_kernels() is not None  # numba is installed here: the fused path is what the env runs


@pytest.mark.parametrize("b", [52, 39])
def test_fused_observation_equals_torch(b):
    cur, *_ = case(b)
    ref = O.flatten_observation(O.compute_observation(cur))
    out = O.observation_vector(cur)
    assert out.shape == (37, 20 * b + 15) == ref.shape and out.dtype == torch.float32
    torch.testing.assert_close(out, ref, atol=ATOL, rtol=0)
    # a root pointing straight up has no heading: atan2(0, 0) = 0 on both paths
    cur.body_quat[0, 0] = torch.tensor([0.7071068, 0.0, 0.7071068, 0.0])
    torch.testing.assert_close(O.observation_vector(cur), O.flatten_observation(O.compute_observation(cur)),
                               atol=ATOL, rtol=0)


@pytest.mark.parametrize("b", [52, 39])
@pytest.mark.parametrize("task", G.TASKS)
def test_fused_goal_tokens_equal_torch(b, task):
    cur, lib, idx, base, off = case(b, seed=G.TASKS.index(task))
    masks = G.task_masks(task, base, lib.contact[idx[:, -1]] > 0.5)
    goal, full, res = G.library_goal_tokens(cur, lib, idx, masks, off)
    ref_res = G.goal_residual(lib.index(idx), cur)
    ref_goal, ref_full = G.goal_tokens(ref_res, masks, off)
    assert goal.shape == full.shape == (37, 5, 19 * b + 14)
    torch.testing.assert_close(goal, ref_goal, atol=ATOL, rtol=0)
    torch.testing.assert_close(full, ref_full, atol=ATOL, rtol=0)
    torch.testing.assert_close(goal, G.flatten_goals(G.encode_residual(ref_res, masks, off)), atol=ATOL, rtol=0)
    for k in ("human", "object", "interaction"):
        torch.testing.assert_close(res[k], ref_res[k], atol=ATOL, rtol=0)
    # the hand-checkable parts: goal 0 is the current state itself (zero residual), goal 1 the same with q -> -q
    assert res["human"][:, :2].abs().max() < 1e-6 and res["object"][:, :2].abs().max() < 1e-6
    # hidden entries are exactly zero, revealed ones equal the full token
    mh = masks.human[..., None].expand(-1, -1, -1, 12)
    hum = goal[..., : 12 * b].unflatten(-1, (b, 12))
    assert torch.all(hum[~mh] == 0) and torch.equal(hum[mh], full[..., : 12 * b].unflatten(-1, (b, 12))[mh])
    assert (goal is full) == (task == "full")  # all revealed: the masked tokens are the full ones, written once


@pytest.mark.parametrize("b", [1, 5, 16, 17])
def test_fused_goal_tokens_body_blocks(b):
    """The goal kernel's log maps run in blocks of 16 bodies: fewer than one block, exactly one, one more."""
    cur, lib, idx, masks, off = case(b, n=11, frames=30)
    goal, full, _ = G.library_goal_tokens(cur, lib, idx, masks, off)
    ref_goal, ref_full = G.goal_tokens(G.goal_residual(lib.index(idx), cur), masks, off)
    torch.testing.assert_close(full, ref_full, atol=ATOL, rtol=0)
    torch.testing.assert_close(goal, ref_goal, atol=ATOL, rtol=0)


def test_fused_goal_tokens_propagate_nan_and_inf_as_torch():
    """A NaN / inf state makes torch's hidden entries NaN (0 * NaN): the fused masked row is multiplied out then,
    and the other (finite) rows are unaffected."""
    b = 39
    cur, lib, idx, masks, off = case(b, n=6, frames=20)
    cur.body_pos[2, 7, 0] = float("nan")
    cur.body_lin_vel[3, 0, 2] = float("inf")
    idx[idx == 19] = 18
    idx[4, 3] = 19  # a frame only env 4 reads
    lib.body_obj_vec[19, 5, 1] = float("-inf")
    goal, full, _ = G.library_goal_tokens(cur, lib, idx, masks, off)
    ref_goal, ref_full = G.goal_tokens(G.goal_residual(lib.index(idx), cur), masks, off)
    assert torch.isnan(ref_goal[2]).any() and not torch.isfinite(ref_goal[4, 3]).all()  # the case tests what it says
    torch.testing.assert_close(full, ref_full, atol=ATOL, rtol=0, equal_nan=True)
    torch.testing.assert_close(goal, ref_goal, atol=ATOL, rtol=0, equal_nan=True)
    assert torch.isfinite(goal[[0, 1, 5]]).all()


@pytest.mark.parametrize("b", [52, 39])
def test_fused_log_map_near_pi_and_small_angles(b):
    """Relative rotations of angle ~0 (1e-8 .. 1e-3 rad) and ~pi, where the log map's branches switch."""
    cur, lib, idx, masks, off = case(b, n=8, frames=16)
    angles = torch.tensor([1e-8, 1e-6, 1e-4, 1e-3, np.pi - 1e-3, np.pi - 1e-5, np.pi, 1.0])
    axis = torch.randn(8, b, 3, generator=torch.Generator().manual_seed(1))
    axis = axis / axis.norm(dim=-1, keepdim=True)
    dq = R.axis_angle_to_quat(axis * angles[:, None, None])
    lib.body_quat[:8] = R.quat_mul(dq, cur.body_quat)
    idx[:, 0] = torch.arange(8)
    goal, full, res = G.library_goal_tokens(cur, lib, idx, masks, off)
    ref = G.goal_residual(lib.index(idx), cur)
    torch.testing.assert_close(res["human"], ref["human"], atol=ATOL, rtol=0)
    # the drot block of goal 0 has the angles we put in (pi may come out as the antipodal axis: same norm)
    norm = res["human"][:, 0, :, 3:6].norm(dim=-1)
    torch.testing.assert_close(norm, angles[:, None].expand(8, b), atol=2e-5, rtol=1e-3)


def test_non_contiguous_inputs():
    """read_state hands the kernels slices of a gathered (N, B + 1, .) array: strided views must work."""
    cur, lib, idx, masks, off = case(52, n=9)
    wide = random_state((9,), 53, torch.Generator().manual_seed(3))
    sliced = HoiState(**{f: getattr(cur, f) for f in cur.__dataclass_fields__})
    sliced.body_pos = wide.body_pos[:, :52]
    sliced.body_quat = wide.body_quat[:, 1:]
    sliced.obj_pos = wide.body_pos[:, 52]
    assert not sliced.body_pos.is_contiguous() and not sliced.obj_pos.is_contiguous()
    torch.testing.assert_close(O.observation_vector(sliced), O.flatten_observation(O.compute_observation(sliced)),
                               atol=ATOL, rtol=0)
    goal, full, _ = G.library_goal_tokens(sliced, lib, idx, masks, off)
    ref_goal, ref_full = G.goal_tokens(G.goal_residual(lib.index(idx), sliced), masks, off)
    torch.testing.assert_close(full, ref_full, atol=ATOL, rtol=0)
    torch.testing.assert_close(goal, ref_goal, atol=ATOL, rtol=0)


def test_fallbacks_without_numba_float64_and_autograd(monkeypatch):
    cur, lib, idx, masks, off = case(39, n=5, frames=20)
    fused_obs = O.observation_vector(cur)
    fused_goal = G.library_goal_tokens(cur, lib, idx, masks, off)[0]
    monkeypatch.setattr(O, "_FUSED", False)  # as if numba were not installed
    assert O.fused_kernels() is None
    torch.testing.assert_close(O.observation_vector(cur), fused_obs, atol=ATOL, rtol=0)
    torch.testing.assert_close(G.library_goal_tokens(cur, lib, idx, masks, off)[0], fused_goal, atol=ATOL, rtol=0)
    monkeypatch.undo()
    # float64 and tensors that need grad take the torch path (and keep their dtype / graph)
    c64, l64 = cur.to(torch.float64), lib.to(torch.float64)
    assert O.observation_vector(c64).dtype == torch.float64
    assert G.library_goal_tokens(c64, l64, idx, masks, off)[0].dtype == torch.float64
    # tensors on another device (here "meta", standing in for a GPU) take the torch path on that device
    meta = observation_and_goals(cur.to("meta"), lib.to("meta"), masks.human.to("meta"), masks.interaction.to("meta"),
                                 masks.object.to("meta"), off.to("meta"), "contact", goal_index=idx.to("meta"),
                                 fused=True)[0]
    assert meta["goal"].device.type == "meta" and meta["goal"].shape == (5, 5, 19 * 39 + 14)
    cur.body_pos.requires_grad_(True)
    out = O.observation_vector(cur)
    assert out.requires_grad
    out.sum().backward()
    assert cur.body_pos.grad is not None


def test_bad_index_and_shapes_raise_instead_of_reading_out_of_bounds():
    cur, lib, idx, masks, off = case(39, n=4, frames=12)
    bad = idx.clone()
    bad[2, 3] = 12
    with pytest.raises(IndexError):
        G.library_goal_tokens(cur, lib, bad, masks, off)
    with pytest.raises(ValueError, match="library"):  # a library of another embodiment
        G.library_goal_tokens(cur, random_state((12,), 52, torch.Generator().manual_seed(0)), idx, masks, off)
    with pytest.raises(ValueError, match="masks"):
        G.library_goal_tokens(cur, lib, idx, masks.map(lambda m: m[:, :, :1] if m.ndim == 3 else m), off)
    broken = cur.clone()
    broken.contact = broken.contact[:, :5]
    with pytest.raises(ValueError, match="field shapes"):
        O.observation_vector(broken)


@pytest.mark.parametrize("task", G.TASKS)
def test_env_step_kernel_fused_equals_torch(task):
    """``observation_and_goals`` (the env's kernel): fused with library indices == torch on gathered goals."""
    cur, lib, idx, base, off = case(52, seed=5)
    args = (base.human, base.interaction, base.object, off, task)
    fused, (res_f, masks_f) = observation_and_goals(cur, lib, *args, goal_index=idx, fused=True)
    torch_, (res_t, masks_t) = observation_and_goals(cur, lib.index(idx), *args, fused=False)
    for k in ("obs", "goal", "goal_full"):
        torch.testing.assert_close(fused[k], torch_[k], atol=ATOL, rtol=0)
    for k in res_t:
        torch.testing.assert_close(res_f[k], res_t[k], atol=ATOL, rtol=0)
    assert all(torch.equal(getattr(masks_f, f), getattr(masks_t, f)) for f in ("human", "interaction", "object"))
    # the post-training reward's masked goal distance from the residual views
    d_f = G.masked_goal_distance(G.encode_residual(res_f, masks_f, off))
    d_t = G.masked_goal_distance(G.encode_residual(res_t, masks_t, off))
    torch.testing.assert_close(d_f, d_t, atol=1e-3, rtol=1e-5)


@pytest.mark.parametrize("goal_dtype", ["float32", "bfloat16"])
def test_env_observations_fused_equal_torch(goal_dtype):
    """A G1 + box env over a few steps (resets included): its fused observations equal its torch path's (bfloat16
    tokens: the torch path's float32 tokens rounded, equal within one bfloat16 rounding)."""
    from interprior.sim.control import action_map_for
    from interprior.sim.env import EnvConfig, HoiVecEnv
    from interprior.sim.reset import MotionLibrary
    from interprior.sim.scene import BoxObject, build_embodiment_scene
    from tests.test_sim_env import g1_reference

    scene = build_embodiment_scene("g1_39", BoxObject((0.2, 0.2, 0.2)))
    lib = MotionLibrary.from_sequences([g1_reference(scene, 12)], scene, "hinge")
    env = HoiVecEnv(scene, lib, EnvConfig(num_envs=6, nthread=1, task="contact", seed=2, goal_dtype=goal_dtype),
                    action_map_for(scene, "joint", offset=lib.qpos[0, scene.actuator_qpos_adr]))
    env.reset()
    dtype = G.token_dtype(goal_dtype)
    torch_kernel = functools.partial(observation_and_goals, fused=False, goal_dtype=dtype)
    rtol = 0 if dtype == torch.float32 else 2.0**-8
    for _ in range(14):  # the 12-frame clip ends: every env is reset on the way
        obs_f = env._observe(env._state)
        fused_kernel, env._kernel = env._kernel, torch_kernel
        obs_t = env._observe(env._state)
        env._kernel = fused_kernel
        assert obs_f["goal"].dtype == obs_t["goal"].dtype == dtype
        for k in ("obs", "goal", "goal_full"):
            torch.testing.assert_close(obs_f[k].float(), obs_t[k].float(), atol=ATOL, rtol=rtol)
        env.step(torch.zeros(6, 29))


def test_c_order_specialisations_equal_any_layout():
    """The kernels carry a C-order specialisation beside the any-layout one: C-contiguous inputs (the library and
    the fused state read) dispatch there and give the same bits as the any-layout code."""
    from interprior.sim import _fused_numba as K

    cur, lib, idx, masks, off = case(52, n=9)
    cur_a, lib_a = O.state_arrays(cur), O.state_arrays(lib)
    assert all(a.flags.c_contiguous for a in cur_a + lib_a)
    f = 19 * 52 + 14
    outs = {}
    for kind in ("A", "C"):
        sig = next(s for s in K.goal_kernel.overloads if s[0].layout == kind)
        fn = K.goal_kernel.overloads[sig].entry_point
        for half in (False, True):
            g32, f32 = np.zeros((9, 5, f), np.float32), np.zeros((9, 5, f), np.float32)
            g16, f16 = np.zeros((9, 5, f), np.uint16), np.zeros((9, 5, f), np.uint16)
            fn(*cur_a, *lib_a, idx.numpy(), masks.human.numpy(), masks.interaction.numpy(), masks.object.numpy(),
               off.numpy(), g32, f32, g16, f16, True, half)
            outs[kind, half] = (g32, f32, g16, f16)
    for half in (False, True):
        assert all(np.array_equal(a, c) for a, c in zip(outs["A", half], outs["C", half], strict=True))
    goal, full, _ = G.library_goal_tokens(cur, lib, idx, masks, off)  # dispatched (C) = the A code's bits
    assert np.array_equal(full.numpy(), outs["A", False][1]) and np.array_equal(goal.numpy(), outs["A", False][0])
