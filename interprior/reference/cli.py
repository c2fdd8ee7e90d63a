"""``interprior validate | info | show``: the reference-format commands.

Tables are built by ``print_info`` / ``print_validation`` so other commands (the demo) print the same ones.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

_STYLE = {"ok": "green", "warning": "yellow", "error": "bold red", "skipped": "dim"}


def print_info(path: str | Path, console=None) -> dict:
    """Print the corpus table of a reference file; returns the summary dict."""
    from rich.console import Console
    from rich.table import Table

    from interprior.reference.summary import corpus_summary

    console = console or Console()
    s = corpus_summary(path)
    f = s["file"]
    t = Table(title=f"{path}  (format v{f.get('format_version')}, {f.get('fps')} fps, {f.get('compression', '?')}, "
                    f"created by {f.get('created_by', '?')})")
    for col in ("dataset", "seqs", "frames", "hours", "subjects", "objects", "embodiments", "contact"):
        t.add_column(col, justify="left" if col in ("dataset", "embodiments") else "right", overflow="fold")

    def row(name, r, style=None):
        t.add_row(name, f"{r['sequences']:,}", f"{r['frames']:,}", f"{r['hours']:.3f}", str(r["subjects"]),
                  str(r["objects"]), ", ".join(r["embodiments"]), f"{r['with_contact']:,}", style=style)

    for name, r in s["datasets"].items():
        row(name or "(none)", r)
    t.add_section()
    row("total", s["total"], style="bold")
    console.print(t)
    embs = ", ".join(f"{k} ({v['kind']}, {v['bodies']} bodies)" for k, v in s["embodiments"].items())
    console.print(f"embodiments: {embs or '-'}   objects with meshes: {s['objects']}")
    return s


def print_validation(report, console=None, quiet: bool = False, max_tables: int = 50) -> None:
    """Print a check table per sequence (only those with problems when ``quiet``), then the verdict."""
    from rich.console import Console
    from rich.table import Table

    from interprior.reference.validate import CHECKS

    console = console or Console()
    for i in report.file_issues:
        console.print(f"[{_STYLE[i.level]}]{i.level}[/] file [{i.field}]: {i.message}")
    shown = 0
    for s in report.sequences:
        if quiet and not s.issues:
            continue
        if shown >= max_tables:
            console.print(f"... {len(report.sequences) - shown} more sequences (use --json for all)")
            break
        shown += 1
        t = Table(title=f"{s.sequence_id}  ({s.num_frames} frames)", title_justify="left", show_edge=False)
        t.add_column("check", no_wrap=True), t.add_column("status", no_wrap=True)
        t.add_column("details", overflow="fold")
        for c in CHECKS:
            status = s.checks.get(c, "skipped")
            msgs = "; ".join(f"{i.field}: {i.message}" for i in s.issues if i.check == c)
            t.add_row(c, f"[{_STYLE[status]}]{status}[/]", msgs)
        console.print(t)
    n_err, n_warn = len(report.errors), len(report.warnings)
    verdict = "[green]valid[/]" if report.ok else "[bold red]INVALID[/]"
    console.print(f"{report.path}: {verdict} — {len(report.sequences)} sequences, {n_err} error(s), "
                  f"{n_warn} warning(s){' (strict: warnings count as errors)' if report.strict else ''}")


def register(app: typer.Typer) -> None:
    @app.command("validate")
    def validate(
        file: Path = typer.Argument(..., help="Reference file (.h5) to check."),
        strict: bool = typer.Option(False, "--strict", help="Treat warnings as errors (exit code 1)."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="Only print sequences with problems."),
        json_out: Path = typer.Option(None, "--json", help="Also write the full report as JSON here."),
    ) -> None:
        """Check schema, dtypes, shapes, finite values, unit quaternions, fps, velocities vs finite
        differences, floor penetration, foot skating and object/root teleports.  Exit code 1 on errors."""
        from interprior.atomic import atomic_write_text
        from interprior.reference.validate import validate_file

        report = validate_file(file, strict=strict, progress=True)
        # Robot sequences also get the retargeting-quality metrics (penetration, foot sliding, contact error,
        # joint limits, jerk); the reference layer itself never imports the retargeter.
        from interprior.retarget.metrics import add_to_validation

        add_to_validation(report, file)
        print_validation(report, quiet=quiet)
        if json_out is not None:
            atomic_write_text(json_out, json.dumps(report.to_dict(), indent=1))
        raise typer.Exit(0 if report.ok else 1)

    @app.command("info")
    def info(
        file: Path = typer.Argument(..., help="Reference file (.h5)."),
        json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON instead of a table."),
    ) -> None:
        """Corpus table: sequences, frames, hours, subjects, objects, embodiments, datasets."""
        from interprior.errors import InputError

        try:
            if json_out:
                from interprior.reference.summary import corpus_summary

                typer.echo(json.dumps(corpus_summary(file), indent=1, default=str))
            else:
                print_info(file)
        except InputError as exc:
            typer.secho(str(exc), fg="red", err=True)
            raise typer.Exit(2) from exc

    @app.command("show")
    def show(
        file: Path = typer.Argument(..., help="Reference file (.h5)."),
        sequence: str = typer.Argument(..., help="Sequence id (see `interprior info`/the file)."),
        out: Path = typer.Option(..., "--out", "-o", help="Output .png (key frames), .mp4 or .gif (every frame)."),
        panels: int = typer.Option(5, help="Number of key frames in a PNG."),
    ) -> None:
        """Draw a sequence: skeleton + object mesh (PNG filmstrip, or an MP4/GIF video)."""
        from interprior.errors import InputError
        from interprior.reference.render import render_sequence

        try:
            path = render_sequence(file, sequence, out, num_panels=panels, progress=True)
        except InputError as exc:
            typer.secho(str(exc), fg="red", err=True)
            raise typer.Exit(2) from exc
        typer.echo(f"wrote {path} ({path.stat().st_size:,} bytes)")
