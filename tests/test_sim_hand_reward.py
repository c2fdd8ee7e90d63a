"""The hand reward read from the reference library by frame (``rewards.library_hand_reward``): its fused numba
kernel equals the torch path and the gathered formulation the env used before, and hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from interprior.sim import rewards as RW

pytest.importorskip("numba")


def random_case(n=33, b=52, frames=40, k=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    vec = 0.2 * torch.randn(n, b, 3, generator=g)
    vec[:3, 7] = 0.0  # a tip on the surface: the 1e-6 clamp
    labels = torch.where(torch.rand(frames, b, generator=g) < 0.03, 1.0, -1.0)
    labels[::3, 30:] = 0.0  # unknown labels
    tips = torch.tensor([[10, 11, 12, 13, 14], [30, 31, 32, 33, 34]])
    idx = torch.randint(0, frames, (n, 5), generator=g)
    return vec, tips, idx[:, :k], labels


def gathered(vec, tips, frames, labels):
    """The env's former path: labels gathered at the goal frames (N, K, B), then per hand over its tips."""
    lab = labels[frames]
    hand_lab = torch.stack([lab[:, :, t].amax(dim=(-1, -2)) for t in tips.tolist()], dim=-1)
    v = vec[:, tips]
    return RW.hand_reward(v[:, :, 0], v[:, :, 1:], hand_lab > 0)


@pytest.mark.parametrize("seed", [0, 1])
def test_library_hand_reward_fused_equals_torch(seed):
    vec, tips, frames, labels = random_case(seed=seed)
    wide = torch.zeros(vec.shape[0], vec.shape[1] + 1, 3)
    wide[:, 1:] = vec
    strided = wide[:, 1:]  # the state's fields are views of (N, B + 1, .) arrays
    fused = RW.library_hand_reward(strided, tips, frames, labels)
    ref = RW.library_hand_reward(vec, tips, frames, labels, fused=False)
    torch.testing.assert_close(fused, ref, atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(fused, gathered(vec, tips, frames, labels), atol=1e-6, rtol=1e-6)
    assert (fused < 1).any() and (fused == 1).any()  # active and inactive hands both occur


def test_library_hand_reward_hand_computed():
    """One hand, thumb 0.1 m from the surface: fingers opposite it (a wrap) -> 1; fingers on its side ->
    exp(-5 exp(-1)); the same without a reference contact -> 1."""
    vec = torch.zeros(3, 6, 3)
    vec[:, 0] = torch.tensor([0.1, 0.0, 0.0])
    vec[0, 1:5] = torch.tensor([-0.1, 0.0, 0.0])
    vec[1:, 1:5] = torch.tensor([0.2, 0.0, 0.0])
    tips = torch.tensor([[0, 1, 2, 3, 4]])
    labels = torch.tensor([[1.0, 0, 0, 0, 0, 0], [-1.0, -1, -1, -1, -1, 1]])  # frame 1: only body 5 (no tip)
    frames = torch.tensor([[0, 1], [1, 0], [1, 1]])
    for fused in (True, False):
        out = RW.library_hand_reward(vec, tips, frames, labels, fused=fused)
        torch.testing.assert_close(out, torch.tensor([1.0, math.exp(-5 * math.exp(-1)), 1.0]), atol=1e-6, rtol=0)
    with pytest.raises(IndexError):
        RW.library_hand_reward(vec, tips, frames + 1, labels)
