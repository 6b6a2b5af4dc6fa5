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
    from costmap_data.label.config import ImageStorage
    from costmap_data.label.rawframes import RawFrames
    from costmap_data.label.targets import TargetBuilder
    from costmap_data.shards import layout
    from costmap_data.shards.reader import open_shard
    from costmap_data.shards.writer import ShardSetWriter

    builder = TargetBuilder(rig, setup.survey.costmap, config)
    with open_shard(setup.poses, "costmap-data/synced") as shard:
        usable = np.flatnonzero(shard["usable"][:].astype(bool))[start:stop]
        cols = {k: shard[k][:][usable] for k in POSE_COLUMNS}
    poses = pose_matrix(cols["position"], cols["quaternion"])  # (N, 4, 4) map_T_base
    raw = RawFrames(setup.raw_dir) if config.images is ImageStorage.copy else None
    try:
        with ShardSetWriter(out_dir, layout.SHARD, layout.LABELED, config=config, inputs=list(setup.inputs),
                            max_shard_bytes=config.max_shard_bytes, attrs=setup.attrs,
                            dataset_attrs=mask_attrs(config.td_size[0], config.output_size[0])) as writer:
            for a in range(0, len(usable), batch):
                b = min(a + batch, len(usable))
                rows = {
                    "stamp_ns": cols["stamp_ns"][a:b].astype(np.int64),
                    "frame_index": cols["frame_index"][a:b].astype(np.int64),
                    **({"image": raw.images(cols["frame_index"][a:b])} if raw is not None else {}),
                    **_targets_batch(builder, poses[a:b], config),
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
        if raw is not None:
            raw.close()
    return len(usable)


COLUMN_ORDER = ("stamp_ns", "frame_index", "image",
                *(column for target in LABELED_TARGETS for column in labeled_target_columns(target)),
                "img_H_map", "img_H_base", "position", "quaternion", "rpy", "velocity_body", "yaw_rate", "gap_ns",
                "gps_status")
"""Dataset order of a labelled shard (creation order in the file; ``image`` only with ``images: copy``)."""


def _ordered(rows: dict[str, Any]) -> dict[str, Any]:
    return {k: rows[k] for k in COLUMN_ORDER if k in rows}


def mask_attrs(td_width: int, ip_width: int) -> dict[str, dict[str, int]]:
    """``dataset_attrs`` of a labelled shard writer: each bit-packed mask column's unpacked ``width`` (pixels)."""
    widths = {"topdown": int(td_width), "imageplane": int(ip_width)}
    return {column: {"width": widths[t]} for t in LABELED_TARGETS for column in labeled_target_columns(t)[1:]}


def target_columns(target: str, values: np.ndarray, score: np.ndarray, known: np.ndarray) -> dict[str, np.ndarray]:
    """The stored columns of ``target`` for a batch of (N, H, W) frames: the values as float16, the {0, 1} score
    and known masks bit-packed (:func:`~costmap_data.label.masks.pack_masks`)."""
    from costmap_data.label.masks import pack_masks

    name, score_name, known_name = labeled_target_columns(target)
    return {name: to_float16(values), score_name: pack_masks(score), known_name: pack_masks(known)}


def _targets_batch(builder: Any, poses: np.ndarray, config: LabelConfig) -> dict[str, np.ndarray]:
    """Targets (float16), bit-packed score and known masks, and homographies of a batch of poses, stacked."""
    from costmap_data.label.masks import track_mask

    td, td_known = builder.topdown_batch(poses)
    ip, ip_known = builder.imageplane_batch(poses)
    h_map, h_base = builder.homographies_batch(poses)
    return {**target_columns("topdown", td, track_mask(td, td_known), td_known),
            **target_columns("imageplane", ip, track_mask(ip, ip_known), ip_known),
            "img_H_map": h_map, "img_H_base": h_base}


def to_float16(values: np.ndarray) -> np.ndarray:
    """``values.astype(np.float16)``, bit for bit, ~5x faster: OpenCV's F16C conversion (round to nearest even,
    like numpy; checked equal on every finite float32 class, subnormals and overflow included). NaN payloads are
    the one difference, so an array holding NaN goes through numpy."""
    import cv2

    flat = np.ascontiguousarray(values, np.float32).reshape(-1, values.shape[-1] if values.ndim else 1)
    if values.size == 0 or np.isnan(flat.max()):
        return values.astype(np.float16)
    return np.asarray(cv2.multiply(flat, 1.0, dtype=cv2.CV_16F)).reshape(values.shape)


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
