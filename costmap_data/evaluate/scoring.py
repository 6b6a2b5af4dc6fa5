"""The scoring pass of ``evaluate``: every frame of a split through the network, pooled into a typed result.

:func:`score_frames` returns :class:`Scores`: one :class:`Pool` (error sum and pixel count) per group, a dataclass
per score family (``overall``, ``per_run``, ``by_speed``, ``by_curvature``, :class:`TopdownFrameScores`) and one
:class:`ScoredFrame` per frame (to pick figures). :meth:`Scores.to_json` is ``scores.json``'s body. A new family
is a new field and a new key in ``to_json``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from costmap_data.evaluate.score import curvature_bin, distance_rows, frame_errors, speed_bin

if TYPE_CHECKING:
    from costmap_data.evaluate.metrics_pass import EvidencePass
    from costmap_data.geometry.reproject import Reprojector
    from costmap_data.inference import Predictor
    from costmap_data.label.dataset import FrameRef, LabeledShard

Progress = Callable[[int, int], None]

TOPDOWN_NOTE = ("both networks scored on the same top-down map in front of the car; an image-plane "
                "prediction is projected there through img_H_map and is white beyond the camera's field "
                "of view. coverage_of_track = share of the top-down track pixels inside that field of "
                "view: all an image-plane network can ever see (the top-down network predicts them all)")


@dataclass
class Pool:
    """Sum of |error| and number of pixels of one group; score = 1 − sum / count (None without pixels)."""

    err: float = 0.0
    count: int = 0

    def add(self, err_sum: float, count: int) -> None:
        self.err += float(err_sum)
        self.count += int(count)

    @property
    def score(self) -> float | None:
        return 1.0 - self.err / self.count if self.count else None


@dataclass
class Breakdown:
    """Pools by a label (a run, a speed bin ...); scores come out sorted by label."""

    pools: dict[str, Pool] = field(default_factory=dict)

    def add(self, key: str, err_sum: float, count: int) -> None:
        self.pools.setdefault(key, Pool()).add(err_sum, count)

    def scores(self) -> dict[str, float | None]:
        return {k: self.pools[k].score for k in sorted(self.pools)}


@dataclass
class TopdownFrameScores:
    """Both networks on the same top-down map in front of the car (see :data:`TOPDOWN_NOTE`)."""

    all_track: Pool = field(default_factory=Pool)
    in_fov: Pool = field(default_factory=Pool)
    beyond_fov: Pool = field(default_factory=Pool)
    """Only for a top-down network (an image-plane one predicts nothing there)."""
    coverage: Pool = field(default_factory=Pool)
    """An 'error' of 1 per uncovered track pixel, so its score is the covered fraction."""
    by_distance: Breakdown = field(default_factory=Breakdown)

    def to_json(self, target: str) -> dict[str, Any]:
        return {
            "score_all_track": self.all_track.score,
            "score_in_camera_fov": self.in_fov.score,
            "score_beyond_camera_fov": self.beyond_fov.score if target == "topdown" else None,
            "coverage_of_track": self.coverage.score,
            "by_distance_ahead": self.by_distance.scores(),
            "note": TOPDOWN_NOTE,
        }


@dataclass
class ScoredFrame:
    """Where one scored frame lives, and its score (NaN without track pixels)."""

    path: Path
    index: int
    run: str
    score: float


@dataclass
class Scores:
    """The result of one scoring pass."""

    target: str
    overall: Pool = field(default_factory=Pool)
    per_run: Breakdown = field(default_factory=Breakdown)
    by_speed: Breakdown = field(default_factory=Breakdown)
    by_curvature: Breakdown = field(default_factory=Breakdown)
    topdown_frame: TopdownFrameScores = field(default_factory=TopdownFrameScores)
    frames: list[ScoredFrame] = field(default_factory=list)

    def ranked(self) -> list[ScoredFrame]:
        """Frames with a finite score, worst first."""
        return sorted((f for f in self.frames if np.isfinite(f.score)), key=lambda f: f.score)

    def to_json(self) -> dict[str, Any]:
        """The score families of ``scores.json``."""
        return {
            "frames": len(self.frames),
            "score": self.overall.score,
            "per_run": self.per_run.scores(),
            "by_speed": self.by_speed.scores(),
            "by_curvature": self.by_curvature.scores(),
            "topdown_frame": self.topdown_frame.to_json(self.target),
        }


@dataclass
class _Batch:
    """One forward pass worth of frames of one shard, with what scoring reads of them."""

    refs: list[FrameRef]
    pred: np.ndarray
    truth: np.ndarray
    mask: np.ndarray
    sums: np.ndarray
    counts: np.ndarray
    vx: np.ndarray
    yaw_rate: np.ndarray
    td_truth: np.ndarray
    td_mask: np.ndarray
    td_known: np.ndarray | None = None
    """Known top-down pixels (read only when an :class:`EvidencePass` needs them)."""


def _batches(predictor: Predictor, shard: LabeledShard, refs: list[FrameRef], batch_size: int,
             known: bool = False) -> Iterator[_Batch]:
    target = predictor.target
    for start in range(0, len(refs), batch_size):
        chunk = refs[start:start + batch_size]
        rows = [r.index for r in chunk]
        pred = predictor.predict_encoded(shard.encoded_images(rows))
        truth, mask = shard.targets(target, rows), shard.score_masks(target, rows)
        sums, counts = frame_errors(pred, truth, mask)
        yield _Batch(chunk, pred, truth, mask, sums, counts, shard.velocity_body(rows)[:, 0], shard.yaw_rate(rows),
                     shard.targets("topdown", rows), shard.score_masks("topdown", rows),
                     shard.known_masks("topdown", rows) if known else None)


def _add_topdown_frame(td: TopdownFrameScores, target: str, td_pred: np.ndarray, covered: np.ndarray,
                       td_truth: np.ndarray, m: np.ndarray, rows: dict[str, slice]) -> None:
    """Pool one frame's top-down-frame errors: all track, inside / beyond the camera's FOV, by distance."""
    err = np.abs(np.clip(td_pred, 0, 1) - td_truth)
    td.all_track.add(float(err[m].sum()), int(m.sum()))
    td.in_fov.add(float(err[m & covered].sum()), int((m & covered).sum()))
    td.coverage.add(float((m & ~covered).sum()), int(m.sum()))
    if target == "topdown":
        td.beyond_fov.add(float(err[m & ~covered].sum()), int((m & ~covered).sum()))
    for name, sl in rows.items():
        mm = m[sl]
        td.by_distance.add(name, float(err[sl][mm].sum()), int(mm.sum()))


def _score_batch(scores: Scores, batch: _Batch, shard: LabeledShard, reprojector: Reprojector,
                 rows: dict[str, slice], evidence: EvidencePass | None = None) -> None:
    target = scores.target
    for k, ref in enumerate(batch.refs):
        s, n = float(batch.sums[k]), int(batch.counts[k])
        vx = float(batch.vx[k])
        scores.overall.add(s, n)
        scores.per_run.add(ref.run, s, n)
        scores.by_speed.add(speed_bin(vx), s, n)
        scores.by_curvature.add(curvature_bin(vx, float(batch.yaw_rate[k])), s, n)
        scores.frames.append(ScoredFrame(ref.path, ref.index, ref.run, 1.0 - s / n if n else float("nan")))
        # Compare on the same top-down map in front of the car, inside and beyond the FOV.
        h, pose = shard.img_H_map(ref.index), shard.pose(ref.index)
        if target == "imageplane":
            td_pred, covered = reprojector.project(batch.pred[k], h, pose)
        else:
            td_pred = batch.pred[k]
            _, covered = reprojector.project(np.ones_like(batch.pred[k]), h, pose)
        _add_topdown_frame(scores.topdown_frame, target, td_pred, covered, batch.td_truth[k], batch.td_mask[k],
                           rows)
        if evidence is not None and batch.td_known is not None:
            def project(ip: np.ndarray, h: np.ndarray = h, pose: np.ndarray = pose) -> tuple[np.ndarray, np.ndarray]:
                return reprojector.project(ip, h, pose)

            ground = evidence.ground.forward_m(shard.img_H_base(ref.index)) if evidence.ground is not None else None
            evidence.add_frame(ref.run, speed_bin(vx), curvature_bin(vx, float(batch.yaw_rate[k])), batch.pred[k],
                               batch.truth[k], batch.mask[k], td_pred, covered, batch.td_truth[k], batch.td_mask[k],
                               batch.td_known[k], project, ground)


def make_reprojector(shard: LabeledShard) -> Reprojector:
    """The image-plane -> top-down projection of a labelled shard's grid and camera."""
    from costmap_data.errors import InputError
    from costmap_data.geometry.reproject import Reprojector

    a = shard.attrs
    if a.camera_K is None or a.camera_D is None:
        raise InputError("labelled shard has no camera_K/camera_D root attributes", path=shard.path,
                         hint="re-run costmap-data label")
    return Reprojector(a.topdown_grid(), a.camera_K, a.camera_D, a.input_size, a.output_size)


