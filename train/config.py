"""Stage I (InterMimic+ expert) configuration: dataclasses with the paper's Table B defaults.

``ExpertConfig`` = run settings + :class:`PPOConfig` (Table B) + :class:`NetworkConfig` (supplementary E) +
the simulation env settings (``interprior.sim.env.EnvConfig``).  :meth:`ExpertConfig.resolve` fills what depends on
the number of environments actually run and returns the **resolved** config that is saved beside every checkpoint
(``config.json``):

* Table B's minibatch of 16,384 samples assumes thousands of environments (InterMimic: 4,096 x horizon 32 =
  131,072 samples = 8 minibatches, i.e. 8 gradient steps per epoch).  With fewer environments the rollout batch
  ``num_envs * horizon`` shrinks; the run keeps those 8 gradient steps per epoch (``min_minibatches``) as long as
  a minibatch keeps ``min_minibatch_size`` = 256 samples, so the number of minibatches is
  ``max(ceil(batch / 16384), min(8, batch // 256), 1)`` and the minibatch ``batch // that``.  (Shrinking to one
  minibatch instead left a 64-env run with 2 gradient steps per iteration.)
  Every other Table B value (gamma, lambda, lr, loss weights, horizon, episode length) is kept.

Overrides come from a JSON file (``--config FILE``, nested dicts mirroring the dataclasses) or
:func:`apply_overrides` in code; unknown keys are an error naming the key.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

from interprior.errors import InputError
from interprior.sim.object_variants import ShapeRandomization


@dataclass
class PPOConfig:
    """PPO with GAE (paper Table B; the other values are InterMimic's ``rlg/omomo.yaml``, field-notes §1.2)."""

    gamma: float = 0.99
    lam: float = 0.95
    learning_rate: float = 2e-5  # constant (no KL-adaptive schedule)
    minibatch_size: int = 16384  # samples; scaled down with fewer envs (module doc)
    horizon: int = 32  # env steps per env per iteration
    num_learning_epochs: int = 6
    clip_param: float = 0.2
    actor_loss_coef: float = 1.0  # Table B "action loss weight"
    value_loss_coef: float = 5.0  # Table B "critic loss weight"
    bounds_loss_coef: float = 10.0  # Table B "action bounds loss weight"
    soft_bound: float = 1.1  # |mean action| beyond this is penalised quadratically (rl_games bound loss)
    entropy_coef: float = 0.0  # fixed std: entropy has no gradient
    init_std: float = math.exp(-2.9)  # fixed action std (InterMimic sigma = exp(-2.9) = 0.055)
    learn_std: bool = False
    max_grad_norm: float = 1.0
    use_clipped_value_loss: bool = True
    bf16: bool = True  # bf16 autocast for rollout inference and updates (AMX CPUs, measurements.md §5)
    min_minibatches: int = 8  # gradient steps per epoch kept with fewer envs (Table B: 131,072 / 16,384)
    min_minibatch_size: int = 256  # samples; below this fewer minibatches are used
    num_mini_batches: int = 0  # resolved (module doc)


@dataclass
class NetworkConfig:
    actor_hidden: tuple[int, ...] = (1024, 1024, 512)
    critic_hidden: tuple[int, ...] = (1024, 1024, 512)
    activation: str = "relu"
    normalize_obs: bool = True


@dataclass
class ExpertConfig:
    """One Stage I run.  Paths are strings so the config round-trips through JSON."""

    corpus: str = ""
    embodiment: str = "smplx_humanoid"  # smplx_humanoid | g1 (39-body G1) | g1_39
    out: str = "runs/expert"
    sequences: list[str] | None = None  # default: every sequence of the corpus that uses the run's object
    num_envs: int = 512
    max_iterations: int = 1000
    max_minutes: float = 0.0  # > 0: stop (and checkpoint) after this much wall time
    save_interval: int = 50  # iterations between checkpoints (the last iteration is always saved)
    keep_checkpoints: int = 3
    seed: int = 0
    torch_threads: int = 1  # torch beside busy simulator threads: 1 (measurements.md §6)
    sim_threads: int = 0  # simulator threads (0 = all CPUs)
    action_scale: float | None = None  # None: 1.5 rad per unit exp-map (humanoid), x 1 of 0.25 effort/kp (G1)
    action_mode: str = "absolute"  # absolute PD targets (paper) | residual: q_ref(t+1) + residual_scale * a
    residual_scale: float = 0.5  # rad per unit action in residual mode (G1: x 0.25 effort/kp)
    skeleton: str = "reference"  # SMPL-X humanoid rest skeleton: reference (fitted to the run's body poses) | mean_shape
    g1_table_c: bool = True  # G1: multiply the Table C regularisers into the reward (interprior.train.g1_terms)
    # object-shape augmentation (paper Sec. 3.2): the original + 4 scaled variants, one per env (interprior.sim.
    # object_variants); evaluation always runs the original shape
    shapes: ShapeRandomization = field(default_factory=lambda: ShapeRandomization(count=4))
    ppo: PPOConfig = field(default_factory=PPOConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    env: dict = field(default_factory=dict)  # overrides of interprior.sim.env.EnvConfig (nested dicts)

    def resolve(self, num_envs: int | None = None, world_size: int = 1) -> ExpertConfig:
        """A copy with ``num_envs`` and the minibatch split resolved (see module doc)."""
        cfg = dataclasses.replace(self, ppo=dataclasses.replace(self.ppo), network=dataclasses.replace(self.network),
                                  shapes=dataclasses.replace(self.shapes))
        if num_envs is not None:
            cfg.num_envs = int(num_envs)
        if cfg.num_envs < 1 or cfg.ppo.horizon < 1:
            raise InputError("config", "num_envs/ppo.horizon", "must be >= 1")
        batch = cfg.num_envs * cfg.ppo.horizon
        mb = max(1, min(int(self.ppo.minibatch_size), batch))
        keep = min(int(self.ppo.min_minibatches), batch // max(1, int(self.ppo.min_minibatch_size)))
        cfg.ppo.num_mini_batches = max(1, math.ceil(batch / mb), keep)
        cfg.ppo.minibatch_size = batch // cfg.ppo.num_mini_batches
        return cfg

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def save(self, path: str | Path) -> Path:
        from interprior.atomic import atomic_write_text

        atomic_write_text(path, json.dumps(self.to_dict(), indent=1, sort_keys=True))
        return Path(path)

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> ExpertConfig:
        return apply_overrides(cls(), d, source)

    @classmethod
    def load(cls, path: str | Path) -> ExpertConfig:
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(path, None, f"cannot read a JSON config: {exc}") from exc
        return cls.from_dict(d, str(path))


def _coerce(hint, value):
    origin = typing.get_origin(hint)
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    return value


def apply_overrides(obj, overrides: dict, source: str = "config", prefix: str = ""):
    """``dataclasses.replace`` recursively: nested dicts update nested dataclasses; lists become tuples where the
    field is a tuple.  ``env`` (a free dict) is merged key by key.  Unknown keys raise :class:`InputError`."""
    if not isinstance(overrides, dict):
        raise InputError(source, prefix or "<root>", f"expected a mapping, got {type(overrides).__name__}")
    hints = typing.get_type_hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj)}
    changes = {}
    for key, value in overrides.items():
        if key not in names:
            raise InputError(source, f"{prefix}{key}", f"unknown setting (known: {sorted(names)})")
        cur = getattr(obj, key)
        if dataclasses.is_dataclass(cur) and isinstance(value, dict):
            changes[key] = apply_overrides(cur, value, source, f"{prefix}{key}.")
        elif cur is None and isinstance(value, dict):
            kinds = [a for a in typing.get_args(hints.get(key)) if dataclasses.is_dataclass(a)]
            if not kinds:
                raise InputError(source, f"{prefix}{key}", "expected a plain value, got a mapping")
            changes[key] = apply_overrides(kinds[0](), value, source, f"{prefix}{key}.")
        elif isinstance(cur, dict) and isinstance(value, dict):
            changes[key] = _merge_dicts(cur, value)
        else:
            changes[key] = _coerce(hints.get(key), value)
    return dataclasses.replace(obj, **changes)


def _merge_dicts(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge_dicts(out[k], v) if isinstance(out.get(k), dict) and isinstance(v, dict) else v
    return out


def build_env_config(cfg: ExpertConfig, embodiment: str):
    """The ``interprior.sim.env.EnvConfig`` of an expert run: full reference (task "full"), expert reward,
    Table B episode length, RSI noise, sparse impulses and dynamics randomisation (Table D for the G1), then the
    ``cfg.env`` overrides."""
    from interprior.sim.env import EnvConfig
    from interprior.sim.perturbations import G1_TABLE_D, DynamicsRandomization, ImpulseConfig

    dyn = G1_TABLE_D if embodiment.startswith("g1") else DynamicsRandomization()
    base = EnvConfig(num_envs=cfg.num_envs, task="full", reward="expert", max_episode_steps=300,
                     impulses=ImpulseConfig(), dynamics=dyn, nthread=cfg.sim_threads, seed=cfg.seed)
    return apply_overrides(base, cfg.env, "config", "env.")
