"""Paths recorded inside shards and manifests, so that a DATA folder travels.

A path that lies inside DATA is recorded relative to DATA (POSIX separators: ``synced/run-0/poses.h5``); any other
path is recorded absolute (a survey or camera file elsewhere on the machine). Reading resolves a relative record
against DATA, so a moved or copied DATA keeps working from any working directory; records written before this rule
(relative to the working directory of the writing command) are still found when that directory is the current one.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

BUILTIN = "builtin"
"""Recorded instead of a path for the built-in survey."""


def portable(path: Path | str, data_dir: Path | str) -> str:
    """``path`` relative to ``data_dir`` when it lies inside it, else absolute (both normalised, POSIX)."""
    p = Path(path).absolute()
    root = Path(data_dir).absolute()
    try:
        return Path(_normpath(p)).relative_to(_normpath(root)).as_posix()
    except ValueError:
        return Path(_normpath(p)).as_posix()


def _normpath(p: Path) -> str:
    import os

    return os.path.normpath(str(p))


def resolve(recorded: str, data_dir: Path | str) -> Path:
    """The file a record names: absolute as is; relative against ``data_dir`` first, then the working directory
    (records of older versions); the ``data_dir`` candidate when neither exists (for the error message)."""
    p = Path(recorded)
    if p.is_absolute():
        return p
    candidate = Path(data_dir) / p
    if not candidate.exists() and p.exists():
        return p
    return candidate


def portable_records(records: Iterable[Any], data_dir: Path | str) -> list[Any]:
    """Shard :class:`~costmap_data.shards.meta.InputRecord` s with their paths made :func:`portable`."""
    from dataclasses import replace

    return [replace(r, path=portable(r.path, data_dir)) for r in records]


def recorded_input(recorded: str, data_dir: Path | str, what: str, shard: Path | str | None = None) -> Path | None:
    """Resolve a recorded input; log a warning naming it (and the shard) and return None when it is missing."""
    path = resolve(recorded, data_dir)
    if path.exists():
        return path
    where = f" (recorded in {shard})" if shard is not None else ""
    log.warning("%s %s not found%s; it was moved or DATA was copied without it. Figures that need it are drawn "
                "without it", what, path, where)
    return None
