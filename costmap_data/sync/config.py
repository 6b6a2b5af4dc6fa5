"""``SyncConfig``: every setting of the sync stage, with its unit and default."""

from __future__ import annotations

from enum import Enum
from pathlib import Path

from pydantic import Field

from costmap_data.config import StageConfig


class PoseSource(str, Enum):
    """Where the poses come from."""

    auto = "auto"  # the state estimate (odom) when the run has one, else the GPS + IMU filter
    odom = "odom"  # the state estimate, aligned to map by a rigid fit to GPS
    filter = "filter"  # GPS fixes fused with the IMU (costmap_data.sync.filter)


class AlignMode(str, Enum):
    """Degrees of freedom of the odom → map rigid fit."""

    yaw = "yaw"  # rotation about z + 3D translation (gravity-aligned odom frame, REP-105)
    full = "full"  # any 3D rotation + translation


class SyncConfig(StageConfig):
    """Settings of ``costmap-data sync`` (times in ms, distances in m)."""

    survey: Path = Field(description="Survey of the track (GeoJSON / AutoRally .npz / track_data.txt) giving map.")
    extrinsics: Path | None = Field(None, description="Rig extrinsics YAML (T_base_gps lever arm, T_base_imu).")
    camera_offset_ms: float = Field(0.0, description="Camera − pose clock offset to remove from camera stamps (ms).")
    estimate_offset: bool = Field(False, description="Estimate the camera offset from image motion vs pose yaw.")
    offset_search_ms: float = Field(200.0, gt=0, le=2000, description="Search range ± of the offset estimate (ms).")
    offset_max_frames: int = Field(1200, ge=30, description="Most consecutive frames decoded for the estimate.")
    offset_reduce: int = Field(4, description="Image downscale factor for the offset estimate (1, 2, 4 or 8).")
    offset_frame_step: int = Field(3, ge=1, le=10, description="Image motion measured between frames k and k+step.")
    offset_rows: tuple[float, float] = Field(
        (0.0, 0.5), description="Band of image rows (fractions of the height) used for image motion: distant scenery."
    )
    offset_lateral: bool = Field(
        False, description="Also regress image motion on sideways (slip) motion when estimating the offset."
    )
    max_gap_ms: float = Field(100.0, gt=0, description="Longest pose-sample gap to interpolate across (ms).")
    gps_max_gap_ms: float = Field(500.0, gt=0, description="GPS fix gap above which frames are in a dropout (ms).")
    time_jump_ms: float = Field(20.0, gt=0, description="Camera header−log time step that counts as a jump (ms).")
    pose_source: PoseSource = Field(PoseSource.auto, description="auto, odom (state estimate) or filter.")
    align_mode: AlignMode = Field(AlignMode.yaw, description="odom → map fit: yaw (4 DOF) or full (6 DOF).")
    max_align_rms_m: float = Field(1.0, gt=0, description="Refuse an odom → map fit with a larger residual RMS (m).")
    max_track_distance_m: float = Field(200.0, gt=0, description="Refuse GPS lying this far from the track (m).")
    default_gps_sigma_m: float = Field(0.05, gt=0, description="GPS σ (m) when a fix has no covariance.")
    gps_fusion: bool = Field(True, description="Refine state-estimate positions with GPS (odom velocity + RTS).")
    attitude_smoothing_s: float = Field(
        5.0, ge=0, description="Gyro-aided attitude smoothing window σ (s); 0 keeps the source attitude as is."
    )
    gps_heading: bool = Field(True, description="Level the yaw with GPS course minus the estimate's slip angle.")
    heading_min_speed_mps: float = Field(1.5, gt=0, description="Least speed for a GPS course yaw sample (m/s).")
    filter_accel_noise: float = Field(0.2, gt=0, description="Filter acceleration noise density (m/s²/√Hz).")
    filter_estimate_yaw: bool = Field(
        False, description="Filter: estimate a constant IMU yaw reference offset against GPS (else trust ENU yaw)."
    )
    workers: int = Field(1, ge=0, le=64, description="Parallel processes across runs (0 = number of cores).")
    runs: list[str] | None = Field(None, description="Only these run ids (default: every run under DATA/raw).")
