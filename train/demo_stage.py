"""``interprior demo`` stage: about a minute of Stage I expert training on the demo reference, with its curve."""

from __future__ import annotations

#: A quick-look run: small networks and few envs so a minute on 2 cores gives ~70 PPO iterations, with the CPU
#: acceptance run's humanoid recipe (benchmarks/bench_train_expert.py, docs/training.md): residual actions around the
#: reference and a learned std from 0.1.  With the paper's absolute targets and fixed std the humanoid fell within ~5
#: steps over the whole minute (r_track ~0.03 per step, against ~0.15-0.24 with residual actions; measured here).
DEMO_OVERRIDES = {"num_envs": 32, "max_iterations": 400, "max_minutes": 1.0, "save_interval": 10,
                  "action_mode": "residual",
                  "network": {"actor_hidden": [256, 256], "critic_hidden": [256, 256]},
                  "ppo": {"horizon": 16, "learning_rate": 5e-5, "num_learning_epochs": 3, "init_std": 0.1,
                          "learn_std": True}}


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
    nan = float("nan")
    # episode length is the quick-look signal: r_track per step falls as episodes reach later, harder frames
    return (f"{summary['iterations']} PPO iterations, {summary['env_steps']:,} env-steps; episode length "
            f"{first.get('episode_length', nan):.1f} -> {last.get('episode_length', nan):.1f} steps, r_track per step "
            f"{first.get('track', nan):.3f} -> {last.get('track', nan):.3f}; curves -> {png}")
