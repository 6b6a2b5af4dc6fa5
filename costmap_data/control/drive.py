"""Closed-loop driving: MPPI on the ground-truth map, a network's maps or an oracle's, in the synthetic world.

``drive()`` reads as setup -> loop -> outputs. The true car lives in the simulator (the dynamic bicycle of
``sim.vehicle`` at ``sim_dt``): the plant. The controller plans with its own model (``controller_model``: by
default a network fitted to logged synthetic driving, see :mod:`costmap_data.control.models`), on the newest map
its :class:`~costmap_data.control.sources.MapSource` has delivered: the survey's map with a GPS-like position
(truth), or maps in the body frame of their camera frame, late by the inference latency, with the pose
dead-reckoned from the noisy state estimate over the map's age (networks and oracles; see
:mod:`costmap_data.control.sources`).

A failure is leaving the track (the car's reference point past the surveyed boundary, true cost >= 1) or making
no progress for ``max_lap_time_s``: as with the real car it needs an intervention, so the lap is counted as
failed and the car is put back on the centreline a little further on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field

from costmap_data.config import StageConfig
from costmap_data.control.config import MPPIConfig
from costmap_data.control.models import ControllerModel
from costmap_data.errors import ControlError
from costmap_data.track.direction import Direction

if TYPE_CHECKING:
    from costmap_data.control.mppi import MPPI
    from costmap_data.control.sources import MapSource
    from costmap_data.sim.render import Appearance
    from costmap_data.sim.vehicle import VehicleParams
    from costmap_data.sim.world import World

Progress = Callable[[int, int, float], None]
"""(laps done, laps wanted, simulated seconds)."""


class CostmapSource(str, Enum):
    """Which cost map MPPI plans on."""

    truth = "truth"
    model = "model"
    oracle_topdown = "oracle-topdown"
    oracle_imageplane = "oracle-imageplane"


class DriveConfig(StageConfig):
    """One closed-loop experiment: a map source, a target speed, a direction, a number of laps."""

    costmap: CostmapSource = Field(CostmapSource.truth, description="plan on the truth map or a network's maps")
    target_speed: float = Field(6.0, gt=0, le=20, description="MPPI desired speed v_x^d (m/s)")
    laps: int = Field(10, ge=1, description="laps to attempt (completed + failed)")
    direction: Direction = Field(Direction.ccw, description="direction of travel")
    seed: int = Field(0, ge=0, description="seed of estimate noise and the run's lighting")
    world_seed: int = Field(0, ge=0, description="synth seed of the world (scenery the networks were trained on)")
    track: Path | None = Field(None, description="survey to drive on (None: the built-in track)")
    camera_hz: float = Field(40.0, gt=0, description="camera frame rate (Hz)")
    inference_hz: float | None = Field(None, gt=0, description="network rate; None: 40 top-down, 10 image-plane")
    sim_dt: float = Field(0.005, gt=0, le=0.02, description="simulator step (s)")
    max_lap_time_s: float = Field(40.0, gt=0, description="a lap taking longer than this is a failure (stalled)")
    restart_speed: float = Field(2.0, ge=0, description="speed (m/s) of the car when put back on the track")
    restart_ahead_m: float = Field(2.0, ge=0, description="put back this far ahead of where it left (m)")
    velocity_noise: float = Field(0.05, ge=0, description="std of the estimate's body velocities (m/s)")
    yaw_rate_noise: float = Field(0.01, ge=0, description="std of the estimate's yaw rate (rad/s)")
    roll_noise: float = Field(0.005, ge=0, description="std of the estimate's roll (rad)")
    position_noise: float = Field(0.02, ge=0, description="std of the GPS-like global position (truth map; m)")
    device: str = Field("auto", description="torch device for MPPI and the network: auto, cpu or cuda")
    controller_model: ControllerModel = Field(ControllerModel.nn, description="model MPPI plans with: nn (fitted "
                                              "to synthetic logs), bicycle-mismatch or bicycle-nominal")
    dynamics_model: Path | None = Field(None, description="npz for controller_model nn (None: the shipped one)")
    map_latency_ms: float | None = Field(None, ge=0, description="age of a map when it arrives (None: measured "
                                         "inference time for a network, 0 for an oracle)")
    jpeg_quality: int = Field(90, ge=10, le=100, description="JPEG quality of the network's frames (synth's)")
    camera_size: tuple[int, int] | None = Field(None, description="rendered frame (w, h) (None: 4x the network "
                                                "input, the synth 640x512 decoded at 1/4)")
    mppi: MPPIConfig = Field(default_factory=MPPIConfig,
                             description="controller settings (1920 rollouts, 75 x 0.02 s = 1.5 s as the paper)")


@dataclass
class Lap:
    """One attempted lap."""

    lap: int
    time_s: float
    top_speed_mps: float
    min_track_cost: float
    max_track_cost: float
    failure: str
    """Empty when completed; else why: 'left_track' or 'stalled'."""


@dataclass
class DriveResult:
    """Laps, the summary and the trajectory of one experiment."""

    laps: list[Lap] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """(N, 3) true x, y, speed sampled at the control rate."""
    failures_xy: list[tuple[float, float]] = field(default_factory=list)
    lap_ends: list[int] = field(default_factory=list)
    """Trajectory row at which each attempted lap ended (for figures that tell the laps apart)."""


@dataclass
class _Setup:
    """Everything one experiment needs, built once: world, map source, controller, random streams."""

    config: DriveConfig
    mppi_cfg: MPPIConfig
    world: World
    source: MapSource
    controller: MPPI
    controller_info: dict[str, Any]
    plant: VehicleParams
    rng: np.random.Generator
    appearance: Appearance
    render_rng: np.random.Generator
    run_dir: Path | None


def _map_source(config: DriveConfig, world: World, run_dir: Path | None, device: str) -> MapSource:
    """The map source of ``config.costmap``: truth, a network (from ``run_dir``) or an oracle."""
    from costmap_data.control import sources

    latency = None if config.map_latency_ms is None else config.map_latency_ms / 1000.0
    if config.costmap is CostmapSource.truth:
        return sources.TruthMapSource(world, config.position_noise, device)
    if config.costmap is CostmapSource.model:
        from costmap_data.inference import Predictor

        assert run_dir is not None
        predictor = Predictor.load(run_dir, device)
        rate = config.inference_hz or (40.0 if predictor.target == "topdown" else 10.0)
        w, h = predictor.input_size
        size = config.camera_size or (4 * w, 4 * h)
        return sources.NetworkMapSource(world, predictor, every=_every(config, rate), latency_s=latency,
                                        camera_size=size, jpeg_quality=config.jpeg_quality, device=device)
    representation = "topdown" if config.costmap is CostmapSource.oracle_topdown else "imageplane"
    rate = config.inference_hz or (40.0 if representation == "topdown" else 10.0)
    return sources.OracleMapSource(world, representation, every=_every(config, rate), latency_s=latency or 0.0,
                                   device=device)


def _every(config: DriveConfig, rate: float) -> int:
    return max(int(round(config.camera_hz / rate)), 1)


def _setup(config: DriveConfig, run_dir: Path | None) -> _Setup:
    from costmap_data.control.models import controller_dynamics
    from costmap_data.control.mppi import MPPI
    from costmap_data.inference import resolve_device
    from costmap_data.sim.render import Appearance
    from costmap_data.sim.synth import SynthConfig, build_world
    from costmap_data.sim.vehicle import VehicleParams

    if config.costmap is CostmapSource.model and run_dir is None:
        raise ControlError("--costmap model needs a training RUN folder", hint="costmap-data drive RUN --costmap model")
    device = resolve_device(config.device)
    world = build_world(SynthConfig(seed=config.world_seed, track=config.track))
    source = _map_source(config, world, run_dir if config.costmap is CostmapSource.model else None, device)
    mppi_cfg = config.mppi.model_copy(update={"desired_speed": config.target_speed, "seed": config.seed})
    dynamics, info = controller_dynamics(config.controller_model, config.seed, config.dynamics_model)
    return _Setup(
        config=config, mppi_cfg=mppi_cfg, world=world, source=source,
        controller=MPPI(mppi_cfg, dynamics, device), controller_info=info, plant=VehicleParams(),
        rng=np.random.default_rng(np.random.SeedSequence([config.seed, 0xD81E])),
        appearance=Appearance.sample(np.random.default_rng(np.random.SeedSequence([config.seed, 0xA99]))),
        render_rng=np.random.default_rng(np.random.SeedSequence([config.seed, 0x4E4D])),
        run_dir=run_dir if config.costmap is CostmapSource.model else None,
    )


def _start_state(track: Any, s: float, direction: Direction, speed: float) -> np.ndarray:
    point = track.point_at(np.array([s]))[0]
    heading = float(track.heading_at(np.array([s]))[0]) + (np.pi if direction is Direction.cw else 0.0)
    return np.array([point[0], point[1], heading, 0.0, speed, 0.0, 0.0])


class _Loop:
    """The closed loop: camera frames, MPPI commands, the plant, lap bookkeeping and interventions."""

    def __init__(self, setup: _Setup) -> None:
        self.s = setup
        cfg = setup.config
        self.track = setup.world.track
        self.length = float(self.track.length)
        self.sign = 1.0 if cfg.direction is Direction.ccw else -1.0
        self.dt = setup.mppi_cfg.dt
        self.substeps = max(int(round(self.dt / cfg.sim_dt)), 1)
        self.state = _start_state(self.track, 0.0, cfg.direction, cfg.restart_speed)
        self.odom = self.state[:3].copy()  # dead-reckoned from the estimate; only relative poses are used
        self.s_prev = float(self.track.nearest(self.state[None, :2]).s[0])
        self.progress_m = self.lap_start_t = self.t = self.next_camera = 0.0
        self.lap_speeds: list[float] = []
        self.lap_costs: list[float] = []
        self.trajectory: list[tuple[float, float, float]] = []
        self.result = DriveResult()
        self.command_s = 0.0
        self.commands = 0

    def estimate(self) -> np.ndarray:
        """The state estimate MPPI gets: (roll, vx, vy, yaw rate) with noise."""
        cfg, rng, st = self.s.config, self.s.rng, self.state
        return np.array([st[3] + rng.normal(0, cfg.roll_noise), st[4] + rng.normal(0, cfg.velocity_noise),
                         st[5] + rng.normal(0, cfg.velocity_noise), st[6] + rng.normal(0, cfg.yaw_rate_noise)])

    def step(self) -> None:
        """One control period: maybe a camera frame, one MPPI command, the plant over ``dt``, lap bookkeeping."""
        import time

        from costmap_data.control.sources import Frame
        from costmap_data.sim.vehicle import step

        cfg, source = self.s.config, self.s.source
        if self.t >= self.next_camera - 1e-9:
            est_roll = float(self.state[3] + self.s.rng.normal(0, cfg.roll_noise))
            source.on_camera(Frame(self.t, self.state.copy(), est_roll, self.odom.copy()), self.s.appearance,
                             self.s.render_rng)
            self.next_camera += 1.0 / cfg.camera_hz
        est = self.estimate()
        t0 = time.perf_counter()
        u = self.s.controller.command(source.controller_state(self.state, est, self.odom, self.s.rng),
                                      source.sampler(self.t))
        self.command_s += time.perf_counter() - t0
        self.commands += 1
        for _ in range(self.substeps):
            self.state = np.asarray(step(self.state, u, self.s.plant, cfg.sim_dt), np.float64)
        _, vx, vy, r = est
        c, sn = np.cos(self.odom[2]), np.sin(self.odom[2])
        self.odom += np.array([(vx * c - vy * sn) * self.dt, (vx * sn + vy * c) * self.dt, r * self.dt])
        self.t += self.dt
        if not np.all(np.isfinite(self.state)):
            raise ControlError(f"the simulated car's state became non-finite at t={self.t:.2f} s: "
                               f"{self.state.tolist()}")
        self.bookkeeping()

    def bookkeeping(self) -> None:
        """Speed, true cost and progress; a failure puts the car back, a full length completes the lap."""
        cfg, st = self.s.config, self.state
        speed = float(np.hypot(st[4], st[5]))
        cost = float(self.s.world.costmap.sample(np.array([st[0]]), np.array([st[1]]))[0])
        self.lap_speeds.append(speed)
        self.lap_costs.append(cost)
        self.trajectory.append((st[0], st[1], speed))
        s_now = float(self.track.nearest(st[None, :2]).s[0])
        ds = (s_now - self.s_prev + self.length / 2) % self.length - self.length / 2
        self.progress_m += self.sign * ds
        self.s_prev = s_now
        stalled = self.t - self.lap_start_t > cfg.max_lap_time_s
        failure = "left_track" if cost >= 1.0 else "stalled" if stalled else ""
        if failure:
            self.result.failures_xy.append((float(st[0]), float(st[1])))
            self.finish_lap(failure)
            self.restart(s_now)
        elif self.progress_m >= self.length:
            self.finish_lap("")
            self.progress_m -= self.length
            self.lap_start_t = self.t

    def finish_lap(self, failure: str) -> None:
        r = self.result
        r.lap_ends.append(len(self.trajectory))
        r.laps.append(Lap(len(r.laps) + 1, self.t - self.lap_start_t, max(self.lap_speeds, default=0.0),
                          min(self.lap_costs, default=float("nan")), max(self.lap_costs, default=float("nan")),
                          failure))
        self.lap_speeds.clear()
        self.lap_costs.clear()

    def restart(self, s_now: float) -> None:
        """The intervention: back on the centreline ``restart_ahead_m`` further on, controller and maps reset."""
        cfg = self.s.config
        s_new = s_now + self.sign * cfg.restart_ahead_m
        self.state = _start_state(self.track, s_new % self.length, cfg.direction, cfg.restart_speed)
        self.s_prev = float(self.track.nearest(self.state[None, :2]).s[0])
        self.s.controller.reset()
        self.s.source.reset()
        self.progress_m, self.lap_start_t = 0.0, self.t
        self.next_camera = self.t  # a fresh image at once

    def run(self, progress: Progress | None) -> None:
        import torch

        with torch.no_grad():
            while len(self.result.laps) < self.s.config.laps:
                self.step()
                if progress is not None and len(self.trajectory) % 50 == 0:
                    progress(len(self.result.laps), self.s.config.laps, self.t)


def _summary(setup: _Setup, loop: _Loop, wall_s: float) -> dict[str, Any]:
    cfg, laps = setup.config, loop.result.laps
    done = [lap for lap in laps if not lap.failure]
    source = setup.source
    measured = getattr(source, "inference_s", [])
    return {
        "costmap": cfg.costmap.value,
        "target": getattr(source, "name", "truth"),
        "run": str(setup.run_dir) if setup.run_dir is not None else None,
        "target_speed": cfg.target_speed,
        "direction": cfg.direction.value,
        "seed": cfg.seed,
        "laps_attempted": len(laps),
        "laps_completed": len(done),
        "failures": len(laps) - len(done),
        "failure_reasons": sorted({lap.failure for lap in laps if lap.failure}),
        "lap_times_s": [lap.time_s for lap in done],
        "avg_lap_s": float(np.mean([lap.time_s for lap in done])) if done else None,
        "best_lap_s": float(min(lap.time_s for lap in done)) if done else None,
        "top_speed_mps": float(max((lap.top_speed_mps for lap in laps), default=0.0)),
        "simulated_s": loop.t,
        "wall_s": wall_s,
        "real_time_factor": wall_s / loop.t if loop.t > 0 else None,
        "controller": setup.controller_info,
        "map_latency_ms": 1000.0 * source.latency_s,
        "map_latency": "configured" if cfg.map_latency_ms is not None or cfg.costmap is CostmapSource.truth
        else ("measured" if cfg.costmap is CostmapSource.model else "none (oracle)"),
        "inference_ms_median": 1000.0 * float(np.median(measured)) if measured else None,
        "mppi": {"rollouts": setup.mppi_cfg.rollouts, "horizon": setup.mppi_cfg.horizon, "dt": setup.mppi_cfg.dt,
                 "horizon_s": setup.mppi_cfg.horizon * setup.mppi_cfg.dt,
                 "command_ms_mean": 1000.0 * loop.command_s / max(loop.commands, 1)},
    }


def drive(config: DriveConfig, run_dir: Path | None = None, progress: Progress | None = None) -> DriveResult:
    """Drive ``config.laps`` laps; ``run_dir`` is the training run for ``costmap=model``."""
    import time

    setup = _setup(config, run_dir)
    loop = _Loop(setup)
    started = time.perf_counter()
    loop.run(progress)
    result = loop.result
    result.trajectory = np.array(loop.trajectory)
    result.summary = _summary(setup, loop, time.perf_counter() - started)
    return result

def run_drive(config: DriveConfig, run_dir: Path | None, out_dir: Path,
              progress: Progress | None = None) -> tuple[DriveResult | None, dict[str, Any]]:
    """The drive stage: drive, then write laps.csv, summary.json, drive_config.json and trajectory.png.

    Returns ``(result, summary)``; ``result`` is None when ``out_dir`` already holds this experiment (same config,
    same checkpoints): a no-op, whose summary is read back from ``summary.json``.
    """
    import json

    from costmap_data.control.table import write_outputs
    from costmap_data.sim.synth import SynthConfig, build_world
    from costmap_data.stage import StageRun

    if config.costmap is CostmapSource.model and run_dir is None:  # checked before anything is written
        raise ControlError("--costmap model needs a training RUN folder", hint="costmap-data drive RUN --costmap model")
    if run_dir is not None and not (Path(run_dir) / "checkpoints").is_dir():
        raise ControlError("no checkpoints/ in the run folder: not a training run", path=run_dir,
                           hint="pass the --out folder of `costmap-data train`")
    from costmap_data.control.models import SHIPPED_NNET, ControllerModel

    inputs = sorted((Path(run_dir) / "checkpoints").glob("*.pt")) if run_dir is not None else []
    if config.controller_model is ControllerModel.nn:
        inputs.append(Path(config.dynamics_model) if config.dynamics_model is not None else SHIPPED_NNET)
    record = StageRun(out_dir, "drive", config, inputs)
    if record.up_to_date and (Path(out_dir) / "summary.json").is_file():
        return None, json.loads((Path(out_dir) / "summary.json").read_text(encoding="utf-8"))
    record.begin()
    result = drive(config, run_dir, progress)
    track = build_world(SynthConfig(seed=config.world_seed, track=config.track)).track
    write_outputs(result, out_dir, track, config)
    record.complete({"laps_completed": result.summary["laps_completed"], "failures": result.summary["failures"]})
    return result, result.summary
