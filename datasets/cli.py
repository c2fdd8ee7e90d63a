"""``interprior convert {omomo,behave,hodome,interact,intermimic} SRC --out corpus.h5 ...``.

Discovery runs in the calling process; every unit of work becomes one :class:`interprior.jobs.Task` whose shard
holds the converted sequences, their canonical object meshes and the ``smplx_humanoid`` embodiment.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import typer

DATASETS = ("omomo", "behave", "hodome", "interact", "intermimic")


def convert_item(dataset: str, item, options):
    """Task body (module level, so process pools and Ray can pickle it): one SourceItem -> one Shard."""
    from interprior.jobs import Shard
    from interprior.reference.schema import Corpus

    from .assemble import humanoid_embodiment
    from .common import get_converter

    conv = get_converter(dataset).convert(item, options)
    emb = humanoid_embodiment()
    corpus = Corpus(
        embodiments={emb.name: emb},
        objects=dict(conv.objects),
        sequences={s.sequence_id: s for s in conv.sequences},
        attrs={"fps": 30.0},
    )
    return Shard(corpus=corpus, notes=list(conv.notes))


def convert_dataset(dataset: str, src: str | Path, out: str | Path, options=None, *, jobs: int = 1,
                    executor: str = "local", progress: bool = True):
    """Convert every unit of ``src`` into the corpus ``out``; returns the :class:`interprior.jobs.JobReport`."""
    from interprior.jobs import Task, run_job

    from .common import ConvertOptions, get_converter

    options = options or ConvertOptions()
    conv = get_converter(dataset)
    items = conv.discover(Path(src), options)
    tasks = [Task(key=it.key, fn=convert_item, args=(dataset, it, options), source=it.path,
                  frames_hint=it.frames_hint) for it in items]
    config = {"dataset": dataset, "src": str(src), "options": asdict(options)}
    return run_job(tasks, out, jobs=jobs, executor=executor, config=config, progress=progress,
                   description=f"convert {dataset}")


def _command(dataset: str):
    def command(
        src: Path = typer.Argument(..., help="Dataset root (or one file) in its original layout."),
        out: Path = typer.Option(..., "--out", help="Output reference corpus (.h5)."),
        body_models: Path | None = typer.Option(None, "--body-models", help="Folder with licensed SMPL-family "
                                                "model files; without it the mean-shape skeleton is used."),
        jobs: int = typer.Option(1, "--jobs", "-j", min=1, help="Parallel workers."),
        executor: str = typer.Option("local", "--executor", help="local | ray"),
        canonicalize_heading: bool = typer.Option(False, "--canonicalize-heading",
                                                  help="Frame 0 faces +x with the pelvis above the origin."),
        split: str = typer.Option("all", "--split", help="train | test | all"),
        objects: Path | None = typer.Option(None, "--objects", help="Object mesh folder, if not in SRC."),
        finger_defect: str = typer.Option("repair", "--finger-defect",
                                          help="InterMimic OMOMO/ finger defect: repair | refuse"),
    ) -> None:
        from interprior.errors import InputError
        from interprior.jobs import print_summary

        from .common import ConvertOptions

        try:
            options = ConvertOptions(
                body_models_dir=str(body_models) if body_models else None,
                canonicalize_heading=canonicalize_heading, split=split,
                objects_dir=str(objects) if objects else None, finger_defect=finger_defect,
            )  # fmt: skip
            report = convert_dataset(dataset, src, out, options, jobs=jobs, executor=executor)
        except InputError as exc:
            typer.secho(f"error: {exc}", fg="red", err=True)
            raise typer.Exit(2) from exc
        print_summary(report)
        typer.echo(f"report: {out}.report.json")
        if not report.ok:
            raise typer.Exit(1)

    command.__doc__ = f"Convert {dataset} into a canonical reference corpus."
    return command


def register(app: typer.Typer) -> None:
    convert_app = typer.Typer(help="Convert a source dataset into the canonical reference format.",
                              no_args_is_help=True)
    for name in DATASETS:
        convert_app.command(name)(_command(name))
    app.add_typer(convert_app, name="convert")
