"""Evidence for every score: floors (baselines fitted on train), ceilings, skill, false track and intervals.

Pure numpy. Definitions (the score is the paper's: 1 − mean |clip(pred, 0, 1) − truth| over the score mask):

- **Constant baseline**: one value for every pixel of every frame, fitted on the train split's scored pixels. For
  an L1 loss the best constant is the (pixel-weighted) **median** of those targets: d/dc Σ|c − t| = #(t < c) −
  #(t > c) vanishes where half the pixels lie on either side. It is exact here: targets are float16, so a
  histogram over the 65,536 float16 bit patterns holds every distinct value (:class:`TargetHistogram`).
- **Per-pixel baseline**: at each pixel of the frame the median of the train targets scored there (the "average
  road"): the L1-optimal image-blind prediction of that pixel (a mean would be a weaker floor under L1). Medians
  are taken on 1/256-wide bins (error of the fitted value ≤ 1/512); pixels never scored on train take the constant.
- **Skill** = (score − baseline) / (1 − baseline) against the stronger of the two baselines on the same pixels:
  0 for a prediction no better than the floor, 1 for the truth.
- **Ceiling**: the truth passed through the representation the network must use (any target down-sampled to the
  network's native output by area averaging and back up bilinearly, as the model upsamples; image-plane truth
  reprojected to the top-down map), scored like a prediction. ``share_of_ceiling`` = (score − baseline) /
  (ceiling − baseline); ``gap_to_ceiling`` = ceiling − score (what perception leaves on the table).
- **False track** at the controller's crash threshold (``MPPIConfig.crash_threshold``): a pixel is drivable when
  its cost is below it. Over known pixels 0–8 m ahead: IoU of predicted and true drivable, and the
  false-drivable rate (share of truly non-drivable pixels predicted drivable: track that is not there).
- **Intervals**: 95 % percentile intervals of a block bootstrap: the frames of each run are cut into blocks of
  ``block`` consecutive scored frames (correlated neighbours stay together), blocks are drawn with replacement
  (``reps`` times, seeded), and each metric is recomputed from the drawn frames' pixel sums (paired: the network,
  its baselines and its ceiling are resampled on the same frames). Fewer than ``MIN_BLOCKS`` (5) blocks: no
  interval (None), rather than a degenerate one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from costmap_data.types import F32

FALSE_TRACK_RANGE_M = (0.0, 8.0)
"""Distance ahead (m) over which false track is counted: what the controller's horizon reaches at speed."""
BOOTSTRAP_BLOCK = 100
"""Default block length in consecutive scored frames: 2.5 s at 40 Hz, the time a car at 5 m/s takes to drive
through the 12.8 m top-down view (frames closer than that share most of their ground)."""
BOOTSTRAP_REPS = 1000
MIN_BLOCKS = 5
"""Fewer blocks than this state no interval (None): a bootstrap over 1-4 blocks cannot see the spread."""
PER_PIXEL_BINS = 256


def default_crash_threshold() -> float:
    """The closed loop's crash threshold (``MPPIConfig().crash_threshold``), not a copy of its number."""
    from costmap_data.control.config import MPPIConfig

    return float(MPPIConfig().crash_threshold)


