"""Labelling work in chunks: a run's usable frames cut into fixed ranges of ``chunk_frames`` frames, each labelled
on its own (any process, any machine) into a folder of shards, then stitched into the run's one shard set.

Chunk boundaries depend only on the run and :attr:`LabelConfig.chunk_frames`, never on the number of workers, and
every chunk's shards are renumbered in order by :func:`assemble`, so the labelled shards have the same content for
any worker count or executor. ``set_id`` is derived from the run, its inputs and the config (not random), so two
labellings of the same inputs differ only in ``created_ns``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.label.config import LabelConfig
from costmap_data.shards.layout import LABELED_TARGETS, labeled_target_columns

POSE_COLUMNS = ("stamp_ns", "frame_index", "position", "quaternion", "rpy", "velocity_body", "yaw_rate", "gap_ns",
                "gps_status")


@dataclass(frozen=True)
class RunSetup:
    """What every chunk of one run shares: the synced poses, raw shards, survey, the shards' inputs and attrs."""

    run: str
    poses: Path
    raw_dir: Path
    usable: int
    survey: Any
    """The run's :class:`~costmap_data.track.survey.Survey` (its cost raster is what the targets sample)."""
    inputs: tuple[Any, ...]
    """:class:`~costmap_data.shards.meta.InputRecord` of every input file, hashed once per run."""
    attrs: dict[str, Any]

    def chunks(self, chunk_frames: int) -> list[tuple[int, int]]:
        """``[(start, stop), ...]`` ranges of usable-frame positions, ``chunk_frames`` each (the last shorter)."""
        return [(a, min(a + chunk_frames, self.usable)) for a in range(0, self.usable, chunk_frames)]

    def set_id(self, config: LabelConfig) -> str:
        """Deterministic id of the run's shard set: a digest of the run, its inputs' digests and the config."""
        doc = {"run": self.run, "inputs": [r.digest for r in self.inputs], "config": config.model_dump(mode="json")}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:32]


def label_chunk(setup: RunSetup, start: int, stop: int, config: LabelConfig, rig: Any, out_dir: Path,
                batch: int = 64) -> int:
    """Label usable frames ``start..stop`` of a run into the fresh folder ``out_dir``; returns the frame count."""
    from costmap_data.geometry.rotations import pose_matrix
    from costmap_data.label.targets import TargetBuilder
    from costmap_data.shards import layout
    from costmap_data.shards.reader import open_shard
    from costmap_data.shards.writer import ShardSetWriter

    builder = TargetBuilder(rig, setup.survey.costmap, config)
    with open_shard(setup.poses, "costmap-data/synced") as shard:
        usable = np.flatnonzero(shard["usable"][:].astype(bool))[start:stop]
        cols = {k: shard[k][:][usable] for k in POSE_COLUMNS}
    poses = pose_matrix(cols["position"], cols["quaternion"])  # (N, 4, 4) map_T_base
    raw = RawFrames(setup.raw_dir)
    try:
        with ShardSetWriter(out_dir, layout.SHARD, "costmap-data/labeled", config=config, inputs=list(setup.inputs),
                            max_shard_bytes=config.max_shard_bytes, attrs=setup.attrs) as writer:
            for a in range(0, len(usable), batch):
                b = min(a + batch, len(usable))
                frames = _targets_batch(builder, poses[a:b], config)
                rows = {
                    "stamp_ns": cols["stamp_ns"][a:b].astype(np.int64),
                    "frame_index": cols["frame_index"][a:b].astype(np.int64),
                    "image": raw.images(cols["frame_index"][a:b]),
                    **frames,
                    "position": cols["position"][a:b].astype(np.float64),
                    "quaternion": cols["quaternion"][a:b].astype(np.float64),
                    "rpy": cols["rpy"][a:b].astype(np.float64),
                    "velocity_body": cols["velocity_body"][a:b].astype(np.float64),
                    "yaw_rate": cols["yaw_rate"][a:b].astype(np.float64),
                    "gap_ns": cols["gap_ns"][a:b].astype(np.int64),
                    "gps_status": cols["gps_status"][a:b].astype(np.int8),
                }
                writer.append_batch(_ordered(rows))
    finally:
        raw.close()
    return len(usable)


COLUMN_ORDER = ("stamp_ns", "frame_index", "image",
                *(column for target in LABELED_TARGETS for column in labeled_target_columns(target)),
                "img_H_map", "img_H_base", "position", "quaternion", "rpy", "velocity_body", "yaw_rate", "gap_ns",
                "gps_status")
"""Dataset order of a labelled shard (creation order in the file)."""


def _ordered(rows: dict[str, Any]) -> dict[str, Any]:
    return {k: rows[k] for k in COLUMN_ORDER}


