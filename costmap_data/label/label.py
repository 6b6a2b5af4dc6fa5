"""The labelling stage: ``DATA/synced`` + ``DATA/raw`` + survey + rig -> ``DATA/labeled`` + ``DATA/manifest.json``.

Everything that can be wrong with the inputs (camera file, extrinsics, survey without overlap, image size) is
checked for every run before any shard is written. Each run is labelled into a temporary folder that replaces
``DATA/labeled/<run>`` only when complete, so an interrupted run never leaves shards that look finished; finished
runs are skipped on a re-run (stage runner) and a repeated run with the same inputs and config is a no-op.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import InputError, LabelError, StageFailed
from costmap_data.label.config import LabelConfig
from costmap_data.track.runsurvey import run_survey_path, survey_of

STAGE = "label"
Progress = Callable[[str, int, int], None]
"""Progress callback: (run, frames done, frames total)."""


@dataclass
class LabelInputs:
    """Resolved paths of everything the stage reads."""

    data_dir: Path
    survey: Path | None
    camera: Path
    extrinsics: Path


@dataclass
class RunPlan:
    """One run to label, as checked before any work."""

    run: str
    poses: Path
    raw_dir: Path
    usable: int
    frames: int
    date: str | None


@dataclass
class LabelResult:
    """What the stage did."""

    manifest: Path
    labelled: dict[str, int] = field(default_factory=dict)
    skipped_frames: dict[str, int] = field(default_factory=dict)
    up_to_date: list[str] = field(default_factory=list)
    no_op: bool = False


def _load_rig_and_survey(inputs: LabelInputs) -> tuple[Any, Any]:
    from costmap_data.geometry.rig import load_rig
    from costmap_data.track.runsurvey import RunSurveys

    rig = load_rig(inputs.camera, inputs.extrinsics)
    survey = RunSurveys(inputs.survey)  # one survey, or a folder of per-run surveys (synth --tracks random)
    return rig, survey


def plan_runs(inputs: LabelInputs, config: LabelConfig, rig: Any, survey: Any) -> list[RunPlan]:
    """Find the synced runs and check each against the camera and the survey; raise before any work."""
    from costmap_data.shards import layout
    from costmap_data.shards.reader import list_shards, open_shard

    synced = inputs.data_dir / "synced"
    runs = sorted(p.parent.name for p in synced.glob(f"*/{layout.POSES}"))
    if not runs:
        raise InputError("no synced runs (DATA/synced/<run>/poses.h5)", path=inputs.data_dir,
                         hint="run `costmap-data sync DATA --survey ...` first")
    plans: list[RunPlan] = []
    for run in runs:
        poses = synced / run / layout.POSES
        raw_dir = inputs.data_dir / "raw" / run
        raw_shards = list_shards(raw_dir, layout.FRAMES)
        if not raw_shards:
            raise InputError(f"run {run!r} has poses but no raw frames", path=raw_dir,
                             hint="re-run `costmap-data extract`")
        with open_shard(raw_shards[0], "costmap-data/raw-frames") as shard:
            width = int(shard["width"][0]) if shard.frames else rig.camera.width
            height = int(shard["height"][0]) if shard.frames else rig.camera.height
        if (width, height) != (rig.camera.width, rig.camera.height):
            raise LabelError(
                f"camera calibration is {rig.camera.width}x{rig.camera.height} but run {run!r} has "
                f"{width}x{height} images", path=inputs.camera,
                hint="pass the camera_info YAML calibrated at the logged image size")
        with open_shard(poses, "costmap-data/synced") as shard:
            usable = shard["usable"][:].astype(bool)
            position = shard["position"][:]
            first = int(shard["stamp_ns"][0]) if shard.frames else None
        frames = int(len(usable))
        run_survey = survey_of(survey, run)
        if usable.any():
            cost = run_survey.costmap.sample(position[usable, 0], position[usable, 1])
            on_map = float(np.mean(cost < 1.5))
        else:
            on_map = 0.0
        if usable.any() and on_map < config.min_overlap:
            centre = position[usable, :2].mean(0)
            xb, yb = run_survey.costmap.x_bounds, run_survey.costmap.y_bounds
            raise LabelError(
                f"only {on_map:.0%} of run {run!r}'s usable poses lie on the surveyed track (poses centred at "
                f"x={centre[0]:.1f}, y={centre[1]:.1f} m; survey covers x {xb[0]:.0f}..{xb[1]:.0f}, "
                f"y {yb[0]:.0f}..{yb[1]:.0f} m)", path=inputs.survey or Path("<builtin survey>"),
                hint="label with the survey of the place where the log was recorded, and sync with it too")
        plans.append(RunPlan(run, poses, raw_dir, int(usable.sum()), frames, _run_date(raw_dir, first)))
    return plans


def _run_date(raw_dir: Path, first_stamp_ns: int | None) -> str | None:
    from costmap_data.label.manifest import run_date

    report = raw_dir / "extract_report.json"
    if report.is_file():
        try:
            rng = json.loads(report.read_text(encoding="utf-8")).get("time_range_ns")
            if rng:
                return run_date(int(rng[0]))
        except (json.JSONDecodeError, ValueError, TypeError):
            pass  # fall back to the first pose stamp
    return run_date(first_stamp_ns)


class _RawFrames:
    """Random access to a run's raw frames by global frame index across its numbered shards."""

    def __init__(self, raw_dir: Path) -> None:
        from costmap_data.shards import layout
        from costmap_data.shards.reader import list_shards, open_shard

        self.shards = [open_shard(p, "costmap-data/raw-frames") for p in list_shards(raw_dir, layout.FRAMES)]
        self.starts = np.cumsum([0] + [s.frames for s in self.shards])

    def images(self, indices: Sequence[int]) -> list[bytes]:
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
            for p, data in zip(pos, got, strict=True):
                out[int(p)] = data
        return out

    def close(self) -> None:
        for s in self.shards:
            s.close()


