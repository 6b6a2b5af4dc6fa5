"""``DATA/manifest.json``: runs, shards, the split (by run or by day, never one unit on both sides) and the
per-channel normalisation statistics of the training images at the network input size (train split only)."""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import InputError
from costmap_data.io import atomic_write_json
from costmap_data.label.config import LabelConfig, SplitBy

MANIFEST = "manifest.json"
SCHEMA = "costmap-data/manifest"
SCHEMA_VERSION = "1.0"


def run_date(stamp_ns: int | None) -> str | None:
    """UTC calendar date (YYYY-MM-DD) of a run's first stamp, or None when unknown."""
    if stamp_ns is None:
        return None
    return dt.datetime.fromtimestamp(stamp_ns / 1e9, tz=dt.UTC).date().isoformat()


def assign_split(runs: Mapping[str, str | None], config: LabelConfig) -> dict[str, str]:
    """Assign every run to "train" or "test" by whole units (runs, or days of runs).

    ``runs`` maps run id -> date (or None). With ``split_by=day`` runs without a date form their own unit each.
    The assignment is deterministic for a seed; at least one unit is held out when there are two or more and
    ``test_fraction`` > 0.
    """
    units: dict[str, list[str]] = {}
    for run, date in sorted(runs.items()):
        key = f"day:{date}" if config.split_by is SplitBy.day and date else f"run:{run}"
        units.setdefault(key, []).append(run)
    keys = sorted(units)
    rng = np.random.default_rng(config.seed)
    order = [keys[i] for i in rng.permutation(len(keys))]
    n_test = int(round(config.test_fraction * len(keys)))
    if config.test_fraction > 0 and len(keys) >= 2:
        n_test = min(max(n_test, 1), len(keys) - 1)
    test = set(order[:n_test])
    return {run: ("test" if key in test else "train") for key in keys for run in units[key]}


def write_manifest(
    data_dir: Path,
    runs: Mapping[str, Mapping[str, Any]],
    split: Mapping[str, str],
    normalization: Mapping[str, Any],
    config: LabelConfig,
) -> Path:
    """Write ``DATA/manifest.json`` atomically and return its path."""
    doc = {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "runs": {run: {**dict(info), "split": split[run]} for run, info in sorted(runs.items())},
        "splits": {
            "train": sorted(r for r, s in split.items() if s == "train"),
            "test": sorted(r for r, s in split.items() if s == "test"),
        },
        "normalization": dict(normalization),
        "label_config": config.model_dump(mode="json"),
    }
    path = Path(data_dir) / MANIFEST
    atomic_write_json(path, doc)
    return path


def read_manifest(data_dir: Path) -> dict[str, Any]:
    """Read and check ``DATA/manifest.json``; raises :class:`InputError` with what to run when it is missing."""
    path = Path(data_dir) / MANIFEST
    if not path.is_file():
        raise InputError("no manifest.json", path=Path(data_dir),
                         hint="run `costmap-data label DATA ...` first")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"manifest is not valid JSON: {err}", path=path,
                         hint="re-run `costmap-data label`") from err
    if doc.get("schema") != SCHEMA:
        raise InputError(f"not a costmap-data manifest (schema {doc.get('schema')!r})", path=path)
    major = str(doc.get("schema_version", "0")).split(".")[0]
    if major != SCHEMA_VERSION.split(".")[0]:
        raise InputError(f"manifest schema version {doc.get('schema_version')} is not supported "
                         f"(this costmap-data reads {SCHEMA_VERSION})", path=path,
                         hint="re-run `costmap-data label` with this version")
    return doc


def normalization_stats(images: Sequence[np.ndarray]) -> dict[str, Any]:
    """Per-channel mean and std (BGR, 0-255 scale) over decoded images of the input size."""
    if not images:
        return {"mean": [127.5, 127.5, 127.5], "std": [64.0, 64.0, 64.0], "channel_order": "bgr",
                "scale": "0-255", "frames": 0}
    total = np.zeros(3)
    total_sq = np.zeros(3)
    count = 0
    for img in images:
        px = img.reshape(-1, 3).astype(np.float64)
        total += px.sum(0)
        total_sq += (px * px).sum(0)
        count += px.shape[0]
    mean = total / count
    std = np.sqrt(np.maximum(total_sq / count - mean * mean, 1e-6))
    return {"mean": mean.round(4).tolist(), "std": std.round(4).tolist(), "channel_order": "bgr",
            "scale": "0-255", "frames": len(images)}