def _targets_batch(builder: Any, poses: np.ndarray, config: LabelConfig) -> dict[str, np.ndarray]:
    """Targets, known/score/loss masks and homographies of a batch of poses, as stacked arrays."""
    from costmap_data.label.masks import loss_masks, score_mask

    n = len(poses)
    gw, gh = config.td_size
    ow, oh = config.output_size
    td = np.empty((n, gh, gw), np.float32)
    td_known = np.empty((n, gh, gw), np.uint8)
    ip = np.empty((n, oh, ow), np.float32)
    ip_known = np.empty((n, oh, ow), np.uint8)
    h_map = np.empty((n, 3, 3))
    h_base = np.empty((n, 3, 3))
    for j in range(n):
        t = builder.build(poses[j])
        td[j], td_known[j], ip[j], ip_known[j] = t.topdown, t.topdown_known, t.imageplane, t.imageplane_known
        h_map[j], h_base[j] = t.img_H_map, t.img_H_base
    out: dict[str, np.ndarray] = {}
    for target, values, known in (("topdown", td, td_known), ("imageplane", ip, ip_known)):
        score = score_mask(values, known)
        name, loss_name, score_name, known_name = labeled_target_columns(target)
        out |= {name: to_float16(values), loss_name: loss_masks(score, config.loss_band_px),
                score_name: score, known_name: known}
    return out | {"img_H_map": h_map, "img_H_base": h_base}


def to_float16(values: np.ndarray) -> np.ndarray:
    """``values.astype(np.float16)``, bit for bit, ~5x faster: OpenCV's F16C conversion (round to nearest even,
    like numpy; checked equal on every finite float32 class, subnormals and overflow included). NaN payloads are
    the one difference, so an array holding NaN goes through numpy."""
    import cv2

    flat = np.ascontiguousarray(values, np.float32).reshape(-1, values.shape[-1] if values.ndim else 1)
    if values.size == 0 or np.isnan(flat.max()):
        return values.astype(np.float16)
    return np.asarray(cv2.multiply(flat, 1.0, dtype=cv2.CV_16F)).reshape(values.shape)


class RawFrames:
    """Random access to a run's raw frames by global frame index across its numbered shards."""

    def __init__(self, raw_dir: Path) -> None:
        from costmap_data.shards import layout
        from costmap_data.shards.reader import list_shards, open_shard

        self.shards = [open_shard(p, "costmap-data/raw-frames") for p in list_shards(raw_dir, layout.FRAMES)]
        self.starts = np.cumsum([0] + [s.frames for s in self.shards])

    def images(self, indices: Sequence[int] | np.ndarray) -> list[bytes]:
        """JPEG bytes of frames ``indices`` (global, in any order): one read per shard and batch, not per frame."""
        idx = np.asarray(indices, dtype=np.int64)
        out: list[bytes] = [b""] * len(idx)
        owner = np.searchsorted(self.starts, idx, side="right") - 1
        for k in np.unique(owner):
            pos = np.flatnonzero(owner == k)
            local = idx[pos] - self.starts[k]
            lo, hi = int(local.min()), int(local.max())
            if hi - lo + 1 == len(local) and np.all(np.diff(local) == 1):  # a contiguous run: one slice read
                got = self.shards[int(k)].read("image", slice(lo, hi + 1))
            else:
                got = self.shards[int(k)].read("image", local)
            for p, data in zip(pos, got, strict=True):  # bytes once: the writer's size, digest and write take
                out[int(p)] = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)  # them without copies
        return out

    def close(self) -> None:
        for s in self.shards:
            s.close()


def assemble(chunk_dirs: Sequence[Path], out_dir: Path, set_id: str) -> list[Path]:
    """Move the shards of ``chunk_dirs`` (in order) into ``out_dir`` as one numbered set and fix the set attrs.

    Each chunk's shards are complete shard files; only ``shard_index``, ``shard_count``, ``frame_offset``,
    ``set_frames`` and ``set_id`` change (metadata only, no data rewritten). Returns the final paths.
    """
    import h5py

    from costmap_data.shards import layout
    from costmap_data.shards.reader import list_shards

    parts = [p for d in chunk_dirs for p in list_shards(d, layout.SHARD)]
    counts = []
    for p in parts:
        with h5py.File(p, "r") as h5:
            counts.append(int(h5.attrs["frames"]))
    out_dir.mkdir(parents=True, exist_ok=True)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    final = []
    for k, p in enumerate(parts):
        with h5py.File(p, "r+") as h5:
            h5.attrs["shard_index"] = k
            h5.attrs["shard_count"] = len(parts)
            h5.attrs["frame_offset"] = int(offsets[k])
            h5.attrs["set_frames"] = int(offsets[-1])
            h5.attrs["set_id"] = set_id
        with open(p, "rb+") as fh:
            os.fsync(fh.fileno())
        dest = out_dir / layout.SHARD.format(index=k)
        os.replace(p, dest)
        final.append(dest)
    for d in chunk_dirs:
        shutil.rmtree(d, ignore_errors=True)
    return final
