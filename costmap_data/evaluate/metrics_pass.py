"""The evidence half of ``evaluate``: baselines fitted on the train split, and every score family's floor, ceiling,
skill, false track and interval (definitions in :mod:`costmap_data.evaluate.metrics`).

:func:`fit_baselines` reads the train split's targets once per data folder (both targets: the own frame of either
network and the shared top-down map) and caches them in the eval folder (``baselines.npz``, keyed by the
manifest's sha256). :class:`EvidencePass` takes each scored frame from the scoring pass and adds the network's,
the baselines' and the ceiling's pixel sums to the groups of every family; :meth:`EvidencePass.to_json` is
``scores.json``'s ``evidence`` entry.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.evaluate.metrics import (
    BOOTSTRAP_BLOCK,
    BOOTSTRAP_REPS,
    FALSE_TRACK_RANGE_M,
    EvidenceAccumulator,
    TargetHistogram,
    native_roundtrip,
)

TARGETS = ("topdown", "imageplane")
CACHE = "baselines.npz"
CACHE_VERSION = 1
Project = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""An image-plane map (output size) -> (top-down map, covered mask) of the current frame."""


@dataclass
class Baselines:
    """Per target: the best constant and the per-pixel median of the train split's scored targets."""

    constant: dict[str, float]
    per_pixel: dict[str, np.ndarray]
    pixels: dict[str, int]
    train_runs: list[str]
    manifest_sha256: str

    def to_json(self) -> dict[str, Any]:
        return {"fitted_on": "train", "train_runs": self.train_runs, "constant": self.constant,
                "train_pixels": self.pixels,
                "per_pixel": "median of the train split's scored targets at each pixel (the constant where a "
                             "pixel is never scored)"}


def _load_cache(path: Path, sha: str) -> Baselines | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("version") != CACHE_VERSION or meta.get("manifest_sha256") != sha:
                return None
            per_pixel = {t: np.asarray(z[f"per_pixel_{t}"]) for t in meta["constant"]}
    except (OSError, ValueError, KeyError):
        return None
    return Baselines(meta["constant"], per_pixel, meta["pixels"], meta["train_runs"], sha)


def fit_baselines(data_dir: Path, cache_dir: Path | None = None) -> Baselines:
    """Fit both targets' baselines on ``data_dir``'s train split (or read them from ``cache_dir/baselines.npz``)."""
    from costmap_data.io import atomic_path, sha256_file
    from costmap_data.label.dataset import open_labeled, split_frames
    from costmap_data.label.manifest import read_manifest

    manifest = read_manifest(data_dir)
    sha = sha256_file(manifest.path)
    cache = Path(cache_dir) / CACHE if cache_dir is not None else None
    if cache is not None and (hit := _load_cache(cache, sha)) is not None:
        return hit
    refs = split_frames(manifest, "train")
    by_file: dict[Path, list[int]] = {}
    for ref in refs:
        by_file.setdefault(ref.path, []).append(ref.index)
    hists: dict[str, TargetHistogram] = {}
    for path, rows in by_file.items():
        with open_labeled(path) as shard:
            for start in range(0, len(rows), 256):
                chunk = rows[start:start + 256]
                for t in TARGETS:
                    truth = shard.targets(t, chunk)
                    hists.setdefault(t, TargetHistogram(truth.shape[1:])).add(truth, shard.score_masks(t, chunk))
    if not hists or not all(h.pixels for h in hists.values()):
        from costmap_data.errors import EvaluateError

        raise EvaluateError("the train split has no scored pixels to fit the baselines on", path=manifest.path,
                            hint="label runs into the train split")
    out = Baselines({t: h.constant() for t, h in hists.items()}, {t: h.per_pixel_median() for t, h in hists.items()},
                    {t: h.pixels for t, h in hists.items()}, list(manifest.splits.get("train", [])), sha)
    if cache is not None:
        meta = {"version": CACHE_VERSION, "manifest_sha256": sha, "constant": out.constant, "pixels": out.pixels,
                "train_runs": out.train_runs}
        with atomic_path(cache) as tmp, open(tmp, "wb") as fh:
            arrays: dict[str, Any] = {f"per_pixel_{t}": v for t, v in out.per_pixel.items()}
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    return out


