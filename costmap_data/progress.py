"""Progress and log output of the stages, owned by the CLI.

Library code never prints: it logs through ``logging.getLogger(__name__)`` (loggers under ``costmap_data``) and
reports per-item progress through the callback each stage function accepts. The CLI turns both into console output
with the two helpers here:

* :func:`console_handler` — a ``logging.Handler`` that writes records to a rich console (stderr), ``warning:`` /
  ``error:`` prefixed, never wrapped;
* :class:`StageProgress` — one bar per task on a terminal (items done/total, rate, elapsed, ETA), and plain lines
  (``label run_0: 120/400 frames, 35.2 frames/s, ETA 8 s``) at most every few seconds when stderr is not a terminal
  (CI logs, ``2> file``). Nothing at all under ``--quiet`` (a quiet console).

Rich is imported only when these are used, so importing this module is free.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.console import Console


def console_handler(console: Console) -> logging.Handler:
    """A handler printing ``costmap_data`` log records on ``console`` (warnings in yellow, errors in red)."""

    class ConsoleHandler(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            try:
                message = self.format(record)
            except Exception:  # noqa: BLE001 - logging must never raise into the stage
                self.handleError(record)
                return
            if record.levelno >= logging.ERROR:
                prefix = "[bold red]error:[/bold red] "
            elif record.levelno >= logging.WARNING:
                prefix = "[yellow]warning:[/yellow] "
            else:
                prefix = ""
            from rich.markup import escape

            console.print(prefix + escape(message), soft_wrap=True, highlight=False)

    return ConsoleHandler()


def _fmt_s(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds // 60:.0f} min {seconds % 60:02.0f} s"
    return f"{seconds // 3600:.0f} h {seconds % 3600 / 60:02.0f} min"


class StageProgress:
    """Progress of one stage over named tasks (runs, logs, or a single task), as a context manager.

    ``update(key, done, total, **fields)`` sets task ``key`` (created on first use) to ``done`` of ``total`` items;
    ``total`` may be None while unknown. ``fields`` fill ``{extra}`` (e.g. ``extra="loss 0.12"``).
    """

    def __init__(self, console: Console, stage: str, unit: str = "items", *, transient: bool = False,
                 plain_every_s: float = 5.0) -> None:
        self.console = console
        self.stage = stage
        self.unit = unit
        self.transient = transient
        self.plain_every_s = plain_every_s
        self.rich = console.is_terminal and not console.quiet
        self._bar: Any = None
        self._tasks: dict[str, Any] = {}
        self._plain: dict[str, dict[str, float]] = {}

    def __enter__(self) -> StageProgress:
        if self.rich:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn(self.unit),
                TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                TextColumn("{task.fields[extra]}"), console=self.console, transient=self.transient,
            )
            self._bar.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
            self._bar = None

    def update(self, key: str, done: int, total: int | None = None, **fields: Any) -> None:
        """Move task ``key`` to ``done`` of ``total`` items."""
        extra = str(fields.get("extra", ""))
        if self.console.quiet:
            return
        if self._bar is not None:
            self._update_rich(key, done, total, extra)
        else:
            self._update_plain(key, done, total, extra)

    def _update_rich(self, key: str, done: int, total: int | None, extra: str) -> None:
        from rich.markup import escape

        bar = self._bar
        if key not in self._tasks:
            label = escape(f"{self.stage} {key}" if key else self.stage)
            self._tasks[key] = bar.add_task(label, total=total, rate="", extra="")
        task_id = self._tasks[key]
        task = bar.tasks[[t.id for t in bar.tasks].index(task_id)]
        elapsed = task.elapsed or 0.0
        rate = f"{done / elapsed:.1f} {self.unit}/s" if elapsed > 0.5 and done else ""
        bar.update(task_id, completed=done, total=max(total, done) if total is not None else None, rate=rate,
                   extra=escape(extra))

    def _update_plain(self, key: str, done: int, total: int | None, extra: str) -> None:
        now = time.monotonic()
        state = self._plain.setdefault(key, {"start": now, "last": float("-inf"), "finished": 0.0})
        finished = total is not None and done >= total
        if state["finished"] or (not finished and now - state["last"] < self.plain_every_s):
            return
        state["last"] = now
        state["finished"] = float(finished)
        elapsed = now - state["start"]
        parts = [f"{self.stage} {key}".strip() + f": {done}" + (f"/{total}" if total is not None else "")
                 + f" {self.unit}"]
        if elapsed > 0.5 and done:
            rate = done / elapsed
            parts.append(f"{rate:.1f} {self.unit}/s")
            if total is not None and not finished:
                parts.append(f"ETA {_fmt_s((total - done) / rate)}")
            elif finished:
                parts.append(f"took {_fmt_s(elapsed)}")
        if extra:
            parts.append(extra)
        from rich.markup import escape

        self.console.print(escape(", ".join(parts)), soft_wrap=True, highlight=False)

    def callback(self, key: str = "") -> Any:
        """A ``progress(done, total)`` callback for task ``key`` (the shape evaluate and predict accept)."""

        def progress(done: int, total: int | None = None) -> None:
            self.update(key, done, total)

        return progress
