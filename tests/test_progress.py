"""StageProgress: plain lines off a terminal (throttled, a final line per task), a rich bar on one, nothing quiet;
library logging reaches the CLI's console."""

from __future__ import annotations

import io
import logging

from rich.console import Console

from costmap_data.progress import StageProgress, console_handler


def _console(terminal: bool) -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, force_terminal=terminal, width=120, highlight=False, soft_wrap=True), buf


def test_plain_lines_are_throttled_and_end_with_a_total() -> None:
    console, buf = _console(False)
    with StageProgress(console, "label", "frames", plain_every_s=3600) as bar:
        for done in range(0, 101, 10):
            bar.update("run-0", done, 100)
        bar.update("run-0", 100, 100)  # a repeated final update prints nothing more
        bar.update("run-1", 5, None)
    lines = buf.getvalue().splitlines()
    assert lines[0] == "label run-0: 0/100 frames"
    assert lines[1].startswith("label run-0: 100/100 frames")
    assert lines[2] == "label run-1: 5 frames" and len(lines) == 3


def test_rich_bar_on_a_terminal_and_silence_when_quiet() -> None:
    console, buf = _console(True)
    with StageProgress(console, "train", "steps") as bar:
        bar.update("topdown", 3, 10, extra="loss 0.1234")
    out = buf.getvalue()
    assert "train topdown" in out and "3/10" in out and "ETA" in out and "loss 0.1234" in out
    console, buf = _console(False)
    console.quiet = True
    with StageProgress(console, "x") as bar:
        bar.update("", 1, 1)
    assert buf.getvalue() == ""


def test_console_handler_prefixes_warnings() -> None:
    console, buf = _console(False)
    log = logging.getLogger("costmap_data.test_progress")
    handler = console_handler(console)
    log.addHandler(handler)
    try:
        log.warning("survey %s not found", "[x].geojson")
        log.error("broken")
    finally:
        log.removeHandler(handler)
    assert buf.getvalue().splitlines() == ["warning: survey [x].geojson not found", "error: broken"]


def test_package_warnings_print_as_one_line(capsys) -> None:  # type: ignore[no-untyped-def]
    import warnings
    from pathlib import Path

    import costmap_data
    from costmap_data.cli.common import _route_warnings

    with warnings.catch_warnings():  # restores the hook afterwards
        warnings.simplefilter("always")
        _route_warnings()
        warnings.warn_explicit("the val split is empty", UserWarning,
                               str(Path(costmap_data.__file__).parent / "train" / "loop.py"), 269)
    err = capsys.readouterr().err
    assert "warning: the val split is empty" in err and "loop.py:269" not in err
