"""The sync stage: ``DATA/raw/<run>/`` + survey (+ rig) → ``DATA/synced/<run>/`` with one pose per camera frame.

Per run: the pose track in ``map`` (:mod:`costmap_data.sync.sources`), the camera offset (given, or estimated
from image motion by :mod:`costmap_data.sync.offset`), interpolation at the corrected camera stamps
(:mod:`costmap_data.sync.interp`), quality flags (:mod:`costmap_data.sync.flags`), then ``poses.h5`` (schema
``costmap-data/synced``), ``sync_report.json`` and ``sync.png``, each written atomically, and ``stage.json``
(:class:`costmap_data.stage.StageRun`) so a finished run with unchanged inputs and config is skipped.

Columns beyond their names: ``velocity_body`` is the base_link (x forward, y left) velocity in m/s,
``yaw_rate`` the base_link z angular rate in rad/s (the state estimate's twist, else the bias-corrected gyro),
``gap_ns`` -1 and the pose columns NaN where there is no bracket (outside the track, or a time jump).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import CostmapDataError, InputError, StageFailed, SyncError
from costmap_data.geometry.rotations import quat_conjugate, quat_rotate, rpy_from_quat
from costmap_data.stage import output_lock
from costmap_data.sync.config import SyncConfig
from costmap_data.sync.flags import REASONS, bracket_gap, camera_time_jumps, histogram, nearest_status, reasons
from costmap_data.sync.inputs import RawRun, RigInfo, SurveyInfo, load_raw_run, load_rig_info, load_survey_info
from costmap_data.sync.interp import interpolate
from costmap_data.sync.offset import OffsetEstimate, decode_gray, estimate_offset, horizontal_shifts
from costmap_data.sync.sources import MapTrack, gps_data, map_track

ProgressFn = Callable[[str, int, int], None]
"""``progress(run, done, total)``: called after each run (``done`` runs of ``total``)."""

REPORT = "sync_report.json"
PLOT = "sync.png"
STAGE = "sync"


@dataclass
class RunReport:
    """Outcome of one run: ``status`` is "done", "skipped" (up to date) or "failed" (``error`` says why)."""

    run: str
    status: str
    error: str = ""
    frames: int = 0
    usable: int = 0
    reasons: dict[str, int] = field(default_factory=dict)
    pose_source: str = ""
    camera_offset_ms: float = 0.0
    offset_estimate: dict[str, float | int] | None = None
    odom_to_map_rms_m: float | None = None
    details: dict[str, Any] = field(default_factory=dict)


@dataclass
class SyncResult:
    """Outcome of the stage: one :class:`RunReport` per run, sorted by run id."""

    out_dir: Path
    runs: list[RunReport]

    @property
    def failed(self) -> dict[str, str]:
        """run -> reason, for runs that failed."""
        return {r.run: r.error for r in self.runs if r.status == "failed"}

    @property
    def no_op(self) -> bool:
        """Every run was already up to date."""
        return bool(self.runs) and all(r.status == "skipped" for r in self.runs)


def _fingerprint_config(config: SyncConfig) -> dict[str, Any]:
    """The config as recorded for a run: without the settings that do not change its outputs."""
    data = config.model_dump(mode="json")
    for key in ("workers", "runs"):
        data.pop(key, None)
    return data


def gyro_yaw(raw: RawRun, mt: MapTrack, rig: RigInfo) -> tuple[np.ndarray, np.ndarray] | None:
    """The camera's relative pan angle (rad) at the IMU stamps, integrated from the gyro alone.

    With the camera's mounting ``base_R_camera`` known, the rate is the gyro rotated into the optical frame,
    about its y axis (image down): exactly the rotation that moves distant scenery sideways in the image. A
    pitched-down camera also pans when the car rolls in a turn, and roll lags yaw rate, so using plain yaw would
    bias the offset. Without extrinsics it is the yaw rate ``(ω_y sin φ + ω_z cos φ) / cos θ`` (roll ``φ`` and
    pitch ``θ`` from the pose track). A gyro bias only adds a linear trend, which the offset fit's intercept
    absorbs; so this signal has none of the slowly varying errors of a state estimate's heading.
    """
    imu = raw.series.get("imu")
    if imu is None or len(imu.get("stamp_ns", [])) < 10:
        return None
    ns = np.asarray(imu["stamp_ns"], dtype=np.int64)
    omega = np.asarray(imu["angular_velocity"], dtype=np.float64) @ rig.imu_R_base  # imu frame -> base frame
    at = interpolate(mt.track, ns)
    ok = at.valid
    if ok.sum() < 10:
        return None
    ns, omega = ns[ok], omega[ok]
    if rig.base_R_camera is not None:
        rate = -(omega @ rig.base_R_camera)[:, 1]  # about -y_optical: a left turn is positive, like yaw
    else:
        rpy = rpy_from_quat(at.quaternion[ok])
        rate = (omega[:, 1] * np.sin(rpy[:, 0]) + omega[:, 2] * np.cos(rpy[:, 0])) / np.cos(rpy[:, 1])
    t = (ns - ns[0]) * 1e-9
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    return ns, yaw


def _estimate(raw: RawRun, mt: MapTrack, config: SyncConfig, jumps: np.ndarray, rig: RigInfo) -> OffsetEstimate:
    """Estimate the camera offset from up to ``offset_max_frames`` consecutive frames with the most turning.

    The yaw signal is the gyro's (:func:`gyro_yaw`) when the run has an IMU, else the pose track's.
    """
    track = mt.track
    yaw = np.unwrap(rpy_from_quat(track.quaternion)[:, 2])
    stamps = raw.stamp_ns
    frame_yaw = np.interp((stamps - track.stamp_ns[0]) * 1e-9, (track.stamp_ns - track.stamp_ns[0]) * 1e-9, yaw)
    turn = np.abs(np.diff(frame_yaw, prepend=frame_yaw[:1]))
    turn[jumps] = 0.0
    n = min(config.offset_max_frames, len(stamps))
    window = np.convolve(turn, np.ones(n), mode="valid")
    start = int(np.argmax(window))
    stop = start + n
    lo, hi = config.offset_rows
    if not 0.0 <= lo < hi <= 1.0:
        from costmap_data.errors import ConfigError

        raise ConfigError(f"offset_rows must be two fractions 0 <= top < bottom <= 1, got {config.offset_rows}")

    def band(img: np.ndarray) -> np.ndarray:
        h = img.shape[0]
        return img[int(lo * h):max(int(hi * h), int(lo * h) + 8)]

    images = (band(decode_gray(b, config.offset_reduce)) for b in raw.images(start, stop))
    step = config.offset_frame_step
    shifts, _ = horizontal_shifts(images, step)
    keep_pair = ~(jumps[start:stop - step] | jumps[start + step:stop])
    shifts = np.where(keep_pair, shifts, np.nan)
    lateral = lateral_v = None
    if config.offset_lateral and track.velocity is not None:
        lateral_v = quat_rotate(quat_conjugate(track.quaternion), track.velocity)[:, 1]
        t = (track.stamp_ns - track.stamp_ns[0]) * 1e-9
        lateral = np.concatenate([[0.0], np.cumsum(0.5 * (lateral_v[1:] + lateral_v[:-1]) * np.diff(t))])
    signal_ns, signal = track.stamp_ns, yaw
    from_gyro = gyro_yaw(raw, mt, rig)
    if from_gyro is not None:
        signal_ns, signal = from_gyro
        if lateral is not None and lateral_v is not None:
            tq = (signal_ns - track.stamp_ns[0]) * 1e-9
            tt = (track.stamp_ns - track.stamp_ns[0]) * 1e-9
            lateral, lateral_v = np.interp(tq, tt, lateral), np.interp(tq, tt, lateral_v)
    return estimate_offset(stamps[start:stop], shifts, signal_ns, signal, step=step,
                           pose_lateral=lateral, pose_lateral_velocity=lateral_v, search_ms=config.offset_search_ms)


def sync_run(raw_dir: Path, out_dir: Path, config: SyncConfig, survey: SurveyInfo, rig: RigInfo) -> RunReport:
    """Synchronise one raw run into ``out_dir`` (poses.h5, sync_report.json, sync.png). Raises on failure."""
    from costmap_data.io import atomic_write_json
    from costmap_data.shards.layout import POSES, SYNCED
    from costmap_data.shards.writer import write_file
    from costmap_data.sync.plot import plot_run

    raw = load_raw_run(raw_dir)
    gps = gps_data(raw, survey, config)
    mt = map_track(raw, survey, rig, config, gps)
    cam_jump = camera_time_jumps(raw.header_ns, raw.log_ns, int(config.time_jump_ms * 1e6))
    estimate = _estimate(raw, mt, config, cam_jump, rig) if config.estimate_offset else None
    offset_ns = estimate.offset_ns if estimate is not None else int(round(config.camera_offset_ms * 1e6))
    stamp = raw.stamp_ns - offset_ns
    at = interpolate(mt.track, stamp)
    jump = at.jump | cam_jump
    position = np.where(jump[:, None], np.nan, at.position)
    quat = np.where(jump[:, None], np.nan, at.quaternion)
    vel_world = np.where(jump[:, None], np.nan, at.velocity)
    ang = np.where(jump[:, None], np.nan, at.angular_velocity)
    good = np.isfinite(quat).all(1)
    rpy = np.full((len(stamp), 3), np.nan)
    rpy[good] = rpy_from_quat(quat[good])
    vel_body = np.full((len(stamp), 3), np.nan)
    vel_body[good] = quat_rotate(quat_conjugate(quat[good]), vel_world[good])
    status = nearest_status(gps.stamp_ns, gps.status, stamp) if gps is not None else np.full(len(stamp), -1, np.int8)
    gps_gap = bracket_gap(gps.stamp_ns[gps.valid] if gps is not None else np.zeros(0, np.int64), stamp)
    reason = reasons(inside=at.inside, jump=jump, gap_ns=at.gap_ns, max_gap_ns=int(config.max_gap_ms * 1e6),
                     gps_status=status, gps_gap_ns=gps_gap, gps_max_gap_ns=int(config.gps_max_gap_ms * 1e6),
                     finite=np.isfinite(position).all(1) & good & np.isfinite(vel_body).all(1))
    usable = reason == 0
    rms = mt.odom_to_map_rms_m
    codes_json = json.dumps({str(k): v for k, v in REASONS.items()})
    datasets = {
        "stamp_ns": stamp.astype(np.int64), "frame_index": np.arange(len(stamp), dtype=np.int64),
        "position": position, "quaternion": quat, "rpy": rpy, "velocity_body": vel_body[:, :2].copy(),
        "yaw_rate": ang[:, 2].copy(), "gap_ns": at.gap_ns.astype(np.int64), "nearest_ns": at.nearest_ns,
        "gps_status": status.astype(np.int8), "usable": usable, "reason": reason,
    }
    attrs = {"camera_offset_ns": int(offset_ns), "odom_to_map_rms_m": float("nan") if rms is None else rms,
             "pose_source": mt.source, "reason_codes": codes_json, "run": raw.run,
             "camera_offset_sigma_ns": float("nan") if estimate is None else estimate.sigma_ns}
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / POSES
    write_file(final, SYNCED, config=_fingerprint_config(config), inputs=raw.inputs, datasets=datasets,
               attrs=attrs, frames=len(stamp), dataset_attrs={"reason": {"reason_codes": codes_json}})
    report = RunReport(
        run=raw.run, status="done", frames=len(stamp), usable=int(usable.sum()), reasons=histogram(reason),
        pose_source=mt.source, camera_offset_ms=offset_ns / 1e6,
        offset_estimate=None if estimate is None else estimate.as_dict(), odom_to_map_rms_m=rms,
        details={**mt.details, "camera_offset_given_ms": config.camera_offset_ms, "rig": rig.source,
                 "gps_fixes": 0 if gps is None else int(gps.valid.sum()),
                 "gps_messages": 0 if gps is None else len(gps.stamp_ns),
                 "gap_ms_max_usable": float(at.gap_ns[usable].max() / 1e6) if usable.any() else None,
                 "nearest_ms_max_usable": float(at.nearest_ns[usable].max() / 1e6) if usable.any() else None},
    )
    atomic_write_json(out_dir / REPORT, asdict(report))
    t_s = (raw.stamp_ns - raw.stamp_ns[0]) * 1e-9
    est = "" if estimate is None else f" (estimated {estimate.offset_ns / 1e6:.1f} ± {estimate.sigma_ns / 1e6:.1f})"
    rms_text = "" if rms is None else f", odom→map RMS {rms * 100:.1f} cm"
    plot_run(out_dir / PLOT, run=raw.run, rings=survey.rings, t_s=t_s, position=position, reason=reason,
             gap_ms=np.where(at.gap_ns >= 0, at.gap_ns / 1e6, np.nan), nearest_ms=at.nearest_ns / 1e6,
             gps_xy=None if gps is None else gps.position[gps.valid, :2],
             title_extra=f"pose source {mt.source}, camera offset {offset_ns / 1e6:.1f} ms{est}{rms_text}")
    return report


def _run_one(args: tuple[Path, Path, SyncConfig, SurveyInfo, RigInfo], raise_errors: bool = False) -> RunReport:
    """Worker: one run, with its own StageRun record; failures come back as a failed report (or raise)."""
    from costmap_data.stage import StageRun

    raw_dir, out_dir, config, survey, rig = args
    for leftover in out_dir.glob(".*.tmp"):  # of a killed earlier sync of this run (the stage lock is held)
        leftover.unlink(missing_ok=True)
    inputs = [raw_dir, survey.source or config.survey] + ([config.extrinsics] if config.extrinsics is not None else [])
    try:
        record = StageRun(out_dir, STAGE, _fingerprint_config(config), inputs)
        if record.up_to_date:
            return RunReport(run=raw_dir.name, status="skipped")
        record.begin()
        report = sync_run(raw_dir, out_dir, config, survey, rig)
    except CostmapDataError as err:
        if raise_errors:
            raise
        return RunReport(run=raw_dir.name, status="failed", error=err.message)
    except Exception as err:  # noqa: BLE001 - anything else that goes wrong with one run fails that run only
        text = " ".join(str(a) for a in err.args).strip().replace("\n", " ")
        message = f"{raw_dir.name}: unexpected {type(err).__name__}: {text} (if the raw run is intact, please report)"
        if raise_errors:
            raise SyncError(message) from err
        return RunReport(run=raw_dir.name, status="failed", error=message)
    from costmap_data.shards.layout import POSES

    record.mark_item(raw_dir.name, [out_dir / POSES, out_dir / REPORT, out_dir / PLOT])
    record.complete({"frames": report.frames, "usable": report.usable})
    return report


def sync(data_dir: Path, config: SyncConfig, progress: ProgressFn | None = None,
         executor: Any = None) -> SyncResult:
    """Synchronise every run of ``data_dir/raw`` into ``data_dir/synced`` (module docstring).

    Raises :class:`InputError` before any work when there is nothing to read, the run's own error (e.g.
    :class:`~costmap_data.errors.SyncError`) when the only run fails, and :class:`StageFailed` (after writing
    the others) when some of several runs fail.
    """
    data_dir = Path(data_dir)
    raw_root = data_dir / "raw"
    if not raw_root.is_dir():
        raise InputError("no raw/ folder in the data folder", path=data_dir, hint="run costmap-data extract first")
    if not Path(config.survey).exists():
        raise InputError("survey not found", path=config.survey)
    runs = sorted(p for p in raw_root.iterdir() if p.is_dir() and (p / "series.h5").exists())
    if config.runs:
        missing = sorted(set(config.runs) - {p.name for p in runs})
        if missing:
            raise InputError(f"runs {missing} are not under raw/", path=raw_root)
        runs = [p for p in runs if p.name in set(config.runs)]
    if not runs:
        raise InputError("no raw runs (raw/<run>/series.h5)", path=raw_root, hint="run costmap-data extract first")
    from costmap_data.track.runsurvey import is_per_run_folder, run_survey_path

    # once (or once per run for a folder of per-run surveys), failing fast on a bad survey or rig before any run
    per_run = is_per_run_folder(Path(config.survey))
    shared = None if per_run else load_survey_info(config.survey)
    surveys = {p.name: shared or load_survey_info(run_survey_path(Path(config.survey), p.name)) for p in runs}
    rig = load_rig_info(config.extrinsics)
    if config.extrinsics is None:
        _warn_no_extrinsics(runs)
    out_root = data_dir / "synced"
    jobs = [(p, out_root / p.name, config, surveys[p.name], rig) for p in runs]
    with output_lock(out_root, STAGE):
        reports = _run_all(jobs, config, progress) if executor is None else _run_on(executor, jobs, progress)
    result = SyncResult(out_root, sorted(reports, key=lambda r: r.run))
    if result.failed:
        raise StageFailed(STAGE, result.failed)
    return result


def _run_on(executor: Any, jobs: list[tuple[Path, Path, SyncConfig, SurveyInfo, RigInfo]],
            progress: ProgressFn | None) -> list[RunReport]:
    """One task per run on ``executor`` (:mod:`costmap_data.executor`, e.g. Ray); reports in run order."""
    reports: dict[int, RunReport] = {}
    for i, outcome in executor.run(_run_one, jobs):
        run = jobs[i][0].name
        if isinstance(outcome, BaseException):  # e.g. a node lost more often than the retries allow
            outcome = RunReport(run=run, status="failed", error=f"{run}: {type(outcome).__name__}: {outcome}")
        reports[i] = outcome
        if progress is not None:
            progress(run, len(reports), len(jobs))
    return [reports[i] for i in range(len(jobs))]


def _warn_no_extrinsics(runs: list[Path]) -> None:
    """Without extrinsics the GPS antenna is taken to sit at base_link: say so, naming the logs' GPS frames."""
    import logging

    import h5py

    frames: dict[str, list[str]] = {}
    for raw in runs:
        try:
            with h5py.File(raw / "series.h5", "r") as h5:
                if "gps" in h5:
                    frame = h5["gps"].attrs.get("frame_id", "")
                    frames.setdefault(frame.decode() if isinstance(frame, bytes) else str(frame), []).append(raw.name)
        except OSError:
            continue  # the run's own read reports it
    off = {f: r for f, r in frames.items() if f not in ("", "base_link")}
    if off:
        listing = "; ".join(f"frame {f!r}: {', '.join(r)}" for f, r in sorted(off.items()))
        logging.getLogger(__name__).warning(
            "sync: no --extrinsics, so the GPS antenna is assumed at base_link, but the logs' GPS fixes are in "
            "another frame (%s); positions are then off by the lever arm (10 cm RMS, 45 cm in height on synth's "
            "rig): pass --extrinsics with T_base_gps", listing)


def _run_all(jobs: list[tuple[Path, Path, SyncConfig, SurveyInfo, RigInfo]], config: SyncConfig,
             progress: ProgressFn | None) -> list[RunReport]:
    reports: list[RunReport] = []
    workers = config.workers or max(1, len(os.sched_getaffinity(0)))
    if workers > 1 and len(jobs) > 1:
        _import_worker_modules()
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
            for i, rep in enumerate(pool.map(_run_one, jobs), start=1):
                reports.append(rep)
                if progress is not None:
                    progress(rep.run, i, len(jobs))
    else:
        for i, job in enumerate(jobs, start=1):
            reports.append(_run_one(job, raise_errors=len(jobs) == 1))
            if progress is not None:
                progress(reports[-1].run, i, len(jobs))
    return reports


def _import_worker_modules() -> None:
    """Import here what every run imports (h5py and its LZ4 filter, OpenCV, the shard writer, the plot): the pool
    forks its workers from this process, so they are imported once, not once per worker (~0.2 CPU-s each)."""
    import importlib

    for name in ("h5py", "hdf5plugin", "cv2", "costmap_data.shards.writer", "costmap_data.shards.reader",
                 "costmap_data.sync.plot", "costmap_data.io"):
        importlib.import_module(name)
