"""The labelling stage: ``DATA/synced`` + ``DATA/raw`` + survey + rig -> ``DATA/labeled`` + ``DATA/manifest.json``.

Everything that can be wrong with the inputs (camera file, extrinsics, survey without overlap, image size) is
checked for every run before any shard is written. Each run is labelled into a temporary folder that replaces
``DATA/labeled/<run>`` only when complete, so an interrupted run never leaves shards that look finished; finished
runs are skipped on a re-run (stage runner) and a repeated run with the same inputs and config is a no-op.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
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
    skip: frozenset[str] = frozenset()
    """Runs left out although ``synced/<run>/poses.h5`` exists (their sync is not complete: ``allow_missing``)."""
    truth: Path | None = None
    """A synth world's ``truth/`` folder: report the per-frame label error it records (``label/truth_error.py``)."""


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
    label_error: list[Any] = field(default_factory=list)
    """Per-run :class:`~costmap_data.label.truth_error.LabelError` when the inputs name a truth folder."""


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
    runs = sorted(p.parent.name for p in synced.glob(f"*/{layout.POSES}") if p.parent.name not in inputs.skip)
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


def run_setup(plan: RunPlan, inputs: LabelInputs, config: LabelConfig, rig: Any, survey: Any) -> Any:
    """What every chunk of ``plan``'s run shares (:class:`~costmap_data.label.chunks.RunSetup`); hashes the inputs."""
    from costmap_data.label.chunks import RunSetup
    from costmap_data.paths import portable, portable_records
    from costmap_data.shards import layout
    from costmap_data.shards.reader import list_shards
    from costmap_data.shards.writer import InputRecord

    survey = survey_of(survey, plan.run)
    survey_path = run_survey_path(inputs.survey, plan.run)
    raw_shards = list_shards(plan.raw_dir, layout.FRAMES)
    records = [InputRecord.of(plan.poses)] + [InputRecord.of(p) for p in raw_shards]
    survey_record = [InputRecord.of(survey_path)] if survey_path is not None else []
    input_camera = rig.camera.scaled(*config.input_size)
    attrs = {
        "run": plan.run, "input_size": list(config.input_size), "output_size": list(config.output_size),
        "td_size": list(config.td_size), "td_resolution": config.td_resolution,
        "camera_K": np.asarray(input_camera.K), "camera_D": np.asarray(rig.camera.D, np.float64),
        "camera_size": [rig.camera.width, rig.camera.height], "base_T_camera": np.asarray(rig.base_T_camera),
        "survey": portable(survey_path, inputs.data_dir) if survey_path is not None else "builtin",
        # where the images are (images: reference) and which extract of the run they are: checked on every read
        "raw_frames": Path(os.path.relpath(plan.raw_dir, inputs.data_dir / "labeled" / plan.run)).as_posix(),
        "raw_set_id": _raw_set_id(raw_shards),
    }
    inputs_all = records + survey_record + [InputRecord.of(inputs.camera), InputRecord.of(inputs.extrinsics)]
    inputs_all = portable_records(inputs_all, inputs.data_dir)  # relative to DATA inside it: DATA travels
    return RunSetup(plan.run, plan.poses, plan.raw_dir, plan.usable, survey, tuple(inputs_all), attrs)


def _raw_set_id(raw_shards: Sequence[Path]) -> str:
    """``set_id`` of a run's raw shard set (``""`` without shards)."""
    from costmap_data.shards import layout
    from costmap_data.shards.reader import open_shard

    if not raw_shards:
        return ""
    with open_shard(raw_shards[0], layout.RAW_FRAMES) as shard:
        return str(shard.attrs.get("set_id", ""))


def label_run(plan: RunPlan, inputs: LabelInputs, config: LabelConfig, out_dir: Path,
              progress: Progress | None = None, batch: int = 64, rig: Any = None,
              survey: Any = None) -> tuple[int, int]:
    """Label one run into ``out_dir`` (a fresh folder), its chunks one after the other in this process.
    Returns (frames labelled, frames skipped as unusable)."""
    from costmap_data.label.chunks import assemble, label_chunk

    if rig is None or survey is None:
        rig, survey = _load_rig_and_survey(inputs)
    setup = run_setup(plan, inputs, config, rig, survey)
    dirs = []
    for k, (a, b) in enumerate(setup.chunks(config.chunk_frames)):
        dirs.append(Path(out_dir) / f".chunk-{k:05d}")
        label_chunk(setup, a, b, config, rig, dirs[-1], batch)
        if progress is not None:
            progress(plan.run, b, plan.usable)
    assemble(dirs, Path(out_dir), setup.set_id(config))
    return plan.usable, plan.frames - plan.usable


