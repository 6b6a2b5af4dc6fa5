"""What every command shares: the console, the ``--debug`` switch and error → exit-code mapping."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from rich.console import Console

from costmap_data.errors import CostmapDataError

console = Console(stderr=True, highlight=False, soft_wrap=True)
"""Progress, tables and messages go to stderr; stdout stays free for machine-readable output."""

out = Console(highlight=False)
"""Standard output, for results a user may pipe (``info --json``, tables)."""

STATE: dict[str, bool] = {"debug": False, "quiet": False}

F = TypeVar("F", bound=Callable[..., Any])


def fail(err: CostmapDataError) -> typer.Exit:
    """Print ``ERROR: …`` for ``err`` and return the Exit to raise with its exit code (also under ``--quiet``)."""
    console.quiet = False
    from rich.markup import escape  # "[x, y, z, w]" in a message is text, not markup

    console.print(f"[bold red]ERROR:[/bold red] {escape(err.message)}", soft_wrap=True)
    return typer.Exit(code=err.exit_code)


def command(fn: F) -> F:
    """Wrap a CLI command: project errors become one-paragraph messages and non-zero exit codes.

    With ``--debug`` the traceback is shown instead. Unexpected exceptions are never hidden: they propagate.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        quiet = bool(kwargs.get("quiet")) or STATE["quiet"]
        console.quiet = quiet  # progress and summaries on stderr are silenced; errors are not (see fail)
        _configure_logging(quiet)
        try:
            return fn(*args, **kwargs)
        except CostmapDataError as err:
            if STATE["debug"]:
                raise
            raise fail(err) from err
        finally:
            console.quiet = False

    return wrapper  # type: ignore[return-value]


def _configure_logging(quiet: bool) -> None:
    """Library code logs through ``logging`` (``costmap_data.*`` loggers); the CLI shows INFO and up on stderr
    through the console (WARNING and up under ``--quiet``, DEBUG with ``--debug``)."""
    import logging

    from costmap_data.progress import console_handler

    root = logging.getLogger("costmap_data")
    for handler in list(root.handlers):
        if getattr(handler, "_costmap_cli", False):
            root.removeHandler(handler)
    handler = console_handler(console)
    handler._costmap_cli = True  # type: ignore[attr-defined]
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if STATE["debug"] else logging.WARNING if quiet else logging.INFO)
    _route_warnings()


def _route_warnings() -> None:
    """``warnings.warn`` from the package prints as one ``warning: …`` line (no file:line and source echo)."""
    import warnings
    from pathlib import Path

    import costmap_data

    package = str(Path(costmap_data.__file__).parent)
    original = getattr(warnings.showwarning, "_costmap_original", warnings.showwarning)

    def show(message: Any, category: Any, filename: str, lineno: int, file: Any = None, line: Any = None) -> None:
        if STATE["debug"] or not str(filename).startswith(package):
            original(message, category, filename, lineno, file, line)
            return
        from rich.markup import escape

        console.print(f"[yellow]warning:[/yellow] {escape(str(message))}", soft_wrap=True)

    show._costmap_original = original  # type: ignore[attr-defined]
    warnings.showwarning = show


def parse_size(text: str, what: str = "size") -> tuple[int, int]:
    """Parse ``WIDTHxHEIGHT`` (e.g. ``640x512``) into ``(width, height)``."""
    from costmap_data.errors import ConfigError

    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.isdigit() and int(p) > 0 for p in parts):
        raise ConfigError(f"{what} {text!r} is not WIDTHxHEIGHT with positive integers (e.g. 640x512)")
    return int(parts[0]), int(parts[1])
