"""``interprior retarget corpus.h5 --to g1 --out g1_corpus.h5 [--jobs N] [--report report.json]``."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("retarget")
    def retarget(
        src: Path = typer.Argument(..., help="Human reference corpus (.h5), e.g. from `interprior convert`."),
        to: str = typer.Option("g1", "--to", help="Target robot embodiment."),
        out: Path = typer.Option(..., "--out", help="Output robot reference corpus (.h5)."),
        jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="Parallel workers (one core each)."),
        executor: str = typer.Option("local", "--executor", help="local | ray"),
        report: Path | None = typer.Option(None, "--report", help="Metrics report JSON (default <out>.retarget.json)."),
        method: str = typer.Option("ours", "--method", help="ours | gmr (the GMR-style mink baseline)."),
        scale_mode: str = typer.Option("height", "--scale", help="height | skeleton | fixed"),
        subject_height: float | None = typer.Option(None, "--subject-height", help="Subject height in metres."),
        batch_frames: int = typer.Option(3000, "--batch-frames", help="Frames solved together per task."),
    ) -> None:
        """Retarget human references to a robot, keeping hand-object contact and planted feet."""
        from interprior.retarget.pipeline import RetargetConfig, retarget_file
        from interprior.retarget.scaling import ScalingConfig
        from rich.console import Console
        from rich.table import Table

        from interprior.errors import InputError
        from interprior.jobs import print_summary

        cfg = RetargetConfig(robot=to, method=method, batch_frames=batch_frames,
                             scaling=ScalingConfig(mode=scale_mode, subject_height=subject_height))  # fmt: skip
        try:
            rep = retarget_file(src, out, cfg, jobs=jobs, executor=executor, report=report)
        except InputError as exc:
            typer.secho(f"error: {exc}", fg="red", err=True)
            raise typer.Exit(2) from exc
        from interprior.jobs import JobReport, TaskOutcome

        job = rep["job"]
        table = Table(title=f"retarget -> {to} ({method})")
        for k in ("sequences", "frames", "contact_error_m", "foot_sliding_frac", "pen_floor_frac", "pen_object_frac",
                  "pen_object_max_m", "keypoint_error_m", "jerk_rad_s3", "self_collision_frac"):
            table.add_column(k.replace("_", " "))
        s = rep["summary"]
        table.add_row(*[f"{s[k]:.4g}" if isinstance(s.get(k), float) else str(s.get(k, "-")) for k in
                        ("sequences", "frames", "contact_error_m", "foot_sliding_frac", "pen_floor_frac",
                         "pen_object_frac", "pen_object_max_m", "keypoint_error_m", "jerk_rad_s3",
                         "self_collision_frac")])  # fmt: skip
        Console().print(table)
        del JobReport, TaskOutcome, print_summary
        typer.echo(f"report: {report or str(out) + '.retarget.json'}")
        if job["failures"]:
            for f in job["failures"]:
                typer.secho(f"failed {f.get('key')}: {f.get('reason')}", fg="red", err=True)
            raise typer.Exit(1)