# ------------------------------------------------------------------------------------------ pixel sums
def l1_sum(pred: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> tuple[float, int]:
    """(Σ |clip(pred, 0, 1) − clip(truth, 0, 1)| over ``mask``, mask pixel count) of one frame (H, W)."""
    m = np.asarray(mask, bool)
    p = np.clip(np.asarray(pred, np.float64)[m], 0.0, 1.0)
    t = np.clip(np.asarray(truth, np.float64)[m], 0.0, 1.0)
    return float(np.abs(p - t).sum()), int(m.sum())


def drivable_counts(pred: np.ndarray, truth: np.ndarray, known: np.ndarray, threshold: float
                    ) -> tuple[int, int, int, int]:
    """(both drivable, predicted only, true only, truly non-drivable) pixel counts over ``known`` pixels."""
    k = np.asarray(known, bool)
    p = np.asarray(pred)[k] < threshold
    t = np.asarray(truth)[k] < threshold
    return int((p & t).sum()), int((p & ~t).sum()), int((~p & t).sum()), int((~t).sum())


def iou_and_false_rate(tp: float, fp: float, fn: float, neg: float) -> tuple[float | None, float | None]:
    """(IoU of predicted vs true drivable, false-drivable rate); None where undefined (nothing to count)."""
    union = tp + fp + fn
    return (tp / union if union else None), (fp / neg if neg else None)


def native_roundtrip(target: np.ndarray, native_size: tuple[int, int]) -> F32:
    """A target (H, W) area-averaged to ``native_size`` (w, h) and upsampled back bilinearly (half-pixel centres,
    edges clamped: torch's ``interpolate(bilinear, align_corners=False)``). Integer factors only."""
    t = np.asarray(target, np.float64)
    h, w = t.shape
    nw, nh = native_size
    if (nw, nh) == (w, h):
        return t.astype(np.float32)
    if h % nh or w % nw or h // nh != w // nw:
        raise ValueError(f"target {w}x{h} is not native {nw}x{nh} times one integer factor")
    f = h // nh
    small = t.reshape(nh, f, nw, f).mean(axis=(1, 3))

    def axis(n_out: int, n_in: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = np.clip((np.arange(n_out) + 0.5) / f - 0.5, 0, n_in - 1)
        i0 = np.floor(x).astype(int)
        i1 = np.minimum(i0 + 1, n_in - 1)
        return i0, i1, x - i0

    r0, r1, fr = axis(h, nh)
    c0, c1, fc = axis(w, nw)
    top = small[r0][:, c0] * (1 - fc) + small[r0][:, c1] * fc
    bot = small[r1][:, c0] * (1 - fc) + small[r1][:, c1] * fc
    return (top * (1 - fr[:, None]) + bot * fr[:, None]).astype(np.float32)


# ------------------------------------------------------------------------------------------ baselines
@dataclass
class TargetHistogram:
    """Train-split statistics of one target: exact global histogram and per-pixel binned histograms."""

    shape: tuple[int, int]
    exact: np.ndarray = field(init=False)
    """(65536,) counts of the scored targets' float16 bit patterns."""
    per_pixel: np.ndarray = field(init=False)
    """(H, W, PER_PIXEL_BINS) counts of scored targets per 1/256 bin."""

    def __post_init__(self) -> None:
        self.exact = np.zeros(1 << 16, np.int64)
        self.per_pixel = np.zeros((*self.shape, PER_PIXEL_BINS), np.uint32)

    def add(self, truth: np.ndarray, mask: np.ndarray) -> None:
        """Add frames: ``truth`` (N, H, W) or (H, W) costs, ``mask`` the score mask of the same shape."""
        t = np.clip(np.asarray(truth, np.float32), 0.0, 1.0).reshape(-1, *self.shape)
        m = np.asarray(mask, bool).reshape(-1, *self.shape)
        bits = t.astype(np.float16)[m].view(np.uint16)
        self.exact += np.bincount(bits, minlength=1 << 16)
        bins = np.minimum((t * PER_PIXEL_BINS).astype(np.int64), PER_PIXEL_BINS - 1)
        flat = (np.arange(self.shape[0] * self.shape[1]).reshape(self.shape)[None] * PER_PIXEL_BINS + bins)[m]
        self.per_pixel += np.bincount(flat, minlength=self.per_pixel.size).reshape(self.per_pixel.shape).astype(
            np.uint32)

    @property
    def pixels(self) -> int:
        return int(self.exact.sum())

    def constant(self) -> float:
        """The pixel-weighted median of the scored train targets (the best constant under L1)."""
        return weighted_median(np.arange(1 << 16, dtype=np.uint16).view(np.float16).astype(np.float64),
                               self.exact)

    def per_pixel_median(self) -> F32:
        """(H, W) median of each pixel's scored train targets (bin centres); the constant where never scored."""
        cum = np.cumsum(self.per_pixel, axis=-1, dtype=np.int64)
        total = cum[..., -1]
        k = np.argmax(cum * 2 >= total[..., None], axis=-1)
        med = (k + 0.5) / PER_PIXEL_BINS
        return np.where(total > 0, med, self.constant()).astype(np.float32)


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """A minimiser of Σ w |c − v| (lower median; NaN values and zero weights ignored)."""
    v = np.asarray(values, np.float64)
    w = np.asarray(weights, np.float64)
    ok = np.isfinite(v) & (w > 0)
    v, w = v[ok], w[ok]
    if not len(v):
        raise ValueError("no scored pixels to fit a constant on")
    order = np.argsort(v, kind="stable")
    v, cw = v[order], np.cumsum(w[order])
    return float(v[int(np.searchsorted(cw, 0.5 * cw[-1]))])


# ------------------------------------------------------------------------------------------ accumulator
@dataclass
class _Series:
    blocks: list[str] = field(default_factory=list)
    counts: list[float] = field(default_factory=list)
    errors: dict[str, list[float]] = field(default_factory=dict)
    track: dict[str, list[tuple[int, int, int, int]]] = field(default_factory=dict)


class EvidenceAccumulator:
    """Per-frame pixel sums of every model (network, baselines, ceiling) per group, in frame order.

    ``add`` is called once per frame and pixel set with the groups that share it (e.g. the own-frame overall, run,
    speed and curvature groups); ``summary`` turns a group into scores, skill, intervals and false-track figures.
    """

    def __init__(self, block: int = BOOTSTRAP_BLOCK, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> None:
        if block < 1 or reps < 1:
            raise ValueError(f"bootstrap block {block} and reps {reps} must be positive")
        self.block, self.reps, self.seed = block, reps, seed
        self.series: dict[str, _Series] = {}

    def add(self, groups: Sequence[str], unit: str, count: int, errors: Mapping[str, float],
            track: Mapping[str, tuple[int, int, int, int]] | None = None) -> None:
        """One frame: ``unit`` (its run: blocks never span two), mask ``count``, ``errors`` {model: L1 sum},
        ``track`` {model: drivable_counts(...)} (optional)."""
        for g in groups:
            s = self.series.setdefault(g, _Series())
            s.blocks.append(unit)
            s.counts.append(float(count))
            for name, e in errors.items():
                s.errors.setdefault(name, []).append(float(e))
            for name, c in (track or {}).items():
                s.track.setdefault(name, []).append(c)

    def groups(self, prefix: str = "") -> list[str]:
        return sorted(g for g in self.series if g.startswith(prefix))

    def _block_ids(self, s: _Series) -> np.ndarray:
        ids = np.zeros(len(s.blocks), np.int64)
        nxt, pos, last = -1, 0, None
        for i, unit in enumerate(s.blocks):
            if unit != last or pos == self.block:
                nxt, pos, last = nxt + 1, 0, unit
            ids[i] = nxt
            pos += 1
        return ids

    def _resample(self, s: _Series, columns: np.ndarray) -> np.ndarray:
        """(reps, k) sums of ``columns`` (frames, k) over block-bootstrap draws of the frames; NaN (no interval)
        with fewer than :data:`MIN_BLOCKS` blocks."""
        ids = self._block_ids(s)
        n_blocks = int(ids.max()) + 1
        if n_blocks < MIN_BLOCKS:
            return np.full((self.reps, columns.shape[1]), np.nan)
        per_block = np.zeros((n_blocks, columns.shape[1]))
        np.add.at(per_block, ids, columns)
        rng = np.random.default_rng(self.seed)
        draws = rng.integers(0, n_blocks, size=(self.reps, n_blocks))
        weights = np.zeros((self.reps, n_blocks))
        np.add.at(weights, (np.repeat(np.arange(self.reps), n_blocks), draws.ravel()), 1.0)
        return weights @ per_block

    def summary(self, group: str, network: str = "network", constant: str = "constant",
                per_pixel: str = "per_pixel", ceiling: str = "ceiling") -> dict[str, Any] | None:
        """Scores, baselines, skill, ceiling, intervals and false track of ``group``; None when it has no pixels."""
        s = self.series.get(group)
        if s is None or sum(s.counts) == 0:
            return None
        names = [m for m in (network, constant, per_pixel, ceiling) if m in s.errors]
        cols = np.column_stack([np.asarray(s.counts)] + [np.asarray(s.errors[m]) for m in names])
        point = cols.sum(axis=0)
        boot = self._resample(s, cols)
        score = {m: float(1.0 - point[1 + i] / point[0]) for i, m in enumerate(names)}
        with np.errstate(divide="ignore", invalid="ignore"):
            boot_score = {m: 1.0 - boot[:, 1 + i] / boot[:, 0] for i, m in enumerate(names)}
        out: dict[str, Any] = {"score": score.get(network), "frames": len(s.counts), "pixels": int(point[0]),
                               "blocks": int(self._block_ids(s).max()) + 1}
        out["interval"] = _interval(boot_score[network]) if network in boot_score else None
        out["constant"] = score.get(constant)
        out["per_pixel"] = score.get(per_pixel)
        floors = [m for m in (constant, per_pixel) if m in score]
        base = max(floors, key=lambda m: score[m]) if floors else None
        out["baseline"] = base and ("constant" if base == constant else "per_pixel")
        out["ceiling"] = score.get(ceiling)
        if base is not None and network in score:
            out["skill"] = skill(score[network], score[base])
            out["skill_interval"] = _interval(skill(boot_score[network], boot_score[base]))
            if ceiling in score:
                out["ceiling_skill"] = skill(score[ceiling], score[base])
                gain = score[ceiling] - score[base]
                out["share_of_ceiling"] = (score[network] - score[base]) / gain if gain > 0 else None
                with np.errstate(divide="ignore", invalid="ignore"):
                    boot_gain = boot_score[ceiling] - boot_score[base]
                    out["share_of_ceiling_interval"] = _interval(np.where(
                        boot_gain > 0, (boot_score[network] - boot_score[base]) / boot_gain, np.nan)) \
                        if gain > 0 else None
        if ceiling in score and network in score:
            out["gap_to_ceiling"] = score[ceiling] - score[network]
            out["gap_to_ceiling_interval"] = _interval(boot_score[ceiling] - boot_score[network])
        if s.track:
            out["false_track"] = self._false_track(s, network, per_pixel, ceiling)
        return out

    def _false_track(self, s: _Series, network: str, per_pixel: str, ceiling: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for m, key in ((network, ""), (per_pixel, "per_pixel_"), (ceiling, "ceiling_")):
            if m not in s.track:
                continue
            cols = np.asarray(s.track[m], np.float64).reshape(-1, 4)
            iou, rate = iou_and_false_rate(*cols.sum(axis=0))
            out[f"{key}iou"] = None if iou is None else float(iou)
            out[f"{key}false_drivable"] = None if rate is None else float(rate)
            if m == network:
                boot = self._resample(s, cols)
                with np.errstate(divide="ignore", invalid="ignore"):
                    out["iou_interval"] = _interval(boot[:, 0] / (boot[:, 0] + boot[:, 1] + boot[:, 2]))
                    out["false_drivable_interval"] = _interval(boot[:, 1] / boot[:, 3])
        return out


def skill(score: Any, baseline: Any) -> Any:
    """(score − baseline) / (1 − baseline): 0 at the floor, 1 for the truth. Floats give a float (None when the
    baseline is perfect), arrays an array."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (np.asarray(score, np.float64) - baseline) / (1.0 - np.asarray(baseline, np.float64))
    if np.ndim(r):
        return r
    return float(r) if np.isfinite(r) else None


def _interval(samples: np.ndarray) -> list[float] | None:
    x = np.asarray(samples, np.float64)
    x = x[np.isfinite(x)]
    if not len(x):
        return None
    lo, hi = np.percentile(x, [2.5, 97.5])
    return [float(lo), float(hi)]


def bootstrap_mean_interval(values: np.ndarray, units: Sequence[str] | None = None, block: int = BOOTSTRAP_BLOCK,
                            reps: int = BOOTSTRAP_REPS, seed: int = 0) -> list[float] | None:
    """95 % block-bootstrap interval of the mean of per-frame ``values`` (one pixel each): a check of the method."""
    acc = EvidenceAccumulator(block, reps, seed)
    v = np.asarray(values, np.float64)
    for i, x in enumerate(v):
        acc.add(["g"], units[i] if units is not None else "u", 1, {"network": 1.0 - x})
    out = acc.summary("g")
    return out["interval"] if out else None
