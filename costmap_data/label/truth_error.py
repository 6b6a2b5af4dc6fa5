"""What the flat-ground labels cost on a synthetic run: the truth's per-frame label error, per labelled frame.

A world synthesised with the harder camera (``synth --config ...harder: true``) renders body pitch and roll,
mount error and undulating ground, while the labels keep the paper's flat-ground homography of the nominal rig.
The synthetic truth (``OUT/truth/<run>.h5``, group ``camera``) records, per camera frame, the median and 90th
percentile of the distance between where a pixel's flat-ground label puts the ground and where the rendered ray
meets it (``label_error_m`` (N, 2), metres; ``label_error_px`` (N, 2), pixels at the input size).

:func:`label_error_report` matches each labelled frame to its truth row by the camera header stamp (exact, through
the raw frame it came from) and writes ``DATA/labeled/<run>.label_error.csv``: one row per labelled frame in
shard order, ``frame, frame_index, header_stamp_ns, median_m, p90_m, median_px, p90_px``. Frames the truth does
not hold (there are none unless the log was edited) are counted, not guessed.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from costmap_data.errors import InputError
from costmap_data.io import atomic_write_text
from costmap_data.shards import layout
from costmap_data.shards.reader import list_shards, open_shard

CSV_SUFFIX = ".label_error.csv"
"""``DATA/labeled/<run>`` + this: the per-frame label error of a run."""

CSV_FIELDS = ("frame", "frame_index", "header_stamp_ns", "median_m", "p90_m", "median_px", "p90_px")


@dataclass(frozen=True)
class LabelError:
    """Label error of one labelled run over its matched frames (metres / pixels at the input size)."""

    run: str
    frames: int
    """Labelled frames of the run."""
    matched: int
    """Of those, frames found in the truth (by header stamp)."""
    median_m: float
    """Median over frames of the per-frame median error."""
    p90_m: float
    """Median over frames of the per-frame 90th percentile."""
    worst_p90_m: float
    """Largest per-frame 90th percentile."""
    median_px: float
    """Median over frames of the per-frame median error in pixels."""
    csv: Path


def _column(folder: Path, pattern: str, schema: str, name: str) -> np.ndarray:
    """int64 column ``name`` of every shard of ``folder`` (``pattern``, ``schema``), concatenated in shard order."""
    parts = []
    for path in list_shards(folder, pattern):
        with open_shard(path, schema) as shard:
            parts.append(np.asarray(shard[name][:], np.int64))
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


def _truth_rows(truth: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(header stamps, label_error_m (N, 2), label_error_px (N, 2)) of a truth file, None without label error."""
    with open_shard(truth, layout.TRUTH_SCHEMA) as shard:
        cam = shard.group("camera")
        if "label_error_m" not in cam:
            return None
        return (np.asarray(cam["header_stamp_ns"][:], np.int64), np.asarray(cam["label_error_m"][:], np.float64),
                np.asarray(cam["label_error_px"][:], np.float64))


def run_label_error(data_dir: Path, run: str, truth: Path) -> LabelError | None:
    """Match one labelled run to its truth file and write its CSV; None when the truth records no label error."""
    rows = _truth_rows(truth)
    if rows is None:
        return None
    t_stamp, err_m, err_px = rows
    frame_index = _column(data_dir / "labeled" / run, layout.SHARD, layout.LABELED, "frame_index")
    headers = _column(data_dir / "raw" / run, layout.FRAMES, layout.RAW_FRAMES, "header_stamp_ns")
    if len(frame_index) and (frame_index.max() >= len(headers) or frame_index.min() < 0):
        raise InputError(f"labelled frames of run {run!r} point past its raw frames", path=data_dir / "raw" / run,
                         hint="re-run extract, sync and label")
    stamps = headers[frame_index]
    order = np.argsort(t_stamp, kind="stable")
    pos = np.clip(np.searchsorted(t_stamp[order], stamps), 0, max(len(t_stamp) - 1, 0))
    hit = np.zeros(len(stamps), bool) if not len(t_stamp) else t_stamp[order][pos] == stamps
    k = order[pos]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_FIELDS)
    for i, (fi, st) in enumerate(zip(frame_index, stamps, strict=True)):
        vals = ([f"{v:.4f}" for v in (*err_m[k[i]], *err_px[k[i]])] if hit[i] else ["", "", "", ""])
        writer.writerow([i, int(fi), int(st), *vals])
    path = data_dir / "labeled" / f"{run}{CSV_SUFFIX}"
    atomic_write_text(path, out.getvalue())
    m, px = err_m[k[hit]], err_px[k[hit]]
    nan = float("nan")
    return LabelError(run=run, frames=len(stamps), matched=int(hit.sum()),
                      median_m=float(np.median(m[:, 0])) if len(m) else nan,
                      p90_m=float(np.median(m[:, 1])) if len(m) else nan,
                      worst_p90_m=float(m[:, 1].max()) if len(m) else nan,
                      median_px=float(np.median(px[:, 0])) if len(px) else nan, csv=path)


def label_error_report(data_dir: Path, truth_dir: Path, runs: Sequence[str]) -> list[LabelError]:
    """Per-frame label error of every labelled run whose truth file is in ``truth_dir`` (``<run>.h5``).

    Raises :class:`InputError` when ``truth_dir`` holds no truth file for any of ``runs``.
    """
    truth_dir = Path(truth_dir)
    found = [(run, truth_dir / layout.TRUTH.format(run=run)) for run in runs]
    found = [(run, p) for run, p in found if p.is_file()]
    if runs and not found:
        raise InputError("no truth file for any labelled run", path=truth_dir,
                         hint="pass the truth/ folder of the synth world the logs came from (OUT/truth)")
    results = [run_label_error(Path(data_dir), run, p) for run, p in found]
    return [r for r in results if r is not None]
