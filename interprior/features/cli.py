"""``interprior features``: compute interaction features (signed distances, contact labels) of a corpus."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("features")
    def features(
        corpus: Path = typer.Argument(..., exists=True, dir_okay=False, help="Reference file (.h5), updated in place."),
        assets: Path | None = typer.Option(None, "--assets", help="Assets folder with per-object SDF grids."),
        jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="Worker processes."),
        force: bool = typer.Option(False, "--force", help="Recompute sequences that are already done."),
        backend: str = typer.Option("auto", "--backend", help="auto | grid | mesh (exact libigl, slow)."),
        contact_distance: float = typer.Option(0.02, help="m: below -> contact (label 1)."),
        no_contact_distance: float = typer.Option(0.10, help="m: above -> surely no contact (label -1)."),
        spacing: float = typer.Option(0.03, help="m: spacing of the body surface samples."),
        body_models: Path | None = typer.Option(None, "--body-models",
                                                help="SMPL-family model files: use posed mesh vertices per body."),
    ) -> None:
        """Fill contact/* (signed_distance, nearest, body, ground, object) of every sequence, in place.

        Atomic per sequence and resumable: done sequences are skipped unless --force.
        """
        from rich.console import Console
        from rich.table import Table

        from interprior.features.corpus import FeaturesConfig, compute_corpus_features
        from interprior.features.labels import ContactConfig

        cfg = FeaturesConfig(contact=ContactConfig(contact_distance=contact_distance,
                                                   no_contact_distance=no_contact_distance),
                             surface_spacing=spacing, backend=backend)
        rep = compute_corpus_features(corpus, assets_dir=assets, jobs=jobs, force=force, cfg=cfg,
                                      body_models_dir=body_models)
        d = rep.to_dict()
        table = Table(title=f"features: {corpus}")
        for col in ("done", "skipped", "failed", "frames", "frames/s", "seconds"):
            table.add_column(col, justify="right")
        c = d["counts"]
        table.add_row(str(c["done"]), str(c["skipped"]), str(c["failed"]), str(d["frames_computed"]),
                      str(d["frames_per_second"]), f"{d['seconds']:.1f}")
        console = Console()
        console.print(table)
        for f in rep.failed:
            console.print(f"[red]failed[/red] {f['sequence']}: {f['file']} [{f['field']}] {f['reason']}")
        if not rep.ok:
            raise typer.Exit(1)
