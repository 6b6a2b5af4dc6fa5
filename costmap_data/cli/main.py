"""The ``costmap-data`` application. Each command lives in its own module and imports its stage lazily."""

from __future__ import annotations

from typing import Any

import typer
from typer.core import TyperCommand, TyperGroup

from costmap_data import __version__
from costmap_data.cli.common import STATE

CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"], "max_content_width": 120}
"""``-h`` is help everywhere (inherited by every sub-context); plain-text help may use 120 columns."""


def _widen_option_names() -> None:
    """Make typer's rich help never cut an option name (``--camera-info-top…`` at 80 columns): the name, flag and
    type columns of its option tables get a minimum width of their longest cell, so only the help column wraps.

    Patched on first help rendering, not at import (typer.rich_utils costs ~0.15 s to import)."""
    import typer.rich_utils as ru
    from rich.table import Table
    from rich.text import Text

    if getattr(ru.Table, "_costmap_wide", False):
        return

    class HelpTable(Table):
        _costmap_wide = True

        def add_row(self, *renderables: Any, **kwargs: Any) -> None:
            super().add_row(*renderables, **kwargs)
            for column, cell in zip(self.columns[:-1], renderables, strict=False):
                width = cell.cell_len if isinstance(cell, Text) else len(cell) if isinstance(cell, str) else 0
                column.min_width = max(column.min_width or 0, width)

        def __rich_console__(self, console: Any, options: Any) -> Any:
            # a terminal too narrow for whole names and a readable help column: rich's own squeezing
            names = sum((c.min_width or 0) + 2 for c in self.columns[:-1])
            if names > options.max_width - 16:
                for column in self.columns:
                    column.min_width = None
            return super().__rich_console__(console, options)

    ru.Table = HelpTable  # type: ignore[misc]


class _Command(TyperCommand):
    def format_help(self, ctx: Any, formatter: Any) -> None:
        _widen_option_names()
        super().format_help(ctx, formatter)


class _Group(TyperGroup):
    def format_help(self, ctx: Any, formatter: Any) -> None:
        _widen_option_names()
        super().format_help(ctx, formatter)


app = typer.Typer(
    name="costmap-data",
    help="Raw driving logs + a surveyed track -> labelled cost-map shards -> CNN cost maps -> MPPI driving.",
    cls=_Group,
    context_settings=CONTEXT_SETTINGS,
    no_args_is_help=True,
    add_completion=True,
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
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors and machine-readable output "
                               "(every command also takes --quiet)."),
) -> None:
    """costmap-data: reproduce 'Aggressive Deep Driving' (Drews et al., CoRL 2017) from your own logs."""
    STATE["debug"] = debug
    STATE["quiet"] = quiet


PIPELINE_ORDER = ("synth", "info", "extract", "sync", "label", "train", "predict", "export", "evaluate", "drive",
                  "shards")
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
    _use_help_classes(app)


def _use_help_classes(typer_app: typer.Typer) -> None:
    """Every command and sub-group renders help through the classes above (unclipped names)."""
    for info in typer_app.registered_commands:
        if info.cls in (None, TyperCommand):
            info.cls = _Command
    for group in typer_app.registered_groups:
        sub = group.typer_instance
        if sub is not None:
            if sub.info.cls in (None, TyperGroup):
                sub.info.cls = _Group
            _use_help_classes(sub)


_register()


def main() -> None:
    """Console-script entry point."""
    app()
