"""The ``synth`` stage: a synthetic AutoRally-like world written as real ROS logs, a survey, a rig and the truth.

``synth(out, config)`` writes::

    OUT/bags/<run>.bag | OUT/bags/<run>/     one log per run (ros1: LZ4 chunks; ros2: sqlite3; mcap)
    OUT/survey/track.geojson                 the surveyed boundaries, WGS84, datum in the properties
    OUT/survey/costmap.npz                   AutoRally channel0 cost map of the track (float32)
    OUT/survey/<run>/{track.geojson,costmap.npz}   instead, with ``tracks: random``: each run's own track
    OUT/rig/camera.yaml, OUT/rig/extrinsics.yaml
    OUT/truth/<run>.h5                       true pose/velocities/controls at every camera frame and at 200 Hz
    OUT/stage.json                           fingerprint + finished runs (skip / resume)

Each run: a human-like driver (:mod:`costmap_data.sim.driver`) drives the dynamic bicycle
(:mod:`costmap_data.sim.vehicle`) at 200 Hz around the track at a target speed drawn in ``speed_range``, in the
direction given by ``direction``; the sensors (:mod:`costmap_data.sim.sensors`) measure that true trajectory and
the renderer draws every camera frame from the true pose at the frame's capture time with the run's appearance.

Determinism: all randomness of run ``i`` comes from ``SeedSequence([seed, i, stream])``; bag stamps start at the
fixed ``start_time_ns`` plus one hour per run index; nothing reads the wall clock. Same config, same bytes in every
bag; adding runs does not change earlier ones. The world (landmarks) depends on ``seed`` only: every run drives the
same place. With ``tracks: random`` every run drives its own procedural track
(:mod:`costmap_data.track.procedural`, seeded by ``(seed, i)``) in its own scenery, and its survey is written
beside the others in ``OUT/survey/<run>/``: ``sync``/``label`` take that folder and pick each run's survey.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import queue as queue_mod
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import ConfigError, CostmapDataError, StageFailed
from costmap_data.sim.bagwriter import (
    CHASSIS_STATE_MSGTYPE,
    BagWriter,
    bag_path,
    camera_info_fields,
    encode_jpeg,
    sensor_events,
    sensor_message,
)
from costmap_data.sim.config import (  # re-exported: the configuration lives in sim/config.py
    _APPEARANCE,
    _DRAW,
    _DRIVER,
    _HARDER,
    _RENDER,
    _SENSORS,
    _TIMING,
    RUN_SPACING_NS,
    SIM_HZ,
    STAGE,
    RunDirection,
    SynthConfig,
    _run_rng,
)
from costmap_data.sim.sensors import NS, SensorLog, Trajectory
from costmap_data.sim.world import (  # re-exported: the world half of synth lives in sim/world.py
    World,
    build_world,
    write_run_survey,
    write_survey_and_rig,
)


@dataclass(frozen=True)
class SynthProgress:
    """A progress report: ``done`` of ``total`` camera frames of ``run`` written, in ``phase``."""

    run: str
    index: int
    done: int
    total: int
    phase: str  # "simulate" | "render" | "done" | "skipped"


ProgressFn = Callable[[SynthProgress], None]


@dataclass
class RunSummary:
    """What one run produced."""

    name: str
    index: int
    direction: str
    target_speed: float
    frames: int
    mean_speed: float
    max_speed: float
    distance_m: float
    bag: str
    truth: str
    skipped: bool = False
    survey: str | None = None
    """``survey/<run>`` (relative to OUT) when the run has its own track."""


@dataclass
class SynthResult:
    """What ``synth`` did: one summary per run; ``skipped`` when everything was already up to date."""

    out: Path
    runs: list[RunSummary] = field(default_factory=list)
    skipped: bool = False
    message: str = ""


# ------------------------------------------------------------------------------------------------ the world
def run_plan(config: SynthConfig, index: int) -> tuple[str, str, float]:
    """``(name, direction, target_speed)`` of run ``index``: stable, human-readable, e.g. ``run-000-ccw-6.2mps``."""
    rng = _run_rng(config.seed, index, _DRAW)
    lo, hi = config.speed_range
    speed = round(float(rng.uniform(lo, hi)), 1)
    if config.direction == RunDirection.alternate:
        direction = "ccw" if index % 2 == 0 else "cw"
    elif config.direction == RunDirection.random:
        direction = "ccw" if rng.random() < 0.5 else "cw"
    else:
        direction = config.direction.value
    return f"run-{index:03d}-{direction}-{speed:.1f}mps", direction, speed


# ------------------------------------------------------------------------------------------- one run: motion
def drive(world: World, config: SynthConfig, index: int, direction: str, speed: float) -> Trajectory:
    """The true trajectory of run ``index`` at ``SIM_HZ``, from the run's start stamp."""
    from costmap_data.sim.truth import simulate_drive

    start = config.start_time_ns + index * max(RUN_SPACING_NS, int(math.ceil(config.duration_s + 60)) * NS)
    g = world.geometry
    try:
        traj = simulate_drive(world.track, direction, speed, _run_rng(config.seed, index, _DRIVER),
                              duration_s=config.duration_s, start_ns=start, hz=SIM_HZ,
                              pitch_per_accel=0.0 if g is None else g.pitch_per_accel)
    except FloatingPointError as err:
        raise ConfigError(f"run {index}: {err}") from err
    if g is None:
        return traj
    from costmap_data.sim.harder import ride_trajectory

    return ride_trajectory(traj, g.terrain, SIM_HZ)