def label_run(plan: RunPlan, inputs: LabelInputs, config: LabelConfig, out_dir: Path,
              progress: Progress | None = None, batch: int = 64, rig: Any = None,
              survey: Any = None) -> tuple[int, int]:
    """Label one run into ``out_dir`` (a fresh folder). Returns (frames labelled, frames skipped as unusable)."""
    from costmap_data.geometry.rotations import pose_matrix
    from costmap_data.label.masks import loss_mask, score_mask
    from costmap_data.label.targets import TargetBuilder
    from costmap_data.shards import layout
    from costmap_data.shards.reader import open_shard
    from costmap_data.shards.writer import InputRecord, ShardSetWriter

    if rig is None or survey is None:
        rig, survey = _load_rig_and_survey(inputs)
    survey = survey_of(survey, plan.run)
    survey_path = run_survey_path(inputs.survey, plan.run)
    builder = TargetBuilder(rig, survey.costmap, config)
    with open_shard(plan.poses, "costmap-data/synced") as shard:
        cols = {k: shard[k][:] for k in ("stamp_ns", "frame_index", "position", "quaternion", "rpy",
                                          "velocity_body", "yaw_rate", "gap_ns", "gps_status", "usable")}
    keep = np.flatnonzero(cols["usable"].astype(bool))
    poses = pose_matrix(cols["position"][keep], cols["quaternion"][keep])  # (N, 4, 4) map_T_base
    raw = _RawFrames(plan.raw_dir)
    records = [InputRecord.of(plan.poses)] + [InputRecord.of(s.path) for s in raw.shards]
    survey_record = [InputRecord.of(survey_path)] if survey_path is not None else []
    attrs = {
        "run": plan.run, "input_size": list(config.input_size), "output_size": list(config.output_size),
        "td_size": list(config.td_size), "td_resolution": config.td_resolution,
        "camera_K": np.asarray(builder.input_camera.K), "camera_D": np.asarray(rig.camera.D, np.float64),
        "camera_size": [rig.camera.width, rig.camera.height], "base_T_camera": np.asarray(rig.base_T_camera),
        "survey": str(survey_path) if survey_path is not None else "builtin",
    }
    try:
        with ShardSetWriter(out_dir, layout.SHARD, "costmap-data/labeled", config=config,
                            inputs=records + survey_record + [InputRecord.of(inputs.camera),
                                                              InputRecord.of(inputs.extrinsics)],
                            max_shard_bytes=config.max_shard_bytes, attrs=attrs) as writer:
            for start in range(0, len(keep), batch):
                sel = range(start, min(start + batch, len(keep)))
                frames: dict[str, list[Any]] = {}
                images = raw.images([int(cols["frame_index"][keep[j]]) for j in sel])
                for j, image in zip(sel, images, strict=True):
                    i = keep[j]
                    t = builder.build(poses[j])
                    td_score = score_mask(t.topdown, t.topdown_known)
                    ip_score = score_mask(t.imageplane, t.imageplane_known)
                    row = {
                        "stamp_ns": np.int64(cols["stamp_ns"][i]),
                        "frame_index": np.int64(cols["frame_index"][i]),
                        "image": image,
                        "topdown": t.topdown.astype(np.float16),
                        "topdown_loss_mask": loss_mask(td_score, config.loss_band_px),
                        "topdown_score_mask": td_score,
                        "topdown_known": t.topdown_known,
                        "imageplane": t.imageplane.astype(np.float16),
                        "imageplane_loss_mask": loss_mask(ip_score, config.loss_band_px),
                        "imageplane_score_mask": ip_score,
                        "imageplane_known": t.imageplane_known,
                        "img_H_map": t.img_H_map,
                        "img_H_base": t.img_H_base,
                        "position": cols["position"][i].astype(np.float64),
                        "quaternion": cols["quaternion"][i].astype(np.float64),
                        "rpy": cols["rpy"][i].astype(np.float64),
                        "velocity_body": cols["velocity_body"][i].astype(np.float64),
                        "yaw_rate": np.float64(cols["yaw_rate"][i]),
                        "gap_ns": np.int64(cols["gap_ns"][i]),
                        "gps_status": np.int8(cols["gps_status"][i]),
                    }
                    for k, v in row.items():
                        frames.setdefault(k, []).append(v)
                writer.append_batch({k: (v if k == "image" else np.stack(v)) for k, v in frames.items()})
                if progress is not None:
                    progress(plan.run, sel.stop, len(keep))
    finally:
        raw.close()
    return len(keep), plan.frames - len(keep)


