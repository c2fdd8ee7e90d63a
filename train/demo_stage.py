"""``interprior demo`` stage: about a minute of Stage I expert training on the demo reference, with its curve."""

from __future__ import annotations

#: A quick-look run: small networks and few envs so a minute on 2 cores gives a dozen PPO iterations.
DEMO_OVERRIDES = {"num_envs": 32, "max_iterations": 400, "max_minutes": 1.0, "save_interval": 10,
                  "network": {"actor_hidden": [256, 256], "critic_hidden": [256, 256]},
                  "ppo": {"horizon": 16, "learning_rate": 1e-4, "num_learning_epochs": 3}}


def stage_expert(ctx) -> str:
    """Train the InterMimic+ expert for about a minute on the demo reference; learning-curve PNG."""
    from interprior.train.config import ExpertConfig, apply_overrides
    from interprior.train.expert import ExpertTrainer

    out = ctx.out / "expert"
    cfg = apply_overrides(ExpertConfig(), {**DEMO_OVERRIDES, "corpus": str(ctx.artifacts["reference"]), "out": str(out)})
    summary = ExpertTrainer(cfg, console=ctx.console).train()
    png = out / "learning_curves.png"
    ctx.artifacts["expert_run"] = out
    ctx.artifacts["expert_curves"] = png
    first, last = summary["first"], summary["last"]
    ctx.results["expert"] = {k: summary[k] for k in ("iterations", "env_steps")}
    return (f"{summary['iterations']} PPO iterations, {summary['env_steps']:,} env-steps; r_track "
            f"{first.get('track', float('nan')):.3f} -> {last.get('track', float('nan')):.3f}; curves -> {png}")
