"""``DATA/manifest.json``: runs, shards, the train / val / test split (by run or by day, never one unit in two) and the
per-channel normalisation statistics of the training images at the network input size (train split only)."""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import InputError
from costmap_data.io import atomic_write_json
from costmap_data.label.config import LabelConfig, SplitBy

MANIFEST = "manifest.json"
SCHEMA = "costmap-data/manifest"
SCHEMA_VERSION = "1.1"
"""1.1: a ``val`` split beside train and test (1.0 manifests have none: training refuses them)."""


def run_date(stamp_ns: int | None) -> str | None:
    """UTC calendar date (YYYY-MM-DD) of a run's first stamp, or None when unknown."""
    if stamp_ns is None:
        return None
    return dt.datetime.fromtimestamp(stamp_ns / 1e9, tz=dt.UTC).date().isoformat()


SPLITS = ("train", "val", "test")
"""The manifest's splits: ``train`` fits the network, ``val`` chooses its checkpoint, ``test`` is only scored."""


def split_counts(units: int, val_fraction: float, test_fraction: float) -> tuple[int, int, int]:
    """(train, val, test) unit counts: ``round(fraction * units)``, at least one unit in every split whose fraction
    is positive as long as the train split keeps one (test is served before val); 4 units give 2/1/1, 6 give 4/1/1.
    """
    n_test = int(round(test_fraction * units))
    n_val = int(round(val_fraction * units))
    if test_fraction > 0 and units >= 2:
        n_test = max(n_test, 1)
    if val_fraction > 0 and units >= 3:
        n_val = max(n_val, 1)
    n_test = min(n_test, max(units - 1, 0))
    n_val = min(n_val, max(units - 1 - n_test, 0))
    return units - n_val - n_test, n_val, n_test


def assign_split(runs: Mapping[str, str | None], config: LabelConfig) -> dict[str, str]:
    """Assign every run to "train", "val" or "test" by whole units (runs, or days of runs).

    ``runs`` maps run id -> date (or None). With ``split_by=day`` runs without a date form their own unit each.
    The units are shuffled with the seed; the first ``n_test`` are test and the last ``n_val`` val (counts from
    :func:`split_counts`), so adding a val split leaves the test units of the same seed unchanged (and with the
    demo's seed the train split keeps runs of both directions; taking val next to test left it clockwise only).
    """
    units: dict[str, list[str]] = {}
    for run, date in sorted(runs.items()):
        key = f"day:{date}" if config.split_by is SplitBy.day and date else f"run:{run}"
        units.setdefault(key, []).append(run)
    keys = sorted(units)
    rng = np.random.default_rng(config.seed)
    order = [keys[i] for i in rng.permutation(len(keys))]
    _, n_val, n_test = split_counts(len(keys), config.val_fraction, config.test_fraction)
    which = {key: "test" for key in order[:n_test]} | {key: "val" for key in order[len(order) - n_val:]}
    return {run: which.get(key, "train") for key in keys for run in units[key]}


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
        "splits": {name: sorted(r for r, s in split.items() if s == name) for name in SPLITS},
        "normalization": dict(normalization),
        "label_config": config.model_dump(mode="json"),
    }
    path = Path(data_dir) / MANIFEST
    atomic_write_json(path, doc)
    return path


class Split(str, Enum):
    """Which runs of the manifest to read."""

    train = "train"
    val = "val"
    test = "test"


@dataclass(frozen=True)
class Normalization:
    """Per-channel BGR mean and std on the 0-255 scale: ``x = (pixel - mean) / std``."""

    mean: tuple[float, float, float]
    std: tuple[float, float, float]

    def to_dict(self) -> dict[str, Any]:
        return {"mean": list(self.mean), "std": list(self.std), "channel_order": "bgr", "scale": "0-255"}

    @classmethod
    def from_dict(cls, d: dict[str, Any], path: Path | None = None) -> Normalization:
        try:
            mean = tuple(float(v) for v in d["mean"])
            std = tuple(float(v) for v in d["std"])
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"normalization needs 3 'mean' and 3 'std' values: {err}", path=path) from err
        if len(mean) != 3 or len(std) != 3 or min(std) <= 0:
            raise InputError(f"normalization mean {mean} / std {std} must be 3 values each, std > 0", path=path)
        if str(d.get("channel_order", "bgr")).lower() != "bgr":
            raise InputError(f"normalization channel_order {d.get('channel_order')!r} is not 'bgr'", path=path)
        return cls((mean[0], mean[1], mean[2]), (std[0], std[1], std[2]))

    def apply(self, images_bgr: np.ndarray) -> np.ndarray:
        """(N, H, W, 3) or (H, W, 3) BGR 0-255 (any dtype) -> (N, 3, H, W) / (3, H, W) float32 normalised."""
        x = np.asarray(images_bgr, dtype=np.float32)
        y = (x - np.asarray(self.mean, np.float32)) / np.asarray(self.std, np.float32)
        return np.ascontiguousarray(np.moveaxis(y, -1, -3), dtype=np.float32)