def _label_run_into_place(plan: RunPlan, inputs: LabelInputs, config: LabelConfig, rig: Any, survey: Any,
                          progress: Progress | None = None) -> tuple[int, int]:
    """Label a run into a temporary folder and swap it in place of ``DATA/labeled/<run>`` when complete."""
    final = inputs.data_dir / "labeled" / plan.run
    tmp = inputs.data_dir / "labeled" / f".{plan.run}.partial"
    if tmp.exists():
        shutil.rmtree(tmp)
    counts = label_run(plan, inputs, config, tmp, progress, rig=rig, survey=survey)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return counts


def _training_images(data_dir: Path, runs: Sequence[str], config: LabelConfig) -> list[np.ndarray]:
    """Evenly spaced train-split images decoded at the input size, at most ``norm_max_frames`` of them."""
    from costmap_data.imaging import decode_image
    from costmap_data.shards import layout
    from costmap_data.shards.reader import list_shards, open_shard

    refs: list[tuple[Path, int]] = []
    for run in runs:
        for path in list_shards(data_dir / "labeled" / run, layout.SHARD):
            with open_shard(path, "costmap-data/labeled") as shard:
                refs.extend((path, i) for i in range(shard.frames))
    if not refs:
        return []
    pick = np.unique(np.linspace(0, len(refs) - 1, min(len(refs), config.norm_max_frames)).astype(int))
    images = []
    by_file: dict[Path, list[int]] = {}
    for k in pick:
        by_file.setdefault(refs[k][0], []).append(refs[k][1])
    for path, idx in by_file.items():
        with open_shard(path, "costmap-data/labeled") as shard:
            for i in idx:
                images.append(decode_image(shard.read("image", i), config.input_size))
    return images