def checkpoint_provenance(run_dir: Path, split: str) -> dict[str, Any]:
    """Which split chose the scored ``best.pt`` (from ``RUN/train_result.json``), and whether it is the scored one."""
    path = Path(run_dir) / "train_result.json"
    result = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    chosen = result.get("best_chosen_on")
    if chosen is None:
        chosen = "test (trained before the val split existed)" if result else "unknown (no train_result.json)"
    flatters = not str(chosen).startswith(("val", "last")) and split == "test"
    return {"best_step": result.get("best_step"), "chosen_on": chosen, "val_runs": result.get("val_runs"),
            "chosen_on_the_scored_split": flatters}


def near_rows(height: int, resolution: float) -> slice:
    """Rows of a top-down grid (bottom row = vehicle) within :data:`FALSE_TRACK_RANGE_M` ahead."""
    lo, hi = FALSE_TRACK_RANGE_M
    return slice(max(height - int(np.ceil(hi / resolution - 1e-9)), 0), height - int(np.ceil(lo / resolution)))


IMAGEPLANE_DISTANCE_BINS_M = (0.0, 4.0, 8.0, 12.8, float("inf"))
"""Forward distance (m, base_link x) of the ground an image-plane pixel sees: the own-frame distance breakdown."""


class ImageplaneGround:
    """Forward distance of the ground point each image-plane target pixel sees, through the frame's ``img_H_base``.

    Output pixel centres go to input pixels (the inverse of :class:`~costmap_data.geometry.reproject.Reprojector`'s
    scaling), are undistorted exactly (``cv2.undistortPoints``, plumb_bob), and ``img_H_base``⁻¹ takes them to the
    ground; pixels whose ray misses the ground ahead are NaN.
    """

    def __init__(self, K: np.ndarray, D: np.ndarray, input_size: tuple[int, int], output_size: tuple[int, int]) -> None:
        import cv2

        ow, oh = output_size
        sx, sy = ow / input_size[0], oh / input_size[1]
        vv, uu = np.mgrid[0:oh, 0:ow].astype(np.float64)
        pts = np.stack([(uu + 0.5) / sx - 0.5, (vv + 0.5) / sy - 0.5], -1).reshape(-1, 1, 2)
        K = np.asarray(K, np.float64)
        und = cv2.undistortPoints(pts, K, np.asarray(D, np.float64), P=K).reshape(-1, 2)
        self.pixels = np.vstack([und.T, np.ones(len(und))])
        self.shape = (oh, ow)
        self._last: tuple[bytes, np.ndarray] | None = None

    def forward_m(self, img_H_base: np.ndarray) -> np.ndarray:
        """(H, W) forward distance in metres (NaN: no ground ahead); the last result is reused for the same H (the
        labeller's ``img_H_base`` is the same for every frame of a rig)."""
        key = np.asarray(img_H_base, np.float64).tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        g = np.linalg.inv(np.asarray(img_H_base, np.float64)) @ self.pixels
        # img_H_base is kept unnormalised with w = depth, so g = (X, Y, 1) / w: the ray meets the ground in front
        # of the camera where g[2] > 0 (the sky's rays meet it behind).
        front = g[2] > 1e-12
        x = np.where(front, g[0] / np.where(front, g[2], 1.0), np.nan)
        out = np.where(front & (x > 0), x, np.nan).reshape(self.shape)
        self._last = (key, out)
        return out


def distance_label(lo: float, hi: float) -> str:
    return f">{lo:g} m" if np.isinf(hi) else f"{lo:g}-{hi:g} m"