@dataclass(frozen=True)
class Manifest:
    """The parts of ``DATA/manifest.json`` training reads."""

    path: Path
    runs: dict[str, dict[str, Any]]
    splits: dict[str, list[str]]
    normalization: Normalization

    def require_val(self) -> None:
        """Raise :class:`InputError` when the manifest predates the val split (schema 1.0): choosing a checkpoint
        would then fall on the test split, which must only be scored."""
        if "val" not in self.splits:
            raise InputError("the manifest has no 'val' split (written by an older costmap-data, schema 1.0): "
                             "the checkpoint would be chosen on the test split", path=self.path,
                             hint="re-run `costmap-data label DATA ...` with the same arguments (add "
                                  "--val-fraction F to choose its size) to write train/val/test splits")

    def shards(self, split: Split | str) -> list[Path]:
        """Absolute shard paths of the runs in ``split``, in manifest order."""
        out: list[Path] = []
        for run in self.splits.get(Split(split).value, []):
            entry = self.runs.get(run)
            if entry is None:
                raise InputError(f"split lists run {run!r} that is not in 'runs'", path=self.path,
                                 hint="re-run costmap-data label")
            out += [self.path.parent / s for s in entry.get("shards", [])]
        return out


def read_manifest(data_dir: Path | str) -> Manifest:
    """Read and check ``DATA/manifest.json`` (raises :class:`InputError` naming the file and the fix)."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise InputError("data folder not found", path=data_dir, hint="pass the DATA folder written by label")
    path = data_dir / MANIFEST
    if not path.is_file():
        raise InputError("no manifest.json in the data folder", path=data_dir,
                         hint="run `costmap-data label` first; it writes DATA/manifest.json")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"manifest is not valid JSON: {err}", path=path) from err
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        found = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f"not a costmap-data manifest (schema {found!r})",
                         path=path, hint="re-run costmap-data label")
    major = str(doc.get("schema_version", "")).split(".")[0]
    if major != "1":
        raise InputError(f"manifest schema_version {doc.get('schema_version')!r} is not supported (expected 1.x)",
                         path=path, hint="upgrade costmap-data or re-run label with this version")
    for key in ("runs", "splits", "normalization"):
        if not isinstance(doc.get(key), dict):
            raise InputError(f"manifest has no {key!r} mapping", path=path, hint="re-run costmap-data label")
    splits = {k: [str(r) for r in v] for k, v in doc["splits"].items()}
    return Manifest(path, doc["runs"], splits, Normalization.from_dict(doc["normalization"], path))


def channel_histograms(image_bgr: np.ndarray) -> np.ndarray:
    """(3, 256) int64 pixel counts per channel of a uint8 (H, W, 3) image: exact, and summable over images."""
    import cv2

    if image_bgr.dtype != np.uint8 or image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise ValueError(f"expected a uint8 (H, W, 3) image, got {image_bgr.dtype} {image_bgr.shape}")
    hists = [cv2.calcHist([image_bgr], [c], None, [256], [0, 256]).reshape(-1) for c in range(3)]
    return np.stack(hists).astype(np.int64)


def normalization_from_histograms(hist: np.ndarray, frames: int) -> dict[str, Any]:
    """Per-channel mean and std (BGR, 0-255 scale) from summed :func:`channel_histograms` of ``frames`` images.

    Exact: the per-channel sums and sums of squares are integers (Python ints, no overflow) and the variance is
    ``(N * sum_sq - sum^2) / N^2`` evaluated in integers, so the only rounding is the final float conversion.
    """
    if frames == 0 or int(hist.sum()) == 0:
        return {"mean": [127.5, 127.5, 127.5], "std": [64.0, 64.0, 64.0], "channel_order": "bgr",
                "scale": "0-255", "frames": 0}
    values = list(range(256))
    mean, std = [], []
    for c in range(3):
        counts = [int(v) for v in hist[c]]
        n = sum(counts)
        total = sum(k * v for k, v in zip(counts, values, strict=True))
        total_sq = sum(k * v * v for k, v in zip(counts, values, strict=True))
        mean.append(total / n)
        std.append(max((n * total_sq - total * total) / (n * n), 1e-6) ** 0.5)
    return {"mean": mean, "std": std, "channel_order": "bgr", "scale": "0-255", "frames": int(frames)}


def normalization_stats(images: Sequence[np.ndarray]) -> dict[str, Any]:
    """Per-channel mean and std (BGR, 0-255 scale) over decoded uint8 images of the input size (exact)."""
    hist = np.zeros((3, 256), np.int64)
    for img in images:
        hist += channel_histograms(img)
    return normalization_from_histograms(hist, len(images))
