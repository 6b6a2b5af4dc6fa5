"""Tiny labelled DATA folders for the training tests, written with the project's own shard writer.

The synthetic task is learnable: each image shows a bright vertical band on a dark, noisy background; the band's
column fixes the target, a cost valley (0 at the band's centre, 1 beyond ``HALF_WIDTH`` target pixels) at the
corresponding target column. The loss mask is the valley plus a 10-px band, the score mask the valley.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from costmap_data.label.chunks import mask_attrs, target_columns
from costmap_data.shards.layout import LABELED, SHARD
from costmap_data.shards.writer import ShardSetWriter

SRC_SIZE = (320, 256)
"""(width, height) of the fixture's JPEGs: 2x the demo input, 4x the tiny input."""
HALF_WIDTH = 20.0
"""Half width of the cost valley in target pixels."""
LOSS_BAND = 10
"""``loss_band_px`` of the fixture's config."""


def synthetic_frame(rng: np.random.Generator) -> dict[str, np.ndarray | bytes]:
    """One frame: JPEG bytes and topdown/imageplane targets (128, 160) with their stored (bit-packed) masks; the
    loss mask the reader derives (band ``LOSS_BAND``) covers the valley plus 10 pixels."""
    w, h = SRC_SIZE
    pos = rng.uniform(0.2, 0.8)
    img = rng.normal(60, 12, size=(h, w, 3))
    cols = np.arange(w)
    band = np.abs(cols - pos * w) < 0.08 * w
    img[:, band, :] = rng.normal(200, 12, size=(h, int(band.sum()), 3))
    img[..., 1] += 20  # a colour cast so the channels' statistics differ
    ok, jpg = cv2.imencode(".jpg", np.clip(img, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    dist = np.abs(np.arange(160)[None, :] - pos * 160 + 0.0 * np.arange(128)[:, None])
    target = np.clip(dist / HALF_WIDTH, 0.0, 1.0)
    score_mask = (target < 1.0).astype(np.uint8)
    ip = np.flipud(target).copy()
    known = np.ones((1, 128, 160), np.uint8)
    columns = {**target_columns("topdown", target[None], score_mask[None], known),
               **target_columns("imageplane", ip[None], np.flipud(score_mask)[None], known)}
    return {"image": jpg.tobytes(), **{k: v[0] for k, v in columns.items()}}


def make_labeled_data(
    root: Path,
    runs: dict[str, tuple[str, int]] | None = None,
    *,
    seed: int = 0,
    max_shard_frames: int | None = None,
    attrs: dict | None = None,
) -> Path:
    """Write ``root/labeled/<run>/shard-*.h5`` and ``root/manifest.json``; ``runs``: {run: (split, frames)}."""
    runs = runs or {"run_a": ("train", 24), "run_b": ("train", 16), "run_v": ("val", 6), "run_c": ("test", 12)}
    rng = np.random.default_rng(seed)
    entries: dict[str, dict] = {}
    pixels = []
    for run, (split, n) in runs.items():
        folder = root / "labeled" / run
        with ShardSetWriter(folder, SHARD, LABELED, config={"fixture": True, "loss_band_px": LOSS_BAND},
                            inputs=[], dataset_attrs=mask_attrs(160, 160),
                            max_shard_frames=max_shard_frames,
                            attrs={"run": run, "input_size": [640, 512], "output_size": [160, 128],
                                   "td_resolution": 0.1, **(attrs or {})}) as writer:
            for i in range(n):
                frame = synthetic_frame(rng)
                if split == "train":
                    pixels.append(cv2.imdecode(np.frombuffer(frame["image"], np.uint8), cv2.IMREAD_COLOR))
                writer.append({"stamp_ns": np.int64(i * 25_000_000), "frame_index": np.int64(i), **frame})
            paths = writer.close()
        entries[run] = {"shards": [str(p.relative_to(root)) for p in paths], "frames": n, "skipped": 0,
                        "split": split, "date": None}
    stack = np.stack(pixels).reshape(-1, 3).astype(np.float64)
    manifest = {
        "schema": "costmap-data/manifest", "schema_version": "1.1", "runs": entries,
        "splits": {name: [r for r, (s, _) in runs.items() if s == name] for name in ("train", "val", "test")},
        "normalization": {"mean": stack.mean(0).tolist(), "std": stack.std(0).tolist(), "channel_order": "bgr",
                          "input_size": [640, 512], "scale": "0-255"},
        "label_config": {},
    }
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return root


@pytest.fixture(scope="session")
def labeled_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A shared, read-only tiny DATA folder (58 frames: 40 train in 2 runs, 6 val, 12 test)."""
    return make_labeled_data(tmp_path_factory.mktemp("data"), max_shard_frames=10)