def score_frames(predictor: Predictor, refs: Sequence[FrameRef], batch_size: int = 16,
                 progress: Progress | None = None, evidence: EvidencePass | None = None
                 ) -> tuple[Scores, Reprojector | None]:
    """Score every frame of ``refs`` (shard by shard, ``batch_size`` frames per forward pass).

    Returns the scores and the reprojector of the first shard (the figures draw with it). ``evidence`` (optional)
    receives every frame too: baselines, ceiling, false track and intervals (``metrics_pass``).
    """
    from costmap_data.label.dataset import open_labeled

    scores = Scores(predictor.target)
    reprojector: Reprojector | None = None
    rows: dict[str, slice] = {}
    by_file: dict[Path, list[FrameRef]] = {}
    for ref in refs:
        by_file.setdefault(ref.path, []).append(ref)
    done = 0
    for path, items in by_file.items():
        with open_labeled(path) as shard:
            if reprojector is None:
                reprojector = make_reprojector(shard)
                rows = dict(distance_rows(shard.attrs.td_size[1], shard.attrs.td_resolution))
                if evidence is not None:
                    evidence.set_grid(rows, shard.attrs.td_size[1], shard.attrs.td_resolution)
                    if predictor.target == "imageplane":
                        a = shard.attrs
                        evidence.set_camera(a.camera_K, a.camera_D, a.input_size, a.output_size)
            for batch in _batches(predictor, shard, items, batch_size, known=evidence is not None):
                _score_batch(scores, batch, shard, reprojector, rows, evidence)
                done += len(batch.refs)
                if progress is not None:
                    progress(done, len(refs))
    return scores, reprojector