def measure(world: World, config: SynthConfig, index: int, traj: Trajectory) -> SensorLog:
    """Every sensor stream of run ``index`` from its true trajectory."""
    from costmap_data.sim.sensors import camera_timing, simulate_chassis, simulate_gps, simulate_imu, simulate_odom

    cfg = config.sensors
    rng = _run_rng(config.seed, index, _SENSORS)
    imu = simulate_imu(traj, cfg, world.rig.base_T_imu, rng)
    gps = simulate_gps(traj, cfg, world.rig.base_T_gps, world.datum, config.gps_dropouts, rng)
    if len(gps.stamp_ns) == 0:
        raise ConfigError("the GPS dropouts cover the whole run: no fix, so no state estimate",
                          hint="shorten or remove gps_dropouts")
    odom = simulate_odom(traj, cfg, gps, config.gps_dropouts, rng)
    chassis = simulate_chassis(traj, cfg, rng)
    camera = camera_timing(
        int(traj.t_ns[0]), (traj.t_ns[-1] - traj.t_ns[0]) / NS, config.camera_hz, cfg,
        offset_ns=int(round(config.camera_offset_ms * 1e6)), phase_ns=int(round(config.camera_phase_ms * 1e6)),
        jump=config.camera_time_jump, rng=_run_rng(config.seed, index, _TIMING),
    )
    return SensorLog(imu=imu, gps=gps, odom=odom, chassis=chassis, camera=camera)