def _label_chunk_task(task: tuple[Any, ...]) -> int:
    """One chunk of one run (module level: runs in a worker process or on a Ray node)."""
    from costmap_data.label.chunks import label_chunk

    setup, start, stop, config, rig, out_dir = task
    if out_dir.exists():  # a retried task starts afresh
        shutil.rmtree(out_dir)
    return label_chunk(setup, start, stop, config, rig, out_dir)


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


def _normalization(plans: Sequence[RunPlan], config: LabelConfig, threads: int) -> dict[str, Any]:
    """Exact per-channel mean/std of evenly spaced train-split images (at most ``norm_max_frames``), decoded at the
    input size as training decodes them (:func:`~costmap_data.imaging.decode_image`) on ``threads`` threads.

    The frames are those the labelled shards of ``plans`` hold, in order (each run's usable frames), read from
    the raw shards (the images the labelled frames have), so this runs while the runs are labelled."""
    from concurrent.futures import ThreadPoolExecutor

    from costmap_data.imaging import decode_image
    from costmap_data.label.manifest import channel_histograms, normalization_from_histograms
    from costmap_data.label.rawframes import RawFrames
    from costmap_data.shards.reader import open_shard

    starts = np.cumsum([0] + [p.usable for p in plans])
    count = int(starts[-1])
    pick = np.unique(np.linspace(0, max(count - 1, 0), min(count, config.norm_max_frames)).astype(np.int64))

    def hist(data: bytes) -> np.ndarray:
        return channel_histograms(decode_image(data, config.input_size))  # OpenCV releases the GIL

    total = np.zeros((3, 256), np.int64)
    owner = np.searchsorted(starts, pick, side="right") - 1
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        for k in np.unique(owner):
            plan = plans[int(k)]
            with open_shard(plan.poses, "costmap-data/synced") as shard:
                frame_index = shard["frame_index"][:][shard["usable"][:].astype(bool)]
            raw = RawFrames(plan.raw_dir)
            try:
                for h in pool.map(hist, raw.images(frame_index[pick[owner == k] - starts[k]])):
                    total += h
            finally:
                raw.close()
    return normalization_from_histograms(total, len(pick))


def label(inputs: LabelInputs, config: LabelConfig, progress: Progress | None = None, *args: Any,
          allow_missing: bool = False, **kwargs: Any) -> LabelResult:
    """Run the labelling stage over every synced run of ``inputs.data_dir`` (see the module docstring).

    Extracted runs without complete synced output stop it with an :class:`InputError` listing them, unless
    ``allow_missing`` (then a warning); a second label run into the same ``DATA/labeled`` is refused
    (:func:`costmap_data.stage.output_lock`).
    """
    from costmap_data.label.missing import check_synced
    from costmap_data.stage import output_lock

    missing = check_synced(inputs.data_dir, allow_missing=allow_missing)
    if missing:  # an interrupted sync may have left a poses.h5 of an older config: not labelled either
        inputs = replace(inputs, skip=inputs.skip | frozenset(missing))
    with output_lock(inputs.data_dir / "labeled", STAGE):
        return _label(inputs, config, progress, *args, **kwargs)


def _label(inputs: LabelInputs, config: LabelConfig, progress: Progress | None = None,
          executor: Any = None) -> LabelResult:
    """:func:`label` without its checks and lock."""
    from costmap_data.label.manifest import (
        MANIFEST,
        assign_split,
        write_manifest,
    )
    from costmap_data.shards import layout
    from costmap_data.shards.reader import list_shards
    from costmap_data.stage import StageRun

    workers = config.workers or (os.cpu_count() or 1)
    if executor is None:
        local = _local_executor(workers)
        local.start()  # its fork server imports the task modules while the survey is loaded and the runs planned
        try:
            return _label(inputs, config, progress, local)
        finally:
            local.close()
    config = config.model_copy(update={"workers": 0})  # as recorded in every output: they do not depend on it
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
        return _with_label_error(result, inputs, plans)

    todo = [p for p in plans if not (record.item_done(p.run) and (labeled / p.run).is_dir())]
    result.up_to_date = [p.run for p in plans if p not in todo]
    split = assign_split({p.run: p.date for p in plans}, config)
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1) as beside:  # the statistics read the raw frames while runs are labelled
        by_run = {p.run: p for p in plans}
        train = [by_run[run] for run, part in split.items() if part == "train"]  # in the manifest's order
        norm_job = beside.submit(_normalization, train, config, workers)
        failures = _label_runs(todo, inputs, config, rig, survey, executor, progress, result, record)
        norm = norm_job.result()
    if failures:
        raise StageFailed(STAGE, failures)

    run_info: dict[str, dict[str, Any]] = {}
    for p in plans:
        shards = list_shards(labeled / p.run, layout.SHARD)
        run_info[p.run] = {
            "shards": [str(s.relative_to(inputs.data_dir)) for s in shards],
            "frames": p.usable, "skipped": p.frames - p.usable, "date": p.date,
        }
    norm["input_size"] = list(config.input_size)
    write_manifest(inputs.data_dir, run_info, split, norm, config)
    config.save(labeled / "label_config.json")
    record.complete({"runs": len(plans), "frames": sum(p.usable for p in plans)})
    return _with_label_error(result, inputs, plans)


