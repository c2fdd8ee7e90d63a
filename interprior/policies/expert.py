"""The InterMimic+ expert's networks (paper Sec. 3.2, supplementary E): plain ``nn.Module``s, no env knowledge.

* :class:`ExpertActor`: observation + full future reference ``(N, D)`` -> mean action ``(N, A)`` (PD targets as
  exponential maps for the SMPL-X humanoid, joint offsets for the G1; see ``interprior.sim.control``).
* :class:`ExpertCritic`: the same input ``(N, D)`` -> value ``(N, 1)`` (the critic sees the full observation and
  reference, as in the paper).

Both are MLPs with hidden layers (1024, 1024, 512) and ReLU (supplementary E), parameterised separately, each with
its own running observation normaliser (rsl_rl's ``EmpiricalNormalization``: per-feature mean / std, updated by the
trainer from rollout batches, frozen at inference).  The exploration noise is the trainer's business (a fixed
``std = exp(-2.9)`` as in InterMimic, ``interprior.train.ppo``), so a distilled student only needs :meth:`forward`.
"""

from __future__ import annotations

import torch
from rsl_rl.modules import EmpiricalNormalization
from torch import nn

HIDDEN = (1024, 1024, 512)


def mlp(in_dim: int, out_dim: int, hidden=HIDDEN, activation: str = "relu") -> nn.Sequential:
    """``in_dim -> hidden... -> out_dim`` MLP with ``activation`` between layers and a linear output."""
    act = {"relu": nn.ReLU, "elu": nn.ELU, "tanh": nn.Tanh, "silu": nn.SiLU}[activation]
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), act()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class _NormalizedMLP(nn.Module):
    def __init__(self, in_dim: int, out_dim: int, hidden, activation: str, normalize: bool):
        super().__init__()
        self.in_dim, self.out_dim = int(in_dim), int(out_dim)
        self.hidden = tuple(int(h) for h in hidden)
        self.normalizer = EmpiricalNormalization(self.in_dim) if normalize else nn.Identity()
        self.net = mlp(self.in_dim, self.out_dim, self.hidden, activation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.in_dim:
            raise ValueError(f"{type(self).__name__} expects inputs of width {self.in_dim}, got {tuple(x.shape)}")
        return self.net(self.normalizer(x))

    @torch.no_grad()
    def update_normalization(self, x: torch.Tensor) -> None:
        """Fold a batch ``(M, in_dim)`` into the running mean / std (no-op without normalisation)."""
        if isinstance(self.normalizer, EmpiricalNormalization):
            self.normalizer.update(x.reshape(-1, self.in_dim).float())


class ExpertActor(_NormalizedMLP):
    """Mean action of the expert: ``(N, obs_dim)`` -> ``(N, action_dim)``; the last layer starts small (x0.01)
    so an untrained policy commands near-zero actions."""

    def __init__(self, obs_dim: int, action_dim: int, hidden=HIDDEN, activation: str = "relu", normalize: bool = True):
        super().__init__(obs_dim, action_dim, hidden, activation, normalize)
        with torch.no_grad():
            self.net[-1].weight.mul_(0.01)
            self.net[-1].bias.zero_()


class ExpertCritic(_NormalizedMLP):
    """State value of the expert: ``(N, obs_dim)`` -> ``(N, 1)``."""

    def __init__(self, obs_dim: int, hidden=HIDDEN, activation: str = "relu", normalize: bool = True):
        super().__init__(obs_dim, 1, hidden, activation, normalize)