# --------------------------------------------------------------------------------------------- one run: logging
def synth_run(out: Path, world: World | None, config: SynthConfig, index: int, renderer: Any,
              progress: ProgressFn | None = None) -> RunSummary:
    """Simulate, measure, render and write run ``index``: its bag and its truth file."""
    from costmap_data.geometry.rotations import pose_matrix
    from costmap_data.sim.render import Appearance
    from costmap_data.sim.truth import write_truth

    name, direction, speed = run_plan(config, index)
    if config.per_run_worlds:  # this run's own world (cached per process)
        world = build_world(config, index)
        renderer = world.renderer()
    if world is None:
        raise ConfigError("synth_run needs the world of a run on the shared track")
    survey_dir: Path | None = None
    if config.random_tracks:  # and its survey beside the others
        survey_dir = out / "survey" / name
        write_run_survey(out / "survey" / name, world)
    report = progress or (lambda _p: None)
    n_frames_est = int(config.duration_s * config.camera_hz)
    report(SynthProgress(name, index, 0, n_frames_est, "simulate"))
    traj = drive(world, config, index, direction, speed)
    log = measure(world, config, index, traj)
    cam = log.camera
    cam_truth = traj.sample(cam.capture_ns)
    n_frames = len(cam.capture_ns)
    appearance = Appearance.sample(_run_rng(config.seed, index, _APPEARANCE))
    if config.harder_world:
        appearance = appearance.varied(_run_rng(config.seed, index, _HARDER, 0))
    jpeg_quality = appearance.jpeg_quality if config.harder_world else config.jpeg_quality
    motion = np.column_stack([cam_truth.velocity_body()[:, 0], cam_truth.angular_velocity_body[:, 2]])
    map_T_base = pose_matrix(cam_truth.position, cam_truth.rpy)
    topics, info = config.topics, camera_info_fields(world.rig.camera)

    path = bag_path(out / "bags", name, config.format)
    ev_time, ev_kind, ev_row = sensor_events(log)
    e = 0
    with BagWriter(path, config.format) as bag:
        bag.add_topic(topics.imu, "sensor_msgs/msg/Imu")
        bag.add_topic(topics.gps, "sensor_msgs/msg/NavSatFix")
        bag.add_topic(topics.odom, "nav_msgs/msg/Odometry")
        bag.add_topic(topics.chassis, CHASSIS_STATE_MSGTYPE)
        bag.add_topic(topics.image, "sensor_msgs/msg/CompressedImage")
        bag.add_topic(topics.camera_info, "sensor_msgs/msg/CameraInfo")
        report(SynthProgress(name, index, 0, n_frames, "render"))
        for k in range(n_frames):
            t_log = int(cam.log_time_ns[k])
            while e < len(ev_time) and ev_time[e] <= t_log:
                topic, msg = sensor_message(bag.messages, log, topics, int(ev_kind[e]), int(ev_row[e]))
                bag.write(topic, int(ev_time[e]), msg)
                e += 1
            t_run = (int(cam.capture_ns[k]) - int(traj.t_ns[0])) / NS
            image = renderer.render(map_T_base[k], appearance, _run_rng(config.seed, index, _RENDER, k),
                                    motion=(float(motion[k, 0]), float(motion[k, 1])),
                                    gains=appearance.frame_gains(t_run))
            stamp = int(cam.stamp_ns[k])
            bag.write(topics.image, t_log, bag.messages.compressed_image(
                stamp, topics.camera_frame, encode_jpeg(image, jpeg_quality), seq=k))
            bag.write(topics.camera_info, t_log, bag.messages.camera_info(stamp, topics.camera_frame, seq=k, **info))
            if (k + 1) % 10 == 0 or k + 1 == n_frames:
                report(SynthProgress(name, index, k + 1, n_frames, "render"))
        while e < len(ev_time):
            topic, msg = sensor_message(bag.messages, log, topics, int(ev_kind[e]), int(ev_row[e]))
            bag.write(topic, int(ev_time[e]), msg)
            e += 1

    truth_path = out / "truth" / f"{name}.h5"
    jump = config.camera_time_jump
    g = world.geometry
    extra: dict[str, Any] = {}
    if g is not None:  # what the flat-ground labels get wrong in this world (sim/harder.py)
        from costmap_data.sim.harder import label_errors

        err = label_errors(world.rig.camera, world.rig.base_T_camera, g.render_rig.base_T_camera, map_T_base,
                           g.terrain)
        extra = {"label_error_m": err[:, :2], "label_error_px": err[:, 2:]}
    write_truth(
        truth_path, traj=traj, camera=cam_truth, timing=cam, config=config.content(), camera_extra=extra,
        inputs=[config.track] if config.track is not None else [],
        attrs={
            "camera_offset_ns": int(round(config.camera_offset_ms * 1e6)), "seed": int(config.seed),
            "run": name, "run_index": int(index), "direction": direction, "target_speed_mps": float(speed),
            "map_T_odom": log.odom.map_T_odom.reshape(16).tolist(),
            "camera_time_jump": json.dumps(jump.model_dump() if jump is not None else None),
            "gps_dropouts": json.dumps([d.model_dump() for d in config.gps_dropouts]),
            "datum": json.dumps(world.datum.to_dict()), "image_size": list(config.image_size),
            "bag": str(path.relative_to(out)), "start_ns": int(traj.t_ns[0]),
            "survey": "survey" if survey_dir is None else str(survey_dir.relative_to(out)),
            **({} if g is None else g.attrs()),
        },
    )
    v = np.linalg.norm(traj.velocity_map[:, :2], axis=1)
    report(SynthProgress(name, index, n_frames, n_frames, "done"))
    return RunSummary(
        name=name, index=index, direction=direction, target_speed=speed, frames=n_frames,
        mean_speed=float(v.mean()), max_speed=float(v.max()),
        distance_m=float(np.sum(np.linalg.norm(np.diff(traj.position[:, :2], axis=0), axis=1))),
        bag=str(path.relative_to(out)), truth=str(truth_path.relative_to(out)),
        survey=None if survey_dir is None else str(survey_dir.relative_to(out)),
    )


