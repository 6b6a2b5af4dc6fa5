"""The pose track of a run in ``map``: the aligned (and refined) state estimate, or the GPS + IMU filter."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from costmap_data.errors import SyncError
from costmap_data.geometry.rotations import quat_continuous, quat_from_rot, quat_multiply, quat_normalize, quat_rotate
from costmap_data.sync.align import align_odom_to_map, fix_weights, gps_to_map
from costmap_data.sync.config import PoseSource, SyncConfig
from costmap_data.sync.filter import GpsFixes, ImuSeries, fuse_gps_imu
from costmap_data.sync.inputs import RawRun, RigInfo, SurveyInfo
from costmap_data.sync.interp import PoseTrack
from costmap_data.sync.refine import fuse_velocity_gps, gps_heading, gyro_smoothed_attitude
from costmap_data.types import F64, I64


@dataclass
class GpsData:
    """Every GPS message of the run: stamps, status, antenna position in ``map``, σ per axis, validity."""

    stamp_ns: I64
    status: NDArray[np.int8]
    position: F64
    sigma: F64
    weight: F64
    valid: NDArray[np.bool_]

    def fixes(self) -> GpsFixes:
        """The valid fixes only."""
        v = self.valid
        return GpsFixes(self.stamp_ns[v], self.position[v], self.sigma[v])


@dataclass
class MapTrack:
    """The run's poses in ``map`` and how they were made (for the report)."""

    track: PoseTrack
    source: str
    odom_to_map_rms_m: float | None = None
    map_T_odom: F64 | None = None
    details: dict[str, Any] = field(default_factory=dict)


def gps_data(raw: RawRun, survey: SurveyInfo, config: SyncConfig) -> GpsData | None:
    """The run's GPS group in ``map`` (None when the run has no GPS)."""
    g = raw.series.get("gps")
    if g is None or len(g.get("stamp_ns", [])) == 0:
        return None
    n = len(g["stamp_ns"])
    pos = gps_to_map(g["latitude"], g["longitude"], g["altitude"], survey.datum)
    status = np.asarray(g.get("status", np.zeros(n)), dtype=np.int8)
    cov = g.get("position_covariance")
    ctype = g.get("position_covariance_type")
    weight = fix_weights(cov, ctype, n, config.default_gps_sigma_m)
    sigma = np.full((n, 3), config.default_gps_sigma_m)
    if cov is not None:
        c = np.asarray(cov, dtype=np.float64).reshape(n, 9)[:, [0, 4, 8]]
        known = np.all(np.isfinite(c) & (c > 0), axis=1)
        if ctype is not None:
            known &= np.asarray(ctype) > 0
        sigma[known] = np.sqrt(c[known])
    valid = (status >= 0) & np.isfinite(pos).all(1)
    return GpsData(np.asarray(g["stamp_ns"], dtype=np.int64), status, pos, sigma, weight, valid)


def _imu(raw: RawRun) -> ImuSeries | None:
    g = raw.series.get("imu")
    if g is None or len(g.get("stamp_ns", [])) < 10:
        return None
    return ImuSeries(np.asarray(g["stamp_ns"], np.int64), np.asarray(g["orientation"], np.float64),
                     np.asarray(g["angular_velocity"], np.float64), np.asarray(g["linear_acceleration"], np.float64))


def odom_track(raw: RawRun) -> PoseTrack | None:
    """The state estimate as a pose track in its ``odom`` frame (world velocity from the child-frame twist)."""
    g = raw.series.get("odom")
    if g is None or len(g.get("stamp_ns", [])) < 2:
        return None
    raw_q = np.asarray(g["orientation"], np.float64)
    bad = ~(np.linalg.norm(raw_q, axis=-1) > 1e-12)  # zero (an estimator not yet initialised) or NaN
    if np.any(bad):
        raise SyncError(f"run {raw.run}: {int(bad.sum())} of {len(bad)} state-estimate orientations (odom group) "
                        f"are zero or non-finite quaternions, the first at sample {int(np.argmax(bad))}",
                        path=raw.raw_dir, hint="trim the log to where the estimator publishes an attitude, or use "
                        "pose_source 'filter' (GPS + IMU)")
    q = quat_continuous(quat_normalize(raw_q))
    vel = g.get("linear_velocity")
    world_vel = None if vel is None else quat_rotate(q, np.asarray(vel, np.float64))
    ang = g.get("angular_velocity")
    return PoseTrack(np.asarray(g["stamp_ns"], np.int64), np.asarray(g["position"], np.float64), q,
                     velocity=world_vel, angular_velocity=None if ang is None else np.asarray(ang, np.float64))