def label(inputs: LabelInputs, config: LabelConfig, progress: Progress | None = None, *args: Any,
          allow_missing: bool = False, **kwargs: Any) -> LabelResult:
    """Run the labelling stage over every synced run of ``inputs.data_dir`` (see the module docstring).

    Extracted runs without complete synced output stop it with an :class:`InputError` listing them, unless
    ``allow_missing`` (then a warning); a second label run into the same ``DATA/labeled`` is refused
    (:func:`costmap_data.stage.output_lock`).
    """
    from costmap_data.label.missing import check_synced
    from costmap_data.stage import output_lock

    check_synced(inputs.data_dir, allow_missing=allow_missing)
    with output_lock(inputs.data_dir / "labeled", STAGE):
        return _label(inputs, config, progress, *args, **kwargs)


def _label(inputs: LabelInputs, config: LabelConfig, progress: Progress | None = None) -> LabelResult:
    """:func:`label` without its checks and lock."""
    from costmap_data.label.manifest import (
        MANIFEST,
        assign_split,
        normalization_stats,
        write_manifest,
    )
    from costmap_data.shards import layout
    from costmap_data.shards.reader import list_shards
    from costmap_data.stage import StageRun

    rig, survey = _load_rig_and_survey(inputs)
    plans = plan_runs(inputs, config, rig, survey)
    labeled = inputs.data_dir / "labeled"
    stage_inputs = [p.poses for p in plans] + [inputs.camera, inputs.extrinsics]
    if inputs.survey is not None:
        stage_inputs.append(inputs.survey)
    record = StageRun(labeled, STAGE, config, stage_inputs)
    manifest_path = inputs.data_dir / MANIFEST
    result = LabelResult(manifest=manifest_path)
    if record.up_to_date and manifest_path.is_file():
        result.no_op = True
        result.up_to_date = [p.run for p in plans]
        return result

    todo = [p for p in plans if not (record.item_done(p.run) and (labeled / p.run).is_dir())]
    result.up_to_date = [p.run for p in plans if p not in todo]
    failures: dict[str, str] = {}
    workers = config.workers or (os.cpu_count() or 1)
    if workers > 1 and len(todo) > 1:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=ctx) as pool:
            futures = {p.run: pool.submit(_label_run_into_place, p, inputs, config, rig, survey) for p in todo}
            for p in todo:
                try:
                    n, skipped = futures[p.run].result()
                except (LabelError, InputError) as err:
                    failures[p.run] = err.message
                    continue
                result.labelled[p.run], result.skipped_frames[p.run] = n, skipped
                record.mark_item(p.run, list_shards(labeled / p.run, layout.SHARD))
                if progress is not None:
                    progress(p.run, n, n)
    else:
        for p in todo:
            try:
                n, skipped = _label_run_into_place(p, inputs, config, rig, survey, progress)
            except (LabelError, InputError) as err:
                failures[p.run] = err.message
                continue
            result.labelled[p.run], result.skipped_frames[p.run] = n, skipped
            record.mark_item(p.run, list_shards(labeled / p.run, layout.SHARD))
    if failures:
        raise StageFailed(STAGE, failures)

    run_info: dict[str, dict[str, Any]] = {}
    for p in plans:
        shards = list_shards(labeled / p.run, layout.SHARD)
        run_info[p.run] = {
            "shards": [str(s.relative_to(inputs.data_dir)) for s in shards],
            "frames": p.usable, "skipped": p.frames - p.usable, "date": p.date,
        }
    split = assign_split({p.run: p.date for p in plans}, config)
    train_runs = [r for r, s in split.items() if s == "train"]
    norm = normalization_stats(_training_images(inputs.data_dir, train_runs, config))
    norm["input_size"] = list(config.input_size)
    write_manifest(inputs.data_dir, run_info, split, norm, config)
    config.save(labeled / "label_config.json")
    record.complete({"runs": len(plans), "frames": sum(p.usable for p in plans)})
    return result