# ------------------------------------------------------------------------------------------- the pool
_WORKER: dict[str, Any] = {}


def _worker_init(out: str, config_json: str, world: World | None, events: Any) -> None:
    import cv2

    cv2.setNumThreads(1)  # one process per core; OpenCV's own threads would oversubscribe
    config = SynthConfig.model_validate_json(config_json)
    renderer = world.renderer() if world is not None else None  # random tracks: each run builds its own
    _WORKER.update(out=Path(out), config=config, world=world, renderer=renderer, events=events)


def _worker_run(index: int) -> RunSummary:
    w = _WORKER
    return synth_run(w["out"], w["world"], w["config"], index, w["renderer"], w["events"].put)


def _task(args: tuple[str, str, World | None, int]) -> RunSummary:
    """One run as an executor task (module level: it runs in another process or on another machine)."""
    out, config_json, world, index = args
    _worker_init(out, config_json, world, _NoEvents())
    return _worker_run(index)


class _NoEvents:
    """Progress events of a remote run are dropped (the caller reports each run when it finishes)."""

    def put(self, _event: Any) -> None:
        return None


def synth(out: Path, config: SynthConfig, progress: ProgressFn | None = None, executor: Any = None) -> SynthResult:
    """Write the synthetic world of ``config`` into ``out`` (see the module docstring); skip finished runs.

    ``executor`` (:mod:`costmap_data.executor`, e.g. Ray) renders one run per task instead of the local pool.

    Raises :class:`StageFailed` if some runs failed (the others are written), :class:`ConfigError` for a config
    that cannot be simulated, :class:`~costmap_data.stage.OutputBusyError` while another synth writes ``out``.
    """
    from costmap_data.stage import output_lock

    with output_lock(Path(out), STAGE):
        return _synth(Path(out), config, progress, executor)


