"""Runs that ``label`` would silently leave out: extracted into ``raw/`` but without complete synced output.

A run counts as synced when ``synced/<run>/poses.h5`` exists and ``synced/<run>/stage.json`` records a complete
sync. An interrupted or failed ``sync`` leaves runs that are not; ``label`` lists them and stops unless told to
label the others (``allow_missing``), so a manifest never lacks runs without anyone being told.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from costmap_data.errors import InputError

log = logging.getLogger(__name__)


def unsynced_runs(data_dir: Path) -> dict[str, str]:
    """run -> why it has no complete synced output, for every extracted run (``raw/<run>/series.h5``)."""
    from costmap_data.shards.layout import POSES

    data_dir = Path(data_dir)
    raw = data_dir / "raw"
    runs = sorted(p.name for p in raw.iterdir() if not p.name.startswith(".") and (p / "series.h5").is_file()) \
        if raw.is_dir() else []
    out: dict[str, str] = {}
    for run in runs:
        folder = data_dir / "synced" / run
        if not folder.is_dir():
            out[run] = "not synced"
            continue
        try:
            record = json.loads((folder / "stage.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            record = None
        if not (folder / POSES).is_file():
            out[run] = "sync failed or was interrupted (no poses.h5)"
        elif not isinstance(record, dict) or record.get("complete") is not True:
            out[run] = "sync was interrupted (stage.json not complete)"
    return out


def check_synced(data_dir: Path, *, allow_missing: bool) -> dict[str, str]:
    """Raise :class:`InputError` listing the unsynced runs, or (``allow_missing``) warn and return them."""
    missing = unsynced_runs(data_dir)
    if not missing:
        return missing
    listing = "; ".join(f"{run}: {why}" for run, why in missing.items())
    if not allow_missing:
        raise InputError(
            f"{len(missing)} extracted run(s) have no complete synced output and would be left out of the "
            f"manifest: {listing}", path=Path(data_dir),
            hint="run `costmap-data sync DATA` again, or pass --allow-missing to label the synced runs only",
        )
    log.warning("label: leaving out %d run(s) without complete synced output (--allow-missing): %s",
                len(missing), listing)
    return missing
