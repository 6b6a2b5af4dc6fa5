"""The ``costmap-data`` application. Each command lives in its own module and imports its stage lazily."""

from __future__ import annotations

import typer

from costmap_data import __version__
from costmap_data.cli.common import STATE

app = typer.Typer(
    name="costmap-data",
    help="Raw driving logs + a surveyed track -> labelled cost-map shards -> CNN cost maps -> MPPI driving.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"costmap-data {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks for errors instead of one-line messages."),
) -> None:
    """costmap-data: reproduce 'Aggressive Deep Driving' (Drews et al., CoRL 2017) from your own logs."""
    STATE["debug"] = debug


PIPELINE_ORDER = ("synth", "info", "extract", "sync", "label", "train", "predict", "evaluate", "drive", "shards")
"""Command modules in the order a user runs them (``--help`` lists commands in registration order)."""


def _register() -> None:
    """Attach every command module that exists. Each module exposes ``register(app)``."""
    import importlib
    import pkgutil

    import costmap_data.cli as pkg

    def rank(name: str) -> tuple[int, str]:
        return (PIPELINE_ORDER.index(name) if name in PIPELINE_ORDER else len(PIPELINE_ORDER), name)

    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: rank(i.name)):
        if info.name in ("main", "common") or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"costmap_data.cli.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(app)


_register()


def main() -> None:
    """Console-script entry point."""
    app()
