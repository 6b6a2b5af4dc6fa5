"""Closed-loop driving: MPPI on the ground-truth map or on a network's cost maps, in the synthetic world.

The true car lives in the simulator (``sim.vehicle`` at ``sim_dt``). Every camera period the renderer draws the
frame from the true pose; the network predicts its cost map at its own rate (top-down: used directly in the body
frame; image-plane: projected onto the ground through the frame's homography, white beyond the camera's field
of view). MPPI plans at 1 / ``mppi.dt`` (50 Hz) on the newest map. With a learned map the controller never sees
the absolute position: its state is the pose relative to where the newest image was taken, forward-propagated
from the (noisy) state estimate's velocities and yaw rate, plus the estimated roll and body velocities, as the
paper does. With the ground-truth map it uses the (noisy) global pose, as AutoRally does with GPS.

A failure is leaving the track (the car's reference point past the surveyed boundary, true cost >= 1) or making
no progress for ``max_lap_time_s``: as with the real car it needs an intervention, so the lap is counted as
failed and the car is put back on the centreline a little further on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from costmap_data.config import StageConfig
from costmap_data.control.config import MPPIConfig
from costmap_data.errors import ControlError
from costmap_data.track.direction import Direction

Progress = Callable[[int, int, float], None]
"""(laps done, laps wanted, simulated seconds)."""


class CostmapSource(str, Enum):
    """Which cost map MPPI plans on."""

    truth = "truth"
    model = "model"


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
    mppi: MPPIConfig = Field(default_factory=MPPIConfig, description="controller settings (AutoRally defaults)")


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


class _MapSource:
    """The cost map MPPI plans on and the state it needs, updated per camera frame and per control step."""

    def __init__(self, config: DriveConfig, world: Any, predictor: Any, device: str) -> None:
        from costmap_data.control.costs import MapCostSampler

        self.cfg = config
        self.device = device
        self.predictor = predictor
        self.truth = MapCostSampler.from_costmap(world.costmap, device=device) if predictor is None else None
        self.sampler: Any = self.truth
        self.local = np.zeros(3)  # pose relative to the newest map's frame: x, y, yaw
        self.frames = 0
        if predictor is not None:
            from costmap_data.geometry.reproject import Reprojector
            from costmap_data.geometry.topdown import TopdownGrid
            from costmap_data.sim.render import Renderer

            size = predictor.input_size
            self.renderer = Renderer(world.rig, world.track, world.costmap, world.scene, image_size=size)
            self.grid = TopdownGrid()
            rate = config.inference_hz or (40.0 if predictor.target == "topdown" else 10.0)
            self.every = max(int(round(config.camera_hz / rate)), 1)
            cam = world.rig.camera.scaled(*size)
            self.K = cam.K
            self.base_T_camera = world.rig.base_T_camera
            self.reprojector = Reprojector(self.grid, cam.K, cam.D, size, (self.grid.width, self.grid.height))

    def on_camera(self, true_state: np.ndarray, est_roll: float, appearance: Any, rng: np.random.Generator) -> None:
        """A camera frame: predict a new map when the network's period has come."""
        if self.predictor is None:
            return
        self.frames += 1
        if (self.frames - 1) % self.every:
            return
        from costmap_data.control.costs import BodyFrameCostSampler
        from costmap_data.geometry.homography import img_H_map
        from costmap_data.geometry.rotations import invert_se3, pose_matrix

        x, y, yaw, roll = true_state[:4]
        image = self.renderer.render(pose_matrix(np.array([x, y, 0.0]), np.array([roll, 0.0, yaw])),
                                     appearance, rng)
        pred = self.predictor.forward_normalised(self.predictor.norm.apply(image[None]))[0]
        if self.predictor.target == "imageplane":
            # The frame's homography in the frame where the image was taken (absolute position is not used).
            local_T_base = pose_matrix(np.zeros(3), np.array([est_roll, 0.0, 0.0]))
            h = img_H_map(self.K, invert_se3(local_T_base @ self.base_T_camera))
            pred, _ = self.reprojector.project(pred, h, local_T_base)
        self.sampler = BodyFrameCostSampler(pred, (0.0, 0.0, 0.0), self.grid.resolution, device=self.device)
        self.local[:] = 0.0

    def controller_state(self, true_state: np.ndarray, est: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """MPPI's state: (x, y, yaw) global (truth map) or relative to the newest map, then the estimate."""
        if self.predictor is None:
            xy = true_state[:2] + rng.normal(0, self.cfg.position_noise, 2)
            return np.concatenate([xy, [true_state[2]], est])
        return np.concatenate([self.local, est])

    def propagate(self, est: np.ndarray, dt: float) -> None:
        """Forward-propagate the pose relative to the newest map from the estimate (roll, vx, vy, yaw rate)."""
        if self.predictor is None:
            return
        _, vx, vy, r = est
        c, s = np.cos(self.local[2]), np.sin(self.local[2])
        self.local += np.array([(vx * c - vy * s) * dt, (vx * s + vy * c) * dt, r * dt])


def _start_state(track: Any, s: float, direction: Direction, speed: float) -> np.ndarray:
    point = track.point_at(np.array([s]))[0]
    heading = float(track.heading_at(np.array([s]))[0]) + (np.pi if direction is Direction.cw else 0.0)
    return np.array([point[0], point[1], heading, 0.0, speed, 0.0, 0.0])


def drive(config: DriveConfig, run_dir: Path | None = None, progress: Progress | None = None) -> DriveResult:
    """Drive ``config.laps`` laps; ``run_dir`` is the training run for ``costmap=model``."""
    import torch

    from costmap_data.control.dynamics import BicycleDynamics
    from costmap_data.control.mppi import MPPI
    from costmap_data.inference import Predictor, resolve_device
    from costmap_data.sim.render import Appearance
    from costmap_data.sim.synth import SynthConfig, build_world
    from costmap_data.sim.vehicle import VehicleParams, step

    if config.costmap is CostmapSource.model and run_dir is None:
        raise ControlError("--costmap model needs a training RUN folder", hint="costmap-data drive RUN --costmap model")
    if config.costmap is CostmapSource.truth:
        run_dir = None
    device = resolve_device(config.device)
    world = build_world(SynthConfig(seed=config.world_seed, track=config.track))
    track = world.track
    predictor = Predictor.load(run_dir, device) if run_dir is not None else None
    source = _MapSource(config, world, predictor, device)
    mppi_cfg = config.mppi.model_copy(update={"desired_speed": config.target_speed, "seed": config.seed})
    params = VehicleParams()
    controller = MPPI(mppi_cfg, BicycleDynamics(params), device)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0xD81E]))
    appearance = Appearance.sample(np.random.default_rng(np.random.SeedSequence([config.seed, 0xA99])))
    render_rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0x4E4D]))
    sign = 1.0 if config.direction is Direction.ccw else -1.0
    length = float(track.length)

    dt = mppi_cfg.dt
    substeps = max(int(round(dt / config.sim_dt)), 1)
    camera_period = 1.0 / config.camera_hz
    state = _start_state(track, 0.0, config.direction, config.restart_speed)
    s_prev = float(track.nearest(state[None, :2]).s[0])
    progress_m, lap_start_t, t, next_camera = 0.0, 0.0, 0.0, 0.0
    lap_speeds: list[float] = []
    lap_costs: list[float] = []
    result = DriveResult()
    trajectory: list[tuple[float, float, float]] = []
    true_cost = world.costmap.sample

    def finish_lap(failure: str) -> None:
        result.laps.append(Lap(len(result.laps) + 1, t - lap_start_t, max(lap_speeds, default=0.0),
                               min(lap_costs, default=float("nan")), max(lap_costs, default=float("nan")),
                               failure))
        lap_speeds.clear()
        lap_costs.clear()

    with torch.no_grad():
        while len(result.laps) < config.laps:
            if t >= next_camera - 1e-9:
                est_roll = state[3] + rng.normal(0, config.roll_noise)
                source.on_camera(state, est_roll, appearance, render_rng)
                next_camera += camera_period
            est = np.array([state[3] + rng.normal(0, config.roll_noise),
                            state[4] + rng.normal(0, config.velocity_noise),
                            state[5] + rng.normal(0, config.velocity_noise),
                            state[6] + rng.normal(0, config.yaw_rate_noise)])
            u = controller.command(source.controller_state(state, est, rng), source.sampler)
            for _ in range(substeps):
                state = np.asarray(step(state, u, params, config.sim_dt), np.float64)
            source.propagate(est, dt)
            t += dt
            if not np.all(np.isfinite(state)):
                raise ControlError(f"the simulated car's state became non-finite at t={t:.2f} s: {state.tolist()}")
            speed = float(np.hypot(state[4], state[5]))
            cost = float(true_cost(np.array([state[0]]), np.array([state[1]]))[0])
            lap_speeds.append(speed)
            lap_costs.append(cost)
            trajectory.append((state[0], state[1], speed))
            s_now = float(track.nearest(state[None, :2]).s[0])
            ds = (s_now - s_prev + length / 2) % length - length / 2
            progress_m += sign * ds
            s_prev = s_now
            failure = "left_track" if cost >= 1.0 else "stalled" if t - lap_start_t > config.max_lap_time_s else ""
            if failure:
                result.failures_xy.append((float(state[0]), float(state[1])))
                finish_lap(failure)
                s_new = s_now + sign * config.restart_ahead_m
                state = _start_state(track, s_new % length, config.direction, config.restart_speed)
                s_prev = float(track.nearest(state[None, :2]).s[0])
                controller.reset()
                source.sampler = source.truth if predictor is None else source.sampler
                progress_m, lap_start_t = 0.0, t
                next_camera = t  # a fresh image at once
            elif progress_m >= length:
                finish_lap("")
                progress_m -= length
                lap_start_t = t
            if progress is not None and len(trajectory) % 50 == 0:
                progress(len(result.laps), config.laps, t)

    done = [lap for lap in result.laps if not lap.failure]
    result.trajectory = np.array(trajectory)
    result.summary = {
        "costmap": config.costmap.value,
        "target": predictor.target if predictor is not None else "truth",
        "run": str(run_dir) if run_dir is not None else None,
        "target_speed": config.target_speed,
        "direction": config.direction.value,
        "laps_attempted": len(result.laps),
        "laps_completed": len(done),
        "failures": len(result.laps) - len(done),
        "failure_reasons": sorted({lap.failure for lap in result.laps if lap.failure}),
        "avg_lap_s": float(np.mean([lap.time_s for lap in done])) if done else None,
        "best_lap_s": float(min(lap.time_s for lap in done)) if done else None,
        "top_speed_mps": float(max((lap.top_speed_mps for lap in result.laps), default=0.0)),
        "simulated_s": t,
        "mppi": {"rollouts": mppi_cfg.rollouts, "horizon": mppi_cfg.horizon, "dt": mppi_cfg.dt},
    }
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
    checkpoints = sorted((Path(run_dir) / "checkpoints").glob("*.pt")) if run_dir is not None else []
    record = StageRun(out_dir, "drive", config, checkpoints)
    if record.up_to_date and (Path(out_dir) / "summary.json").is_file():
        return None, json.loads((Path(out_dir) / "summary.json").read_text(encoding="utf-8"))
    record.begin()
    result = drive(config, run_dir, progress)
    track = build_world(SynthConfig(seed=config.world_seed, track=config.track)).track
    write_outputs(result, out_dir, track, config)
    record.complete({"laps_completed": result.summary["laps_completed"], "failures": result.summary["failures"]})
    return result, result.summary