def _synth(out: Path, config: SynthConfig, progress: ProgressFn | None, executor: Any) -> SynthResult:
    """:func:`synth` under its lock."""
    from costmap_data.stage import StageRun

    out = Path(out)
    inputs = [config.track] if config.track is not None else []
    if config.track is not None and not Path(config.track).exists():
        raise ConfigError("track file not found", path=config.track,
                          hint="pass an AutoRally track_boundaries.npz, a GeoJSON survey or a cost map")
    record = StageRun(out, STAGE, config.content(), inputs)
    plans = [run_plan(config, i) for i in range(config.runs)]
    if record.up_to_date:
        return SynthResult(out=out, skipped=True, message=record.skip_message,
                           runs=[_skipped_summary(out, config, i, p) for i, p in enumerate(plans)])
    _remove_stale_runs(out, record.previous, {p[0] for p in plans})
    record.begin()
    world = build_world(config, 0 if config.per_run_worlds else None)
    if not record.item_done("survey"):
        record.mark_item("survey", write_survey_and_rig(out, world, survey=not config.random_tracks))
    report = progress or (lambda _p: None)
    todo = []
    summaries: dict[int, RunSummary] = {}
    for i, (name, _, _) in enumerate(plans):
        if record.item_done(name):
            summaries[i] = _skipped_summary(out, config, i, plans[i])
            report(SynthProgress(name, i, summaries[i].frames, summaries[i].frames, "skipped"))
        else:
            todo.append(i)
    failed: dict[str, str] = {}

    def finished(summary: RunSummary) -> None:
        summaries[summary.index] = summary
        survey = [] if summary.survey is None else [out / summary.survey]
        record.mark_item(summary.name, [out / summary.bag, out / summary.truth, *survey])

    workers = min(config.workers or _cores(), len(todo))
    if executor is not None and todo:
        shipped = None if config.per_run_worlds else world
        if shipped is not None:
            shipped.renderer()  # built once here and shipped with the world, as to the local pool
        tasks = [(str(out), config.model_dump_json(), shipped, i) for i in todo]
        for k, outcome in executor.run(_task, tasks):
            if isinstance(outcome, CostmapDataError):
                failed[plans[todo[k]][0]] = outcome.message
            elif isinstance(outcome, BaseException):
                raise outcome
            else:
                finished(outcome)
                report(SynthProgress(outcome.name, outcome.index, outcome.frames, outcome.frames, "done"))
    elif workers <= 1:
        renderer = world.renderer() if todo and not config.per_run_worlds else None
        for i in todo:
            try:
                finished(synth_run(out, world, config, i, renderer, report))
            except CostmapDataError as err:
                failed[plans[i][0]] = err.message
    elif config.per_run_worlds:  # each worker builds the world of each of its runs
        _run_pool(out, config, None, workers, todo, plans, report, finished, failed)
    else:
        world.renderer()  # built once here and shipped to the workers with the world (tens of MB, no rebuild)
        _run_pool(out, config, world, workers, todo, plans, report, finished, failed)
    if failed:
        raise StageFailed(STAGE, failed)
    runs = [summaries[i] for i in sorted(summaries)]
    record.complete({"runs": [r.name for r in runs], "frames": sum(r.frames for r in runs)})
    return SynthResult(out=out, runs=runs, message=f"synth: {len(runs)} run(s) in {out}")


def _run_pool(out: Path, config: SynthConfig, world: World | None, workers: int, todo: list[int],
              plans: list[tuple[str, str, float]],
              report: ProgressFn, finished: Callable[[RunSummary], None], failed: dict[str, str]) -> None:
    ctx = mp.get_context("spawn")  # no fork of a process that may hold threads (progress display)
    events = ctx.Queue()
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                             initargs=(str(out), config.model_dump_json(), world, events)) as pool:
        pending: dict[Future[RunSummary], int] = {pool.submit(_worker_run, i): i for i in todo}

        def drain(timeout: float) -> None:
            try:
                report(events.get(timeout=timeout))
                while True:
                    report(events.get_nowait())
            except queue_mod.Empty:
                return

        while pending:
            done, _ = wait(pending, timeout=0.0, return_when=FIRST_COMPLETED)
            for fut in done:
                i = pending.pop(fut)
                try:
                    finished(fut.result())
                except CostmapDataError as err:
                    failed[plans[i][0]] = err.message
            if pending:
                drain(0.2)
        drain(0.0)


def _cores() -> int:
    """CPU cores this process may use."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _remove_stale_runs(out: Path, previous: dict[str, Any] | None, keep: set[str]) -> None:
    """Delete the bags and truth files an earlier ``synth`` recorded in ``OUT/stage.json`` for runs that are not in
    the current plan (fewer runs, another seed or speed range), so ``OUT/bags`` holds exactly this world."""
    import shutil

    if not previous or previous.get("stage") != STAGE:
        return
    root = out.resolve()
    for name, entry in previous.get("items", {}).items():
        if name == "survey" or name in keep:
            continue
        for rel in entry.get("outputs", []):
            path = (out / rel).resolve()
            if root not in path.parents:
                continue  # never outside OUT
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()


def _skipped_summary(out: Path, config: SynthConfig, index: int, plan: tuple[str, str, float]) -> RunSummary:
    name, direction, speed = plan
    frames = int(math.floor((config.duration_s - config.camera_phase_ms / 1000) * config.camera_hz + 1e-9)) + 1
    return RunSummary(name=name, index=index, direction=direction, target_speed=speed, frames=frames,
                      mean_speed=float("nan"), max_speed=float("nan"), distance_m=float("nan"),
                      bag=str(bag_path(out / "bags", name, config.format).relative_to(out)),
                      truth=f"truth/{name}.h5", skipped=True)