def map_track(raw: RawRun, survey: SurveyInfo, rig: RigInfo, config: SyncConfig, gps: GpsData | None) -> MapTrack:
    """Build the run's pose track in ``map`` according to ``config.pose_source`` (module docstring)."""
    odom = odom_track(raw)
    imu = _imu(raw)
    where = f"run {raw.run}"
    source = config.pose_source
    if source == PoseSource.auto:
        source = PoseSource.odom if odom is not None else PoseSource.filter
    if gps is None or gps.valid.sum() < 3:
        raise SyncError(f"{where} has {0 if gps is None else int(gps.valid.sum())} valid GPS fixes: its poses "
                        "cannot be put into the survey's map frame", path=raw.raw_dir,
                        hint="sync needs a GPS topic (sensor_msgs/NavSatFix) with fixes (status >= 0)")
    if source == PoseSource.odom:
        if odom is None:
            raise SyncError(f"{where} has no state estimate (odom group)", path=raw.raw_dir,
                            hint="use pose_source 'filter' (GPS + IMU) or 'auto'")
        return _from_odom(odom, imu, gps, survey, rig, config, where)
    if imu is None:
        raise SyncError(f"{where} has neither a state estimate nor an IMU: no attitude for the poses",
                        path=raw.raw_dir)
    cov = raw.series["imu"].get("orientation_covariance")
    norms = np.linalg.norm(imu.orientation, axis=1)
    if (cov is not None and np.all(np.asarray(cov)[:, 0] == -1)) or not np.all(np.abs(norms - 1) < 0.1):
        raise SyncError(f"{where}: the IMU reports no orientation (orientation_covariance[0] = -1 or zero "
                        "quaternions) and there is no state estimate, so the poses have no attitude",
                        path=raw.raw_dir, hint="log the state estimate (nav_msgs/Odometry) or an IMU with orientation")
    fused = fuse_gps_imu(imu, gps.fixes(), imu_R_base=rig.imu_R_base, base_p_gps=rig.base_p_gps,
                         accel_noise=config.filter_accel_noise, estimate_yaw=config.filter_estimate_yaw)
    return MapTrack(fused.track, "filter", details={"imu_yaw_offset_deg": float(np.degrees(fused.yaw_offset))})


def _from_odom(odom: PoseTrack, imu: ImuSeries | None, gps: GpsData, survey: SurveyInfo, rig: RigInfo,
               config: SyncConfig, where: str) -> MapTrack:
    v = gps.valid
    fit = align_odom_to_map(
        odom, gps.stamp_ns[v], gps.position[v], gps.weight[v], base_p_gps=rig.base_p_gps,
        mode=config.align_mode.value, max_rms_m=config.max_align_rms_m, track_bounds=survey.bounds,
        max_track_distance_m=config.max_track_distance_m, where=where,
    )
    rot = fit.dst_T_src[:3, :3]
    q_fit = quat_from_rot(rot)
    pos = odom.position @ rot.T + fit.dst_T_src[:3, 3]
    quat = quat_continuous(quat_multiply(np.broadcast_to(q_fit, odom.quaternion.shape), odom.quaternion))
    vel = None if odom.velocity is None else odom.velocity @ rot.T
    ang = odom.angular_velocity
    details: dict[str, Any] = {"align_mode": fit.mode, "odom_to_map_yaw_deg": float(np.degrees(fit.yaw)),
                               "odom_to_map_rms_xy_m": fit.rms_xy_m, "gps_fixes_used": int(fit.used.sum())}
    if imu is not None and config.attitude_smoothing_s > 0:
        q_base_imu = quat_from_rot(rig.imu_R_base.T)
        gyro = quat_rotate(np.broadcast_to(q_base_imu, (len(imu.stamp_ns), 4)), imu.angular_velocity)
        heading = None
        if config.gps_heading and vel is not None:
            heading = gps_heading(PoseTrack(odom.stamp_ns, pos, quat, velocity=vel, angular_velocity=ang),
                                  gps.fixes(), base_p_gps=rig.base_p_gps, min_speed=config.heading_min_speed_mps)
            details["gps_heading_samples"] = len(heading[0])
        quat, gyro_rates, bias = gyro_smoothed_attitude(odom.stamp_ns, quat, imu.stamp_ns, gyro,
                                                        config.attitude_smoothing_s, heading)
        if ang is None:
            ang = gyro_rates
        details["gyro_bias_rad_s"] = [float(b) for b in bias]
    track = PoseTrack(odom.stamp_ns, pos, quat, velocity=vel, angular_velocity=ang)
    if config.gps_fusion and vel is not None:
        pos, _ = fuse_velocity_gps(track, gps.fixes(), base_p_gps=rig.base_p_gps)
        track = PoseTrack(odom.stamp_ns, pos, quat, velocity=vel, angular_velocity=ang)
        details["gps_fusion"] = True
    return MapTrack(track, "odom", odom_to_map_rms_m=fit.rms_m, map_T_odom=fit.dst_T_src, details=details)