class _Frame:
    """One frame's absolute errors and drivable masks of every model, summed over any pixel set."""

    def __init__(self, preds: Mapping[str, np.ndarray], truth: np.ndarray, threshold: float) -> None:
        t = np.clip(np.asarray(truth, np.float32), 0.0, 1.0)
        self.err = {n: np.abs(np.clip(np.asarray(p, np.float32), 0.0, 1.0) - t) for n, p in preds.items()}
        self.drivable = {n: np.asarray(p) < threshold for n, p in preds.items()}
        self.true_drivable = np.asarray(truth) < threshold

    def errors(self, mask: np.ndarray) -> tuple[dict[str, float], int]:
        """({model: Σ|error| over mask}, mask pixel count): :func:`metrics.l1_sum` for every model at once."""
        return {n: float(e[mask].sum(dtype=np.float64)) for n, e in self.err.items()}, int(np.count_nonzero(mask))

    def track(self, known: np.ndarray) -> dict[str, tuple[int, int, int, int]]:
        """{model: :func:`metrics.drivable_counts`} over ``known``."""
        pos = self.true_drivable & known
        neg = ~self.true_drivable & known
        n_pos, n_neg = int(np.count_nonzero(pos)), int(np.count_nonzero(neg))
        out = {}
        for n, d in self.drivable.items():
            tp = int(np.count_nonzero(d & pos))
            out[n] = (tp, int(np.count_nonzero(d & neg)), n_pos - tp, n_neg)
        return out


