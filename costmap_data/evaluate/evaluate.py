"""``costmap-data evaluate``: score a trained run on the labelled data as the paper does, and explain it.

Writes ``RUN/eval/`` (or ``--out``): ``scores.json`` (overall paper score, per run, by speed, by curvature, by
distance ahead; for image-plane runs also the score after projecting the prediction into the top-down frame and
the fraction of the top-down track it covers), figures (best/median/worst grids, reprojection comparison,
ablation sensitivity maps) and ``report.md`` / ``report.html``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from costmap_data.config import StageConfig
from costmap_data.errors import EvaluateError, InputError

Progress = Callable[[int, int], None]


class EvaluateConfig(StageConfig):
    """Settings of one evaluation."""

    split: str = Field("test", description="manifest split to score: test or train")
    ablation: bool = Field(False, description="run the occlusion ablation study")
    boxes: list[int] = Field([6, 10, 20], description="ablation box sizes, pixels of the network input")
    ablation_frames: int = Field(3, ge=1, description="frames (evenly spaced in score rank) to ablate")
    batch_size: int = Field(16, ge=1, description="frames per forward pass")
    device: str = Field("auto", description="auto, cpu or cuda")
    max_frames: int | None = Field(None, ge=1, description="score at most this many frames (evenly spaced)")


@dataclass
class FrameRef:
    """Where one scored frame lives, and its score."""

    path: Path
    index: int
    run: str
    score: float


@dataclass
class EvaluateResult:
    """Paths of what was written and the headline numbers."""

    out_dir: Path
    scores: dict[str, Any]
    figures: list[Path] = field(default_factory=list)
    skipped: bool = False
    """True when the same checkpoint, data and config were already evaluated into ``out_dir`` (a no-op)."""


def _frame_refs(data_dir: Path, manifest: Any, split: str) -> list[tuple[str, Path, int]]:
    from costmap_data.shards.reader import open_shard

    runs = manifest.splits.get(split)
    if not runs:
        raise EvaluateError(f"the manifest has no {split!r} runs", path=data_dir / "manifest.json",
                            hint="label more than one run, or pass --split train")
    refs: list[tuple[str, Path, int]] = []
    for run in runs:
        for rel in manifest.runs[run]["shards"]:
            path = data_dir / rel
            if not path.is_file():
                raise InputError("shard listed in the manifest is missing", path=path,
                                 hint="re-run `costmap-data label`")
            with open_shard(path, "costmap-data/labeled") as shard:
                refs.extend((run, path, i) for i in range(shard.frames))
    return refs


def frame_pose(shard: Any, i: int) -> np.ndarray:
    """``map_T_base`` (4, 4) of frame ``i`` of a labelled shard."""
    from costmap_data.geometry.rotations import pose_matrix

    return pose_matrix(shard["position"][i], shard["quaternion"][i])


def evaluate(run_dir: Path, data_dir: Path, config: EvaluateConfig, out_dir: Path | None = None,
             progress: Progress | None = None) -> EvaluateResult:
    """Score the run in ``run_dir`` on ``data_dir``'s split; see the module docstring."""
    from costmap_data.evaluate.ablation import occlusion_sensitivity
    from costmap_data.evaluate.report import write_report
    from costmap_data.evaluate.score import (
        ScoreAccumulator,
        curvature_bin,
        distance_rows,
        frame_errors,
        speed_bin,
    )
    from costmap_data.geometry.reproject import Reprojector
    from costmap_data.geometry.topdown import TopdownGrid
    from costmap_data.inference import Predictor
    from costmap_data.label.manifest import read_manifest
    from costmap_data.shards.reader import open_shard

    if not (Path(run_dir) / "config.json").is_file():
        raise EvaluateError("no config.json: not a training run", path=run_dir,
                            hint="pass the --out folder of `costmap-data train`")
    predictor = Predictor.load(run_dir, config.device)
    target = predictor.target
    manifest = read_manifest(data_dir)
    refs = _frame_refs(data_dir, manifest, config.split)
    if config.max_frames is not None and len(refs) > config.max_frames:
        pick = np.unique(np.linspace(0, len(refs) - 1, config.max_frames).astype(int))
        refs = [refs[k] for k in pick]
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "eval"
    out.mkdir(parents=True, exist_ok=True)
    from costmap_data.stage import StageRun

    checkpoints = sorted((Path(run_dir) / "checkpoints").glob("*.pt"))
    shards = sorted({path for _, path, _ in refs})
    record = StageRun(out, "evaluate", config, [*checkpoints, Path(data_dir) / "manifest.json", *shards])
    if record.up_to_date and (out / "scores.json").is_file():
        return EvaluateResult(out, load_scores(out / "scores.json"), sorted(out.glob("*.png")), skipped=True)
    record.begin()

    acc = ScoreAccumulator()
    frames: list[FrameRef] = []
    reprojector: Reprojector | None = None
    by_file: dict[Path, list[tuple[str, int]]] = {}
    for run, path, i in refs:
        by_file.setdefault(path, []).append((run, i))
    done = 0
    for path, items in by_file.items():
        with open_shard(path, "costmap-data/labeled") as shard:
            attrs = shard.attrs
            if reprojector is None:
                td_w, td_h = (int(v) for v in attrs["td_size"])
                grid = TopdownGrid(td_w, td_h, float(attrs["td_resolution"]))
                rows = distance_rows(td_h, grid.resolution)
                reprojector = Reprojector(grid, np.asarray(attrs["camera_K"]), np.asarray(attrs["camera_D"]),
                                          tuple(int(v) for v in attrs["input_size"]),  # type: ignore[arg-type]
                                          tuple(int(v) for v in attrs["output_size"]))  # type: ignore[arg-type]
            for start in range(0, len(items), config.batch_size):
                chunk = items[start:start + config.batch_size]
                idx = [i for _, i in chunk]
                images = [np.asarray(shard["image"][i], np.uint8) for i in idx]
                pred = predictor.predict_encoded(images)
                truth = np.stack([shard[target][i] for i in idx]).astype(np.float32)
                mask = np.stack([shard[f"{target}_score_mask"][i] for i in idx]).astype(bool)
                sums, counts = frame_errors(pred, truth, mask)
                vel = np.stack([shard["velocity_body"][i] for i in idx])
                yaw_rate = np.array([shard["yaw_rate"][i] for i in idx])
                td_truth = np.stack([shard["topdown"][i] for i in idx]).astype(np.float32)
                td_mask = np.stack([shard["topdown_score_mask"][i] for i in idx]).astype(bool)
                for k, (run, i) in enumerate(chunk):
                    s, n = float(sums[k]), int(counts[k])
                    acc.add("overall", s, n)
                    acc.add(f"run:{run}", s, n)
                    acc.add(f"speed:{speed_bin(float(vel[k, 0]))}", s, n)
                    acc.add(f"curvature:{curvature_bin(float(vel[k, 0]), float(yaw_rate[k]))}", s, n)
                    frames.append(FrameRef(path, i, run, 1.0 - s / n if n else float("nan")))
                    # Compare on the same top-down map in front of the car, inside and beyond the FOV.
                    if target == "imageplane":
                        td_pred, covered = reprojector.project(pred[k], shard["img_H_map"][i], frame_pose(shard, i))
                    else:
                        td_pred = pred[k]
                        _, covered = reprojector.project(np.ones_like(pred[k]), shard["img_H_map"][i],
                                                         frame_pose(shard, i))
                    err = np.abs(np.clip(td_pred, 0, 1) - td_truth[k])
                    m = td_mask[k]
                    acc.add("topdown_frame:all", float(err[m].sum()), int(m.sum()))
                    acc.add("topdown_frame:in_fov", float(err[m & covered].sum()), int((m & covered).sum()))
                    # Stored as an 'error' of 1 per uncovered pixel, so its score is the covered fraction.
                    acc.add("coverage", float((m & ~covered).sum()), int(m.sum()))
                    if target == "topdown":
                        acc.add("topdown_frame:beyond_fov", float(err[m & ~covered].sum()),
                                int((m & ~covered).sum()))
                    for name, sl in rows.items():
                        mm = m[sl]
                        acc.add(f"distance:{name}", float(err[sl][mm].sum()), int(mm.sum()))
                done += len(chunk)
                if progress is not None:
                    progress(done, len(refs))
    if not frames or acc.counts.get("overall", 0) == 0:
        raise EvaluateError(f"no track pixels in the {config.split!r} split to score", path=data_dir)

    scores: dict[str, Any] = {
        "target": target,
        "preset": predictor.preset,
        "split": config.split,
        "frames": len(frames),
        "score": acc.score("overall"),
        "per_run": acc.scores("run:"),
        "by_speed": acc.scores("speed:"),
        "by_curvature": acc.scores("curvature:"),
        "topdown_frame": {
            "score_all_track": acc.score("topdown_frame:all"),
            "score_in_camera_fov": acc.score("topdown_frame:in_fov"),
            "score_beyond_camera_fov": acc.score("topdown_frame:beyond_fov") if target == "topdown" else None,
            "coverage_of_track": acc.score("coverage"),
            "by_distance_ahead": acc.scores("distance:"),
            "note": "both networks scored on the same top-down map in front of the car; an image-plane "
                    "prediction is projected there through img_H_map and is white beyond the camera's field "
                    "of view. coverage_of_track = share of the top-down track pixels inside that field of "
                    "view: all an image-plane network can ever see (the top-down network predicts them all)",
        },
        "run_dir": str(run_dir),
        "data_dir": str(data_dir),
    }
    order = sorted((f for f in frames if np.isfinite(f.score)), key=lambda f: f.score)
    picks = {"worst": order[0], "median": order[len(order) // 2], "best": order[-1]}
    from costmap_data.evaluate.panels import ablation_figure, frame_grid, reprojection_figure

    figures = [frame_grid(out / "frames.png", predictor, picks, reprojector)]
    figures.append(reprojection_figure(out / "reprojection.png", predictor, picks["median"], reprojector))
    if config.ablation:
        chosen = [order[int(k)] for k in np.linspace(0, len(order) - 1, config.ablation_frames)]
        abl: dict[str, Any] = {}
        for n, ref in enumerate(chosen):
            with open_shard(ref.path, "costmap-data/labeled") as shard:
                img = np.asarray(shard["image"][ref.index], np.uint8)
                x = predictor.normalise_encoded([img])[0]
                truth = shard[target][ref.index].astype(np.float32)
                mask = shard[f"{target}_score_mask"][ref.index].astype(bool)
            sens = [occlusion_sensitivity(predictor.forward_normalised, x, truth, mask, b) for b in config.boxes]
            figures.append(ablation_figure(out / f"ablation_{n}.png", predictor, img, sens))
            abl[f"{ref.run}#{ref.index}"] = {
                str(s.box): {"base_error": s.base_error, "max_increase": float(s.error_increase.max())}
                for s in sens}
        scores["ablation"] = abl
    from costmap_data.io import atomic_write_json

    atomic_write_json(out / "scores.json", scores)
    config.save(out / "eval_config.json")
    write_report(out, scores, figures)
    record.complete({"score": scores["score"], "frames": scores["frames"]})
    return EvaluateResult(out_dir=out, scores=scores, figures=figures)


def load_scores(run_dir: Path) -> dict[str, Any]:
    """Read ``RUN/eval/scores.json`` (or a scores.json path) with a clear error when absent."""
    path = Path(run_dir)
    path = path if path.suffix == ".json" else path / "eval" / "scores.json"
    if not path.is_file():
        raise EvaluateError("no scores.json", path=path, hint="run `costmap-data evaluate RUN --data DATA` first")
    return json.loads(path.read_text(encoding="utf-8"))