def _with_label_error(result: LabelResult, inputs: LabelInputs, plans: Sequence[RunPlan]) -> LabelResult:
    """``result`` with the truth's per-frame label error of every run (when ``inputs.truth`` is set)."""
    if inputs.truth is not None:
        from costmap_data.label.truth_error import label_error_report

        result.label_error = label_error_report(inputs.data_dir, inputs.truth, [p.run for p in plans])
    return result


def _local_executor(workers: int) -> Any:
    from costmap_data.executor import LocalExecutor

    return LocalExecutor(workers, preload=("costmap_data.label.label", "costmap_data.label.chunks",
                                           "costmap_data.label.targets", "costmap_data.shards.writer",
                                           "costmap_data.shards.reader", "h5py", "hdf5plugin"))


def _label_runs(todo: Sequence[RunPlan], inputs: LabelInputs, config: LabelConfig, rig: Any, survey: Any,
                executor: Any, progress: Progress | None, result: LabelResult, record: Any) -> dict[str, str]:
    """Label the chunks of every run in ``todo`` on ``executor``; each run is swapped into place when all its chunks
    are done. Returns the failed runs' messages."""
    from concurrent.futures import ThreadPoolExecutor

    from costmap_data.label.chunks import assemble
    from costmap_data.shards import layout
    from costmap_data.shards.reader import list_shards

    labeled = inputs.data_dir / "labeled"
    with ThreadPoolExecutor(max_workers=max(1, min(len(todo), os.cpu_count() or 1))) as pool:  # hashing frees the GIL
        setups = dict(zip([p.run for p in todo],
                          pool.map(lambda p: run_setup(p, inputs, config, rig, survey), todo), strict=True))
    tasks, dirs = [], {}
    for p in todo:
        tmp = labeled / f".{p.run}.partial"
        if tmp.exists():
            shutil.rmtree(tmp)
        dirs[p.run] = [tmp / f".chunk-{k:05d}" for k in range(len(setups[p.run].chunks(config.chunk_frames)))]
        tasks += [(p, (setups[p.run], a, b, config, rig, dirs[p.run][k]))
                  for k, (a, b) in enumerate(setups[p.run].chunks(config.chunk_frames))]
    left = {p.run: len(dirs[p.run]) for p in todo}
    done_frames = dict.fromkeys(left, 0)
    failures: dict[str, str] = {}

    def finish(p: RunPlan) -> None:
        tmp, final = labeled / f".{p.run}.partial", labeled / p.run
        assemble(dirs[p.run], tmp, setups[p.run].set_id(config))
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        result.labelled[p.run], result.skipped_frames[p.run] = p.usable, p.frames - p.usable
        record.mark_item(p.run, list_shards(final, layout.SHARD))
        if progress is not None:
            progress(p.run, p.usable, p.usable)

    for p in todo:
        if left[p.run] == 0:
            finish(p)
    for i, outcome in executor.run(_label_chunk_task, [t for _, t in tasks]):
        p = tasks[i][0]
        if isinstance(outcome, LabelError | InputError):
            failures.setdefault(p.run, outcome.message)
        elif isinstance(outcome, Exception):  # anything else wrong with one run's chunk fails that run only
            text = " ".join(str(a) for a in outcome.args).strip().replace("\n", " ")
            failures.setdefault(p.run, f"unexpected {type(outcome).__name__}: {text} "
                                       "(if its raw and synced files are intact, please report this)")
        elif isinstance(outcome, BaseException):
            raise outcome
        else:
            done_frames[p.run] += int(outcome)
            if progress is not None and done_frames[p.run] < p.usable:
                progress(p.run, done_frames[p.run], p.usable)
        left[p.run] -= 1
        if left[p.run] == 0 and p.run not in failures:
            finish(p)
    return failures
