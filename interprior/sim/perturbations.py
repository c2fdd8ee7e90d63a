"""Perturbations and dynamics randomisation (paper Sec. 3.2, supplementary E, Table D): pure samplers.

* Sparse impulses: each control step each env is pushed with probability ``prob`` (or every ``interval``
  steps, Table D's G1 push of 4 s); the push adds a random velocity to the pelvis and/or the object.
* Dynamics randomisation: object mass (density) scale, centre-of-mass offset, inertia scale and friction; the
  G1 ranges of Table D (friction U(1, 3), base CoM offset U(-0.05, 0.05) m, base mass offset U(-3, 3) kg,
  P / D gain scaling U(0.8, 1.2)).

Samplers return tensors with a leading env dim ``(N,)``; the backend applies them
(:meth:`interprior.sim.backend.Backend.apply_dynamics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class ImpulseConfig:
    prob: float = 0.01  # per control step and env (used when interval == 0)
    interval: int = 0  # if > 0: push every `interval` control steps instead (Table D: 4 s = 120 steps at 30 Hz)
    root_lin: float = 0.5  # m/s, max |dv| per axis for the pelvis (planar only if planar=True)
    root_ang: float = 0.0  # rad/s
    obj_lin: float = 0.5  # m/s
    obj_ang: float = 1.0  # rad/s
    planar: bool = False  # push only in x, y (Table D: v_xy)


@dataclass
class Impulse:
    """Which envs are pushed (N,) bool and the velocity added (N, 3): root_lin m/s, root_ang, obj_lin, obj_ang rad/s."""

    mask: torch.Tensor
    root_lin: torch.Tensor
    root_ang: torch.Tensor
    obj_lin: torch.Tensor
    obj_ang: torch.Tensor


def sample_impulses(n: int, step: torch.Tensor | int, cfg: ImpulseConfig = ImpulseConfig(), generator=None,
                    device=None) -> Impulse:
    """Sparse random velocity impulses for n envs at control step(s) ``step`` (int or (N,) int).

    Velocities are uniform in [-max, max] per axis (z zeroed when ``planar``) and zero where not pushed.
    """
    if cfg.interval > 0:
        step = torch.as_tensor(step, device=device).expand(n)
        mask = (step > 0) & (step % cfg.interval == 0)
    else:
        mask = torch.rand(n, generator=generator, device=device) < cfg.prob

    def vel(scale: float) -> torch.Tensor:
        v = (torch.rand(n, 3, generator=generator, device=device) * 2.0 - 1.0) * scale
        if cfg.planar:
            v[:, 2] = 0.0
        return v * mask[:, None]

    return Impulse(mask, vel(cfg.root_lin), vel(cfg.root_ang), vel(cfg.obj_lin), vel(cfg.obj_ang))


@dataclass(frozen=True)
class DynamicsRandomization:
    """Uniform ranges (lo, hi); None disables a term.  Defaults: object terms for the humanoid (Sec. E)."""

    obj_mass_scale: tuple[float, float] | None = (0.5, 1.5)  # x mass from density 200 kg/m^3
    obj_com_offset: tuple[float, float] | None = (-0.02, 0.02)  # m, per axis, object frame
    obj_inertia_scale: tuple[float, float] | None = (0.8, 1.2)
    friction: tuple[float, float] | None = (0.6, 1.2)  # sliding friction of object and floor geoms
    base_mass_offset: tuple[float, float] | None = None  # kg, added to the root body
    base_com_offset: tuple[float, float] | None = None  # m, per axis
    kp_scale: tuple[float, float] | None = None
    kd_scale: tuple[float, float] | None = None


#: Table D of the paper (G1 sim-to-sim), object terms kept from the default.
G1_TABLE_D = DynamicsRandomization(friction=(1.0, 3.0), base_com_offset=(-0.05, 0.05), base_mass_offset=(-3.0, 3.0),
                                   kp_scale=(0.8, 1.2), kd_scale=(0.8, 1.2))


def sample_dynamics(n: int, cfg: DynamicsRandomization = DynamicsRandomization(), generator=None,
                    device=None) -> dict[str, torch.Tensor]:
    """Draw one set of dynamics parameters per env: dict of (N,) scalars or (N, 3) offsets, only enabled terms."""
    out: dict[str, torch.Tensor] = {}
    vector = {"obj_com_offset", "base_com_offset"}
    for name in ("obj_mass_scale", "obj_com_offset", "obj_inertia_scale", "friction", "base_mass_offset",
                 "base_com_offset", "kp_scale", "kd_scale"):
        rng = getattr(cfg, name)
        if rng is None:
            continue
        shape = (n, 3) if name in vector else (n,)
        lo, hi = rng
        out[name] = lo + (hi - lo) * torch.rand(shape, generator=generator, device=device)
    return out