class EvidencePass:
    """Accumulates, frame by frame, what :func:`EvidenceAccumulator.summary` needs for every score family."""

    def __init__(self, target: str, baselines: Baselines, native_size: tuple[int, int], threshold: float,
                 block: int = BOOTSTRAP_BLOCK, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> None:
        self.target = target
        self.baselines = baselines
        self.native_size = native_size
        self.threshold = threshold
        self.distance_rows: dict[str, slice] = {}
        self.ground: ImageplaneGround | None = None
        self.near = slice(0, 0)
        self.acc = EvidenceAccumulator(block, reps, seed)

    def set_camera(self, K: np.ndarray | None, D: np.ndarray | None, input_size: tuple[int, int],
                   output_size: tuple[int, int]) -> None:
        """The labelled camera: image-plane pixels get the distance of the ground they see (own-frame bins)."""
        if K is not None and D is not None:
            self.ground = ImageplaneGround(K, D, input_size, output_size)

    def set_grid(self, distance_rows: Mapping[str, slice], height: int, resolution: float) -> None:
        """The top-down grid's distance bins and height / resolution (from the first shard's attributes)."""
        self.distance_rows = dict(distance_rows)
        self.near = near_rows(height, resolution)

    def _ceiling(self, truth: np.ndarray) -> np.ndarray | None:
        try:
            return native_roundtrip(truth, self.native_size)
        except ValueError:  # not an integer multiple of the native output: no ceiling to state
            return None

    def _models(self, target: str, ceiling: np.ndarray | None, shape: tuple[int, int]) -> dict[str, np.ndarray]:
        models = {"constant": np.full(shape, self.baselines.constant[target], np.float32),
                  "per_pixel": self.baselines.per_pixel[target]}
        if ceiling is not None:
            models["ceiling"] = ceiling
        return models

    def _add(self, groups: list[str], run: str, frame: _Frame, mask: np.ndarray, known: np.ndarray | None = None
             ) -> None:
        errors, count = frame.errors(mask)
        self.acc.add(groups, run, count, errors, frame.track(known) if known is not None else None)

    def add_frame(self, run: str, speed: str, curvature: str, pred: np.ndarray, truth: np.ndarray,
                  mask: np.ndarray, td_pred: np.ndarray, covered: np.ndarray, td_truth: np.ndarray,
                  td_mask: np.ndarray, td_known: np.ndarray, project: Project | None = None,
                  ground_m: np.ndarray | None = None) -> None:
        """One scored frame: its own-frame prediction/truth/mask, and the same on the top-down map (``td_pred`` is
        the image-plane prediction projected there; ``covered`` the camera's field of view; ``project`` projects
        an image-plane map of this frame, for the image-plane ceiling)."""
        keys = [f"run:{run}", f"speed:{speed}", f"curvature:{curvature}"]
        own_ceiling = self._ceiling(truth)
        own = _Frame({"network": pred, **self._models(self.target, own_ceiling, truth.shape)}, truth,
                     self.threshold)
        self._add(["own:overall", *(f"own:{k}" for k in keys)], run, own, np.asarray(mask, bool))
        if ground_m is not None:  # an image-plane target: its pixels by the distance of the ground they see
            edges = IMAGEPLANE_DISTANCE_BINS_M
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                band = (ground_m >= lo) & (ground_m < hi)
                self._add([f"own:distance:{distance_label(lo, hi)}"], run, own, np.asarray(mask, bool) & band)
        if self.target == "topdown":
            td_ceiling = own_ceiling
        else:
            td_ceiling = project(own_ceiling)[0] if project is not None and own_ceiling is not None else None
        td = _Frame({"network": td_pred, **self._models("topdown", td_ceiling, td_truth.shape)}, td_truth,
                    self.threshold)
        m = np.asarray(td_mask, bool)
        all_known = np.asarray(td_known, bool)
        known = np.zeros_like(m)
        known[self.near] = all_known[self.near]
        cov = np.asarray(covered, bool)
        self._add(["td:all", *(f"td:{k}" for k in keys)], run, td, m, known)
        self._add(["td:in_fov"], run, td, m & cov, known & cov)
        self._add(["td:beyond_fov"], run, td, m & ~cov, known & ~cov)
        for name, sl in self.distance_rows.items():
            band = np.zeros_like(m)
            band[sl] = True
            self._add([f"td:distance:{name}"], run, td, m & band, all_known & band)

    def _family(self, prefix: str) -> dict[str, Any]:
        return {g[len(prefix):]: self.acc.summary(g) for g in self.acc.groups(prefix)}

    def to_json(self) -> dict[str, Any]:
        """``scores.json``'s ``evidence``: the settings, the baselines, and every family's figures."""
        lo, hi = FALSE_TRACK_RANGE_M
        own = {"overall": self.acc.summary("own:overall"), "per_run": self._family("own:run:"),
               "by_speed": self._family("own:speed:"), "by_curvature": self._family("own:curvature:"),
               "by_distance_ahead": self._family("own:distance:")}
        td = {"all_track": self.acc.summary("td:all"), "in_camera_fov": self.acc.summary("td:in_fov"),
              "beyond_camera_fov": self.acc.summary("td:beyond_fov"),
              "by_distance_ahead": self._family("td:distance:"), "per_run": self._family("td:run:"),
              "by_speed": self._family("td:speed:"), "by_curvature": self._family("td:curvature:")}
        return {
            "bootstrap": {"block_frames": self.acc.block, "reps": self.acc.reps, "seed": self.acc.seed,
                          "interval": "95 % percentile, blocks of consecutive scored frames within a run"},
            "false_track": {"crash_threshold": self.threshold, "range_m": [lo, hi],
                            "drivable": "cost below the crash threshold, over known pixels "
                                        f"{lo:g}-{hi:g} m ahead on the top-down map (each distance bin: its rows)"},
            "ceiling": "the truth through the network's representation: down-sampled to the native output "
                       f"{self.native_size[0]}x{self.native_size[1]} and back up; an image-plane one also "
                       "projected to the top-down map",
            "skill": "(score - baseline) / (1 - baseline), baseline the stronger of constant and per_pixel",
            "baselines": self.baselines.to_json(),
            "own_frame": own,
            "topdown_frame": td,
        }
