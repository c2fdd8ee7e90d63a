"""``interprior demo --out DIR``: the main job on an embedded default, stage by stage.

The demo is an ordered list of stage functions (``STAGES``, dotted ``module:function`` names imported when they
run).  Each stage takes the shared :class:`DemoContext`, reads the artifacts of earlier stages from
``ctx.artifacts``, writes its own under ``ctx.out``, records them in ``ctx.artifacts`` and returns a one-line
summary.  A later area extends the demo by appending ONE line to ``STAGES``, e.g.::

    "interprior.assets_pipeline.demo:stage_assets",  # object assets for every mesh in the reference

Today: a procedural walk-to-a-box-and-lift-it clip -> canonical reference file -> validate -> info -> PNG.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import typer

STAGES: list[str] = [
    "interprior.demo:stage_reference",  # procedural clip -> demo_out/reference.h5
    "interprior.demo:stage_validate",  # interprior validate
    "interprior.demo:stage_info",  # interprior info
    "interprior.demo:stage_show",  # interprior show -> demo_out/reference.png
    "interprior.datasets.demo:stage_convert",  # the clip in the InterAct npz layout -> interprior convert
    "interprior.sim.demo:stage_sim_playback",  # kinematic playback in MuJoCo with its tracking reward
    "interprior.assets_pipeline.demo:stage_assets",  # repair, hulls, SDF, MJCF/URDF/USD of the demo object
    "interprior.features.demo:stage_features",  # interprior features -> contact/* + demo_out/features.png
    "interprior.retarget.demo:stage_retarget",  # interprior retarget --to g1 -> demo_out/g1_reference.h5 + g1_retarget.png
    "interprior.train.demo_stage:stage_expert",  # ~1 min Stage I expert -> demo_out/expert/learning_curves.png
]


@dataclass
class DemoConfig:
    """Resolved demo settings (saved as ``demo_config.json`` beside the outputs)."""

    out: str = "demo_out"
    num_sequences: int = 1
    seed: int = 0
    stages: list[str] = field(default_factory=lambda: list(STAGES))


@dataclass
class DemoContext:
    config: DemoConfig
    out: Path
    console: object  # rich.console.Console
    artifacts: dict[str, Path] = field(default_factory=dict)  # name -> file written by a stage
    results: dict[str, dict] = field(default_factory=dict)  # stage name -> anything worth reporting


# ---------------------------------------------------------------------------------------------- stages
def stage_reference(ctx: DemoContext) -> str:
    """Generate the procedural clip(s) and write them as a canonical reference file."""
    from interprior.procedural import demo_corpus
    from interprior.reference.io import write_corpus

    corpus = demo_corpus(ctx.config.num_sequences, seed=ctx.config.seed)
    path = write_corpus(ctx.out / "reference.h5", corpus)
    ctx.artifacts["reference"] = path
    frames = sum(s.num_frames for s in corpus.sequences.values())
    return f"{len(corpus.sequences)} sequence(s), {frames} frames -> {path} ({path.stat().st_size:,} bytes)"


def stage_validate(ctx: DemoContext) -> str:
    """Validate the reference file; any error stops the demo."""
    from interprior.reference.cli import print_validation
    from interprior.reference.validate import validate_file

    report = validate_file(ctx.artifacts["reference"])
    print_validation(report, ctx.console)
    ctx.results["validate"] = {"ok": report.ok, "errors": len(report.errors), "warnings": len(report.warnings)}
    if not report.ok:
        raise RuntimeError(f"validation failed: {[i.message for _, i in report.errors][:3]}")
    return f"valid ({len(report.warnings)} warning(s))"


def stage_info(ctx: DemoContext) -> str:
    """Print the corpus table."""
    from interprior.reference.cli import print_info

    s = print_info(ctx.artifacts["reference"], ctx.console)
    return f"{s['total']['sequences']} sequence(s), {s['total']['hours'] * 3600:.1f} s of motion"


def stage_show(ctx: DemoContext) -> str:
    """Draw the first sequence (skeleton + box) as a PNG filmstrip."""
    from interprior.reference.io import open_reference
    from interprior.reference.render import render_sequence

    with open_reference(ctx.artifacts["reference"]) as ref:
        first = ref.sequence_ids[0]
    png = render_sequence(ctx.artifacts["reference"], first, ctx.out / "reference.png")
    ctx.artifacts["reference_png"] = png
    return f"{png} ({png.stat().st_size:,} bytes)"


# ---------------------------------------------------------------------------------------------- runner
def resolve_stage(name: str):
    module, _, func = name.partition(":")
    return getattr(importlib.import_module(module), func)


def run_demo(config: DemoConfig, console=None) -> DemoContext:
    """Run ``config.stages`` in order; a failing stage raises after printing which one failed."""
    from rich.console import Console
    from rich.table import Table

    from interprior.atomic import atomic_write_text

    console = console or Console()
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "demo_config.json", json.dumps(dataclasses.asdict(config), indent=1))
    ctx = DemoContext(config, out, console)
    summary = Table(title="interprior demo", title_justify="left")
    summary.add_column("stage"), summary.add_column("seconds", justify="right"), summary.add_column("result")
    for name in config.stages:
        console.rule(f"[bold]{name}")
        t0 = time.perf_counter()
        try:
            msg = resolve_stage(name)(ctx) or ""
        except Exception:
            console.print(f"[bold red]stage {name} failed[/]")
            raise
        summary.add_row(name.rpartition(":")[2], f"{time.perf_counter() - t0:.1f}", msg)
    console.print(summary)
    atomic_write_text(out / "demo_artifacts.json", json.dumps({k: str(v) for k, v in ctx.artifacts.items()},
                                                              indent=1))
    return ctx


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo(
        out: Path = typer.Option(Path("demo_out"), "--out", "-o", help="Output folder."),
        num_sequences: int = typer.Option(1, help="Procedural sequences to generate."),
        seed: int = typer.Option(0, help="Random seed of the procedural generator."),
        only: list[str] = typer.Option(None, "--only", help="Run only these stages (names, repeatable)."),
        list_stages: bool = typer.Option(False, "--list", help="List the stages and exit."),
    ) -> None:
        """Run the main job on an embedded default: procedural clip -> reference -> validate -> info -> PNG."""
        if list_stages:
            for s in STAGES:
                typer.echo(f"{s.rpartition(':')[2]:24s} {(resolve_stage(s).__doc__ or '').strip().splitlines()[0]}")
            raise typer.Exit()
        stages = [s for s in STAGES if not only or s.rpartition(":")[2] in only or s in only]
        try:
            run_demo(DemoConfig(out=str(out), num_sequences=num_sequences, seed=seed, stages=stages))
        except Exception as exc:
            typer.secho(f"demo failed: {exc}", fg="red", err=True)
            raise typer.Exit(1) from exc
