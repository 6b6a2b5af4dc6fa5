"""The ``synth`` stage's configuration and the seeding scheme of its runs (shared by ``synth`` and ``world``)."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, field_validator

from costmap_data.config import StageConfig
from costmap_data.sim.bagwriter import BagFormat, Topics
from costmap_data.sim.sensors import NS, GpsDropout, SensorConfig, TimeJump

SIM_HZ = 200
"""Simulation (and truth) rate: the vehicle, the driver and the IMU run on this grid."""
RUN_SPACING_NS = 3600 * NS
"""Run ``i`` starts ``i`` hours after ``start_time_ns`` (a fixed, wall-clock-free stamp)."""
DEFAULT_START_NS = 1_496_329_200 * NS
"""2017-06-01T15:00:00Z, the season of the paper's data."""

# SeedSequence streams of one run (never renumber: that would change every synthetic data set)
_DRAW, _DRIVER, _SENSORS, _APPEARANCE, _RENDER, _TIMING, _HARDER = range(7)

STAGE = "synth"


class RunDirection(str, Enum):
    """How the runs' directions of travel are chosen."""

    alternate = "alternate"
    ccw = "ccw"
    cw = "cw"
    random = "random"


class TrackSource(str, Enum):
    """Where the runs' tracks come from."""

    builtin = "builtin"
    """One track for all runs: ``track`` (a survey file) or the built-in oval."""
    random = "random"
    """Each run draws its own procedural track and scenery (seeded by ``(seed, run)``)."""


class SynthConfig(StageConfig):
    """How ``synth`` builds its world and logs."""

    runs: int = Field(default=4, ge=1, le=1000, description="Number of runs (one bag each).")
    duration_s: float = Field(default=30.0, gt=0.5, le=3600, description="Length of each run (s).")
    camera_hz: float = Field(default=40.0, gt=0, le=200, description="Camera frame rate (Hz).")
    format: BagFormat = Field(default=BagFormat.ros1, description="Log format: ros1 (.bag, lz4), ros2 (sqlite3), mcap.")
    seed: int = Field(default=0, ge=0, description="Seed of everything random; run i uses (seed, i).")
    track: Path | None = Field(
        default=None, description="Survey to drive on (npz/GeoJSON/cost map); None: built-in track."
    )
    tracks: TrackSource = Field(
        default=TrackSource.builtin, description="builtin: one track (track or the built-in); random: one "
        "procedural track per run, surveys in OUT/survey/<run>/.")
    track_lap_range: tuple[float, float] = Field(
        default=(50.0, 300.0), description="Random tracks: centreline lap range (m).")
    track_width_range: tuple[float, float] = Field(
        default=(2.0, 6.0), description="Random tracks: width range along the lap (m).")
    terrain_rms_m: tuple[float, float] = Field(
        default=(0.01, 0.12), description="Harder worlds: RMS ground undulation drawn log-uniform in this range "
        "(m; wavelengths 15-60 m; (0, 0): flat).")
    harder: bool | None = Field(
        default=None, description="Varied surfaces, boundaries, scenery; cast shadows, motion blur, lens dirt, "
        "exposure/white-balance drift, JPEG 55-95; survey error. None: on with tracks random.")
    image_size: tuple[int, int] = Field(
        default=(1280, 1024), description="Camera image size (width, height) in pixels."
    )
    workers: int = Field(
        default=0, ge=0, le=256, description="Processes rendering runs at once; 0: one per core (output unchanged)."
    )
    speed_range: tuple[float, float] = Field(default=(3.0, 8.0), description="Per-run target speed range (m/s).")
    direction: RunDirection = Field(
        default=RunDirection.alternate, description="Run direction: alternate ccw/cw, ccw, cw, random."
    )
    jpeg_quality: int = Field(default=90, ge=10, le=100, description="JPEG quality of the logged images.")
    camera_offset_ms: float = Field(
        default=0.0, ge=-1000, le=1000, description="Injected camera - IMU clock offset (ms): header = capture + offset"
    )
    camera_phase_ms: float = Field(
        default=2.0, ge=0, description="Capture time of frame 0 after the run start (ms), between IMU samples."
    )
    camera_time_jump: TimeJump | None = Field(
        default=None, description="Optional step of the camera clock (sync tests)."
    )
    gps_dropouts: list[GpsDropout] = Field(default_factory=list, description="Optional GPS outages (sync tests).")
    start_time_ns: int = Field(
        default=DEFAULT_START_NS, ge=0, description="Stamp of run 0's start (ns since the epoch)."
    )
    costmap_pixels_per_meter: float = Field(
        default=20.0, gt=0, le=200, description="Resolution of survey/costmap.npz (px/m)."
    )
    costmap_margin_m: float = Field(default=5.0, ge=0, description="Margin around the track in survey/costmap.npz (m).")
    sensors: SensorConfig = Field(default_factory=SensorConfig, description="Sensor rates, noise, latencies.")
    topics: Topics = Field(default_factory=Topics, description="Topic names and frame ids.")

    @field_validator("image_size")
    @classmethod
    def _check_size(cls, v: tuple[int, int]) -> tuple[int, int]:
        if v[0] < 16 or v[1] < 16 or v[0] > 8192 or v[1] > 8192:
            raise ValueError(f"image size {v[0]}x{v[1]} must be between 16x16 and 8192x8192")
        return v

    @field_validator("track_lap_range", "track_width_range")
    @classmethod
    def _check_ranges(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not (0.5 <= v[0] <= v[1] <= 2000.0):
            raise ValueError(f"range {v} must satisfy 0.5 <= low <= high <= 2000 m")
        return v

    @property
    def random_tracks(self) -> bool:
        return self.tracks == TrackSource.random

    @property
    def harder_world(self) -> bool:
        """Whether runs get the varied scenery, appearance and geometry (default: with random tracks)."""
        return self.random_tracks if self.harder is None else self.harder

    @property
    def per_run_worlds(self) -> bool:
        """Whether every run builds its own world: random tracks, or a harder world (its own scenery, camera
        mount, as-built edges and terrain per run, on the shared survey)."""
        return self.random_tracks or self.harder_world

    @field_validator("speed_range")
    @classmethod
    def _check_speeds(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not (0.5 <= v[0] <= v[1] <= 15.0):
            raise ValueError(f"speed range {v} must satisfy 0.5 <= low <= high <= 15 m/s")
        return v

    def content(self) -> dict[str, Any]:
        """The fields that decide the output (everything but ``workers``), as JSON-ready values."""
        return self.model_dump(mode="json", exclude={"workers"})



def _run_rng(seed: int, index: int, stream: int, *more: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, index, stream, *more]))
