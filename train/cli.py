"""``interprior train expert ...`` and ``interprior eval expert ...`` (typer sub-apps ``train`` and ``eval``)."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    train_app = typer.Typer(help="Train the InterPrior stages (I: the InterMimic+ expert).", no_args_is_help=True)
    eval_app = typer.Typer(help="Evaluate trained policies (full-reference tracking).", no_args_is_help=True)

    @train_app.command("expert")
    def train_expert_cmd(
        corpus: Path = typer.Option(..., "--corpus", help="Reference file (HDF5) with the training sequences."),
        embodiment: str = typer.Option(None, "--embodiment",
                                       help="smplx_humanoid | g1 (default: smplx_humanoid, or the resumed run's)"),
        out: Path = typer.Option(..., "--out", help="Run folder (checkpoints, config, logs)."),
        envs: int = typer.Option(None, "--envs", help="Parallel environments (default: the config's, 512)."),
        resume: bool = typer.Option(False, "--resume", help="Continue from the newest checkpoint in --out."),
        config: Path = typer.Option(None, "--config", help="JSON file of config overrides (ExpertConfig fields)."),
        iterations: int = typer.Option(None, "--iterations", help="Stop after this many PPO iterations in total."),
        minutes: float = typer.Option(None, "--minutes", help="Stop (and checkpoint) after this much wall time."),
        sequence: list[str] = typer.Option(None, "--sequence", help="Train on these sequence ids only."),
    ) -> None:
        """Stage I: train the full-reference imitation expert with PPO (paper Sec. 3.2, Table B)."""
        from interprior.train.config import ExpertConfig
        from interprior.train.expert import train_expert
        from rich.console import Console

        from interprior.errors import InputError

        try:
            saved = out / "config.json"
            if resume and saved.is_file() and config is None:
                cfg = ExpertConfig.load(saved)
            else:
                cfg = ExpertConfig.load(config) if config is not None else ExpertConfig()
            over = {"corpus": str(corpus), "out": str(out)}
            if embodiment is not None:
                over["embodiment"] = embodiment
            if envs is not None:
                over["num_envs"] = envs
            if iterations is not None:
                over["max_iterations"] = iterations
            if minutes is not None:
                over["max_minutes"] = minutes
            if sequence:
                over["sequences"] = list(sequence)
            from interprior.train.config import apply_overrides

            cfg = apply_overrides(cfg, over, "command line")
            summary = train_expert(cfg, resume=resume, console=Console())
        except InputError as exc:
            typer.secho(f"error: {exc}", fg="red", err=True)
            raise typer.Exit(2) from exc
        last = summary.get("last", {})
        typer.echo(f"done: {summary['iterations']} iterations, {summary['env_steps']:,} env-steps, "
                   f"episode length {last.get('episode_length', float('nan')):.1f}, "
                   f"track {last.get('track', float('nan')):.3f}")

    @eval_app.command("expert")
    def eval_expert_cmd(
        run: Path = typer.Argument(..., help="Run folder written by `interprior train expert`."),
        corpus: Path = typer.Option(..., "--corpus", help="Reference file with the sequences to track."),
        repeats: int = typer.Option(1, "--repeats", help="Rollouts per sequence."),
        out: Path = typer.Option(None, "--out", help="Output folder (default RUN/eval)."),
        render: bool = typer.Option(True, "--render/--no-render", help="PNG of a rollout next to its reference."),
    ) -> None:
        """Full-reference tracking: success rate, E_h (hands excluded) and E_o per sequence and overall."""
        from interprior.train.evaluate import evaluate_expert

        from interprior.errors import InputError

        try:
            evaluate_expert(run, corpus, repeats=repeats, out=out, render=render)
        except InputError as exc:
            typer.secho(f"error: {exc}", fg="red", err=True)
            raise typer.Exit(2) from exc

    app.add_typer(train_app, name="train")
    app.add_typer(eval_app, name="eval")
