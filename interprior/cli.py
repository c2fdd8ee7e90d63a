"""The one command line: ``interprior ...``.

Thin by design: each area registers its commands from its own ``cli`` module (``register(app)``), and
command bodies import their heavy dependencies lazily so ``interprior --help`` stays fast.
"""

from __future__ import annotations

import importlib

import typer

from interprior import __version__

app = typer.Typer(
    name="interprior",
    help="HOI motion datasets -> physics-ready references -> the InterPrior controller on MuJoCo.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)

#: Modules that define ``register(app: typer.Typer) -> None``.  Missing ones are skipped silently only
#: while an area is not yet built; a broken import inside an existing module is an error.
_AREAS = (
    "interprior.reference.cli",  # validate, info, show
    "interprior.demo",  # demo
    "interprior.embodiments.cli",  # embodiment list/export
    "interprior.datasets.cli",  # convert
    "interprior.assets_pipeline.cli",  # assets build
    "interprior.features.cli",  # features
    "interprior.retarget.cli",  # retarget
    "interprior.train.cli",  # train / eval
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"interprior {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version_callback, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """interprior command line."""


def _register_all() -> None:
    for name in _AREAS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # the area does not exist yet
                continue
            raise
        module.register(app)


_register_all()


def main() -> None:
    app()


if __name__ == "__main__":
    main()
