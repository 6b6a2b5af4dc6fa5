"""Simulated sensors: what an AutoRally-like car logs while driving a known (true) trajectory.

Input is the true trajectory sampled on the simulation grid (200 Hz, :class:`Trajectory`); output is one stream per
sensor, as plain arrays (the ROS messages are built from them in :mod:`costmap_data.sim.bagwriter`):

- IMU (``/imu/imu``, 200 Hz, frame ``imu``): orientation ``map <- imu`` with small attitude noise and a slowly
  wandering heading error; angular rate in the IMU frame with white noise and a random-walk bias; specific force
  ``f = a - g`` in the IMU frame (so ``+9.81`` m/s² along z at rest), lever arm included, white noise + bias.
- GPS (``/gpsRoverStatus``, 10 Hz, frame ``gps``): the antenna's WGS84 position through pyproj with RTK-like
  noise (≈1 cm white + a slow ≈0.5 cm wander horizontally, ≈2 cm vertically), diagonal covariance, GBAS (RTK)
  fix status; optional dropouts (no messages at all during them).
- State estimate (``/pose_estimate``, 50 Hz, ``odom`` → ``base_link``): the pose in a local ``odom`` frame whose
  origin is the first GPS fix (as AutoRally's estimator; it is *not* the survey's ``map`` frame, and may be
  rotated by a small yaw), smooth few-cm errors that grow during GPS dropouts; twist in ``base_link``.
- Chassis (``/chassisState``, 50 Hz): the commanded steering and throttle (brake = negative throttle).
- Camera timing (40 Hz): true capture times, header stamps on the camera's clock (``capture + offset``, plus an
  optional jump) and log (receive) times.

Header stamps are on the vehicle's clock (the IMU's, = true time), except the camera's; log times are the header
stamp (true time) plus a per-sensor transport latency with a little jitter, so they never precede the
measurement. Everything is drawn from the generator passed in: same generator state, same streams.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from costmap_data.config import StageConfig
from costmap_data.geometry.rotations import (
    invert_se3,
    quat_from_rot,
    rot_from_rpy,
    se3,
    transform_points,
)
from costmap_data.types import F64, I64

if TYPE_CHECKING:
    from costmap_data.geometry.geodesy import Datum


GRAVITY = 9.80665
"""Standard gravity (m/s²); the map frame's z axis points up, gravity is ``(0, 0, -GRAVITY)``."""

NS = 1_000_000_000

STATUS_NO_FIX, STATUS_FIX, STATUS_SBAS_FIX, STATUS_GBAS_FIX = -1, 0, 1, 2
SERVICE_GPS = 1
COVARIANCE_TYPE_DIAGONAL_KNOWN = 2


class GpsDropout(StageConfig):
    """A span of the run with no GPS fixes at all (receiver silent)."""

    start_s: float = Field(ge=0.0, description="Start of the dropout, seconds after the run starts.")
    duration_s: float = Field(gt=0.0, description="Length of the dropout in seconds.")


class TimeJump(StageConfig):
    """A step of the camera's clock: header stamps of frames captured at or after ``at_s`` move by ``jump_ms``."""

    at_s: float = Field(ge=0.0, description="When the camera clock steps, seconds after the run starts.")
    jump_ms: float = Field(description="Size of the step in milliseconds (may be negative).")


class SensorConfig(StageConfig):
    """Rates, noise and latencies of the simulated sensors (defaults: AutoRally-like, Microstrain IMU, RTK GPS)."""

    imu_hz: float = Field(default=200.0, gt=0, le=1000, description="IMU message rate (Hz).")
    gps_hz: float = Field(default=10.0, gt=0, le=100, description="GPS fix rate (Hz).")
    odom_hz: float = Field(default=50.0, ge=50, le=1000, description="State estimate (nav_msgs/Odometry) rate (Hz).")
    chassis_hz: float = Field(default=50.0, gt=0, le=1000, description="Chassis state rate (Hz).")
    gyro_noise_density: float = Field(default=1e-3, ge=0, description="Gyro white noise density (rad/s/sqrt(Hz)).")
    gyro_bias_sigma: float = Field(default=1e-3, ge=0, description="Gyro turn-on bias std per axis (rad/s).")
    gyro_bias_walk: float = Field(default=1e-4, ge=0, description="Gyro bias random walk (rad/s/sqrt(s)).")
    accel_noise_density: float = Field(
        default=2e-2, ge=0, description="Accelerometer white noise density (m/s²/sqrt(Hz))."
    )
    accel_bias_sigma: float = Field(default=0.05, ge=0, description="Accelerometer turn-on bias std per axis (m/s²).")
    accel_bias_walk: float = Field(default=1e-3, ge=0, description="Accelerometer bias random walk (m/s²/sqrt(s)).")
    imu_tilt_sigma_deg: float = Field(default=0.2, ge=0, description="IMU roll/pitch error std (deg), slowly varying.")
    imu_heading_sigma_deg: float = Field(default=0.5, ge=0, description="IMU heading error std (deg), slowly varying.")
    gps_sigma_h_m: float = Field(default=0.01, ge=0, description="GPS white horizontal noise std per axis (m).")
    gps_sigma_v_m: float = Field(default=0.02, ge=0, description="GPS white vertical noise std (m).")
    gps_wander_m: float = Field(default=0.005, ge=0, description="GPS slowly varying (60 s) horizontal error std (m).")
    odom_position_sigma_m: float = Field(default=0.02, ge=0, description="State estimate position error std (m).")
    odom_heading_sigma_deg: float = Field(default=0.3, ge=0, description="State estimate heading error std (deg).")
    odom_tilt_sigma_deg: float = Field(default=0.2, ge=0, description="State estimate roll/pitch error std (deg).")
    odom_velocity_sigma: float = Field(default=0.02, ge=0, description="State estimate body velocity noise std (m/s).")
    odom_rate_sigma: float = Field(default=0.005, ge=0, description="State estimate angular rate noise std (rad/s).")
    odom_drift_mps: float = Field(
        default=0.05, ge=0, description="Position drift speed of the state estimate while GPS is out (m/s)."
    )
    odom_yaw_deg: float = Field(
        default=0.0, ge=-10, le=10, description="Yaw of the odom frame relative to map (deg); origin: the first fix."
    )
    latency_ms: dict[str, float] = Field(
        default_factory=lambda: {"imu": 1.0, "gps": 40.0, "odom": 3.0, "chassis": 1.0, "camera": 12.0},
        description="Transport latency per sensor (ms): log time = measurement time + latency + jitter.",
    )
    latency_jitter_ms: float = Field(
        default=0.3, ge=0, description="Std of the log-time jitter added to each message (ms)."
    )


@dataclass
class Trajectory:
    """The true motion of ``base_link`` sampled at stamps ``t_ns`` (N,), vehicle clock = true time.

    ``position`` (N, 3) m and ``rpy`` (N, 3) rad are map←base_link; ``velocity_map`` and ``acceleration_map``
    (N, 3) are of the base_link origin in ``map`` (m/s, m/s², gravity excluded); ``angular_velocity_body`` (N, 3)
    rad/s is in base_link; ``steering``, ``throttle`` (N,) are the controls applied, normalised to [-1, 1].
    """

    t_ns: I64
    position: F64
    rpy: F64
    velocity_map: F64
    acceleration_map: F64
    angular_velocity_body: F64
    steering: F64
    throttle: F64

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def t_s(self) -> F64:
        """Seconds since the first sample."""
        return (self.t_ns - self.t_ns[0]).astype(np.float64) / NS

    def rotation(self) -> F64:
        """``map_R_base`` (N, 3, 3)."""
        return rot_from_rpy(self.rpy)

    def quaternion(self) -> F64:
        """map←base_link quaternions (N, 4) xyzw."""
        return quat_from_rot(self.rotation())

    def velocity_body(self) -> F64:
        """Velocity of the base_link origin in base_link (N, 3) m/s."""
        return np.einsum("nji,nj->ni", self.rotation(), self.velocity_map)

    def sample(self, t_ns: I64) -> Trajectory:
        """The trajectory at stamps ``t_ns`` (inside the sampled span).

        Positions use cubic Hermite interpolation with the velocities, angles a Hermite spline with their rates
        (yaw unwrapped), the rest linear interpolation; at 200 Hz this is sub-millimetre exact.
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if t_ns.size and (t_ns.min() < self.t_ns[0] or t_ns.max() > self.t_ns[-1]):
            raise ValueError("sample times outside the trajectory")
        idx = np.clip(np.searchsorted(self.t_ns, t_ns, side="right") - 1, 0, len(self) - 2)
        t0, t1 = self.t_ns[idx], self.t_ns[idx + 1]
        h = (t1 - t0).astype(np.float64) / NS
        s = ((t_ns - t0).astype(np.float64) / NS / h)[:, None]

        def hermite(p: F64, dp: F64) -> F64:
            h00 = 2 * s**3 - 3 * s**2 + 1
            h10 = s**3 - 2 * s**2 + s
            h01 = -2 * s**3 + 3 * s**2
            h11 = s**3 - s**2
            hh = h[:, None]
            return h00 * p[idx] + h10 * hh * dp[idx] + h01 * p[idx + 1] + h11 * hh * dp[idx + 1]

        def lerp(a: F64) -> F64:
            a2 = a if a.ndim == 2 else a[:, None]
            out = (1 - s) * a2[idx] + s * a2[idx + 1]
            return out if a.ndim == 2 else out[:, 0]

        rpy = self.rpy.copy()
        rpy[:, 2] = np.unwrap(rpy[:, 2])
        rpy_rate = euler_rates(self.rpy, self.angular_velocity_body)
        out_rpy = hermite(rpy, rpy_rate)
        out_rpy[:, 2] = np.angle(np.exp(1j * out_rpy[:, 2]))
        return Trajectory(
            t_ns=t_ns.copy(),
            position=hermite(self.position, self.velocity_map),
            rpy=out_rpy,
            velocity_map=hermite(self.velocity_map, self.acceleration_map),
            acceleration_map=lerp(self.acceleration_map),
            angular_velocity_body=lerp(self.angular_velocity_body),
            steering=lerp(self.steering),
            throttle=lerp(self.throttle),
        )


def euler_rates(rpy: F64, omega_body: F64) -> F64:
    """Euler angle rates (N, 3) (droll, dpitch, dyaw) of body angular velocities (N, 3), Z-Y-X convention."""
    r, p = rpy[:, 0], rpy[:, 1]
    sr, cr, cp, tp = np.sin(r), np.cos(r), np.cos(p), np.tan(p)
    wx, wy, wz = omega_body[:, 0], omega_body[:, 1], omega_body[:, 2]
    return np.stack([wx + (sr * wy + cr * wz) * tp, cr * wy - sr * wz, (sr * wy + cr * wz) / cp], axis=-1)


def body_rates(rpy: F64, rpy_rate: F64) -> F64:
    """Body angular velocities (N, 3) of Euler angles and their rates (inverse of :func:`euler_rates`)."""
    r, p = rpy[:, 0], rpy[:, 1]
    dr, dp, dy = rpy_rate[:, 0], rpy_rate[:, 1], rpy_rate[:, 2]
    sr, cr, sp, cp = np.sin(r), np.cos(r), np.sin(p), np.cos(p)
    return np.stack([dr - sp * dy, cr * dp + sr * cp * dy, -sr * dp + cr * cp * dy], axis=-1)


def _gauss_markov(rng: np.random.Generator, n: int, dim: int, sigma: float, tau_s: float, dt_s: float) -> F64:
    """A stationary first-order Gauss-Markov process (n, dim) with std ``sigma`` and correlation time ``tau_s``."""
    a = float(np.exp(-dt_s / tau_s))
    w = rng.standard_normal((n, dim)) * sigma
    out = np.empty((n, dim))
    out[0] = w[0]
    b = float(np.sqrt(1 - a * a))
    for k in range(1, n):  # n is at most a few thousand per stream
        out[k] = a * out[k - 1] + b * w[k]
    return out


def _random_walk(rng: np.random.Generator, n: int, dim: int, start_sigma: float, walk: float, dt_s: float) -> F64:
    start = rng.standard_normal(dim) * start_sigma
    steps = rng.standard_normal((n, dim)) * walk * np.sqrt(dt_s)
    steps[0] = 0.0
    return start + np.cumsum(steps, axis=0)


def _small_rotations(angles: F64) -> F64:
    """Rotation matrices (N, 3, 3) of small roll/pitch/yaw errors (N, 3) rad."""
    return rot_from_rpy(angles)


def _stamps(t0_ns: int, duration_s: float, hz: float, phase_ns: int = 0) -> I64:
    """Regular stamps ``t0 + phase + k / hz`` that lie inside ``[t0, t0 + duration]``."""
    period_ns = NS / hz
    n = int(np.floor((duration_s * NS - phase_ns) / period_ns + 1e-9)) + 1
    return t0_ns + phase_ns + np.round(np.arange(n) * period_ns).astype(np.int64)


def _log_times(rng: np.random.Generator, stamp_ns: I64, latency_ms: float, jitter_ms: float) -> I64:
    jitter = np.abs(rng.standard_normal(stamp_ns.shape)) * jitter_ms
    return stamp_ns + np.round((latency_ms + jitter) * 1e6).astype(np.int64)


@dataclass
class ImuStream:
    """IMU messages: ``orientation`` (N, 4) xyzw map←imu, ``angular_velocity`` (N, 3) rad/s and
    ``linear_acceleration`` (N, 3) m/s² (specific force) in the IMU frame; flat 3×3 covariances."""

    stamp_ns: I64
    log_time_ns: I64
    orientation: F64
    angular_velocity: F64
    linear_acceleration: F64
    orientation_covariance: F64
    angular_velocity_covariance: F64
    linear_acceleration_covariance: F64


@dataclass
class GpsStream:
    """GPS fixes of the antenna: WGS84 degrees / ellipsoid height (N,), status, ENU covariance (9,) m²."""

    stamp_ns: I64
    log_time_ns: I64
    latitude: F64
    longitude: F64
    altitude: F64
    status: NDArray[np.int8]
    service: int
    position_covariance: F64
    position_covariance_type: int
    antenna_map: F64
    """The measured antenna positions in ``map`` (N, 3), before conversion to WGS84 (kept for the odom origin)."""


@dataclass
class OdomStream:
    """State estimates: pose of base_link in ``odom`` (N, 3) + (N, 4) xyzw, twist in base_link (N, 3) each."""

    stamp_ns: I64
    log_time_ns: I64
    position: F64
    orientation: F64
    linear_velocity: F64
    angular_velocity: F64
    pose_covariance: F64
    twist_covariance: F64
    map_T_odom: F64


@dataclass
class ChassisStream:
    """Chassis state: normalised ``steering``, ``throttle`` in [-1, 1] and ``front_brake`` in [0, 1] (N,)."""

    stamp_ns: I64
    log_time_ns: I64
    steering: F64
    throttle: F64
    front_brake: F64


@dataclass
class CameraTiming:
    """When each frame was captured (``capture_ns``, true time), stamped (header, camera clock) and logged."""

    capture_ns: I64
    stamp_ns: I64
    log_time_ns: I64


@dataclass
class SensorLog:
    """Every sensor stream of one run."""

    imu: ImuStream
    gps: GpsStream
    odom: OdomStream
    chassis: ChassisStream
    camera: CameraTiming


def _diag9(sig: F64) -> F64:
    return np.diag(np.asarray(sig, dtype=np.float64) ** 2).reshape(9)


def simulate_imu(traj: Trajectory, cfg: SensorConfig, base_T_imu: F64, rng: np.random.Generator) -> ImuStream:
    """IMU readings at ``cfg.imu_hz`` from ``traj`` (see the module docs for the model)."""
    t0, duration = int(traj.t_ns[0]), (traj.t_ns[-1] - traj.t_ns[0]) / NS
    stamps = _stamps(t0, duration, cfg.imu_hz)
    tr = traj.sample(stamps)
    n, dt = len(stamps), 1.0 / cfg.imu_hz
    map_R_base = tr.rotation()
    base_R_imu = base_T_imu[:3, :3]
    lever = base_T_imu[:3, 3]
    omega_b = tr.angular_velocity_body
    alpha_b = np.gradient(omega_b, tr.t_s, axis=0) if n > 1 else np.zeros_like(omega_b)
    acc_b = np.einsum("nji,nj->ni", map_R_base, tr.acceleration_map)
    acc_b = acc_b + np.cross(alpha_b, lever) + np.cross(omega_b, np.cross(omega_b, lever))
    gravity_b = np.einsum("nji,j->ni", map_R_base, np.array([0.0, 0.0, GRAVITY]))
    f_b = acc_b + gravity_b  # specific force a - g, with g = (0, 0, -GRAVITY)
    f_imu = f_b @ base_R_imu
    w_imu = omega_b @ base_R_imu

    gyro_sigma = cfg.gyro_noise_density * np.sqrt(cfg.imu_hz)
    accel_sigma = cfg.accel_noise_density * np.sqrt(cfg.imu_hz)
    gyro_bias = _random_walk(rng, n, 3, cfg.gyro_bias_sigma, cfg.gyro_bias_walk, dt)
    accel_bias = _random_walk(rng, n, 3, cfg.accel_bias_sigma, cfg.accel_bias_walk, dt)
    w_meas = w_imu + gyro_bias + rng.standard_normal((n, 3)) * gyro_sigma
    f_meas = f_imu + accel_bias + rng.standard_normal((n, 3)) * accel_sigma

    tilt, heading = np.deg2rad(cfg.imu_tilt_sigma_deg), np.deg2rad(cfg.imu_heading_sigma_deg)
    err = _gauss_markov(rng, n, 3, 1.0, 5.0, dt) * np.array([tilt, tilt, heading])
    map_R_imu = np.einsum("nij,jk->nik", map_R_base, base_R_imu)
    # heading error rotates about map z (left), tilt errors about the sensor's own axes (right)
    yaw_err = rot_from_rpy(np.stack([np.zeros(n), np.zeros(n), err[:, 2]], axis=-1))
    tilt_err = rot_from_rpy(np.stack([err[:, 0], err[:, 1], np.zeros(n)], axis=-1))
    q_meas = quat_from_rot(yaw_err @ map_R_imu @ tilt_err)
    return ImuStream(
        stamp_ns=stamps,
        log_time_ns=_log_times(rng, stamps, cfg.latency_ms.get("imu", 0.0), cfg.latency_jitter_ms),
        orientation=q_meas,
        angular_velocity=w_meas,
        linear_acceleration=f_meas,
        orientation_covariance=_diag9(np.array([tilt, tilt, heading])),
        angular_velocity_covariance=_diag9(np.full(3, gyro_sigma)),
        linear_acceleration_covariance=_diag9(np.full(3, accel_sigma)),
    )


def _in_dropout(t_s: F64, dropouts: list[GpsDropout]) -> NDArray[np.bool_]:
    out = np.zeros(t_s.shape, dtype=bool)
    for d in dropouts:
        out |= (t_s >= d.start_s) & (t_s < d.start_s + d.duration_s)
    return out


def simulate_gps(
    traj: Trajectory, cfg: SensorConfig, base_T_gps: F64, datum: Datum, dropouts: list[GpsDropout],
    rng: np.random.Generator,
) -> GpsStream:
    """RTK GPS fixes of the antenna at ``cfg.gps_hz``, WGS84 through pyproj around ``datum`` (map's origin)."""
    from costmap_data.geometry.geodesy import LocalENU

    t0, duration = int(traj.t_ns[0]), (traj.t_ns[-1] - traj.t_ns[0]) / NS
    stamps = _stamps(t0, duration, cfg.gps_hz)
    tr = traj.sample(stamps)
    n = len(stamps)
    antenna = np.einsum("nij,j->ni", tr.rotation(), base_T_gps[:3, 3]) + tr.position
    wander = _gauss_markov(rng, n, 2, cfg.gps_wander_m, 60.0, 1.0 / cfg.gps_hz)
    noise = rng.standard_normal((n, 3)) * np.array([cfg.gps_sigma_h_m, cfg.gps_sigma_h_m, cfg.gps_sigma_v_m])
    noise[:, :2] += wander
    measured = antenna + noise
    keep = ~_in_dropout((stamps - t0) / NS, dropouts)
    log_times = _log_times(rng, stamps, cfg.latency_ms.get("gps", 0.0), cfg.latency_jitter_ms)
    stamps, log_times, measured = stamps[keep], log_times[keep], measured[keep]
    lat, lon, alt = LocalENU(datum).to_wgs84(measured[:, 0], measured[:, 1], measured[:, 2])
    sig_h = float(np.hypot(cfg.gps_sigma_h_m, cfg.gps_wander_m))
    return GpsStream(
        stamp_ns=stamps,
        log_time_ns=log_times,
        latitude=np.asarray(lat, dtype=np.float64),
        longitude=np.asarray(lon, dtype=np.float64),
        altitude=np.asarray(alt, dtype=np.float64),
        status=np.full(len(stamps), STATUS_GBAS_FIX, dtype=np.int8),
        service=SERVICE_GPS,
        position_covariance=_diag9(np.array([sig_h, sig_h, cfg.gps_sigma_v_m])),
        position_covariance_type=COVARIANCE_TYPE_DIAGONAL_KNOWN,
        antenna_map=measured,
    )


def simulate_odom(
    traj: Trajectory, cfg: SensorConfig, gps: GpsStream, dropouts: list[GpsDropout], rng: np.random.Generator
) -> OdomStream:
    """State estimates in ``odom`` from the first GPS fix on (the estimator starts when GPS does)."""
    if len(gps.stamp_ns) == 0:
        raise ValueError("no GPS fix in the run: the state estimator never starts (shorten the GPS dropouts)")
    t0, duration = int(traj.t_ns[0]), (traj.t_ns[-1] - traj.t_ns[0]) / NS
    stamps = _stamps(t0, duration, cfg.odom_hz)
    stamps = stamps[stamps >= gps.stamp_ns[0]]
    tr = traj.sample(stamps)
    n, dt = len(stamps), 1.0 / cfg.odom_hz
    yaw = np.deg2rad(cfg.odom_yaw_deg)
    map_T_odom = se3(rot_from_rpy([0.0, 0.0, yaw]), gps.antenna_map[0])
    odom_T_map = invert_se3(map_T_odom)

    pos_err = _gauss_markov(rng, n, 3, cfg.odom_position_sigma_m, 2.0, dt) * np.array([1.0, 1.0, 0.5])
    # dead reckoning while GPS is out: the error walks away at ~odom_drift_mps and decays (1 s) once it is back
    out = _in_dropout((stamps - t0) / NS, dropouts)
    heading = rng.uniform(0, 2 * np.pi)
    drift_dir = np.array([np.cos(heading), np.sin(heading), 0.0])
    drift = np.zeros((n, 3))
    for k in range(1, n):
        drift[k] = drift[k - 1] + drift_dir * cfg.odom_drift_mps * dt if out[k] else drift[k - 1] * np.exp(-dt)
    position_map = tr.position + pos_err + drift
    tilt, head = np.deg2rad(cfg.odom_tilt_sigma_deg), np.deg2rad(cfg.odom_heading_sigma_deg)
    att_err = _gauss_markov(rng, n, 3, 1.0, 2.0, dt) * np.array([tilt, tilt, head])
    map_R_base = tr.rotation() @ _small_rotations(att_err)
    odom_R_base = np.einsum("ij,njk->nik", odom_T_map[:3, :3], map_R_base)
    v_body = tr.velocity_body() + rng.standard_normal((n, 3)) * cfg.odom_velocity_sigma
    w_body = tr.angular_velocity_body + rng.standard_normal((n, 3)) * cfg.odom_rate_sigma
    pose_sig = np.array([cfg.odom_position_sigma_m] * 2 + [cfg.odom_position_sigma_m * 0.5, tilt, tilt, head])
    twist_sig = np.array([cfg.odom_velocity_sigma] * 3 + [cfg.odom_rate_sigma] * 3)
    return OdomStream(
        stamp_ns=stamps,
        log_time_ns=_log_times(rng, stamps, cfg.latency_ms.get("odom", 0.0), cfg.latency_jitter_ms),
        position=transform_points(odom_T_map, position_map),
        orientation=quat_from_rot(odom_R_base),
        linear_velocity=v_body,
        angular_velocity=w_body,
        pose_covariance=np.diag(pose_sig**2).reshape(36),
        twist_covariance=np.diag(twist_sig**2).reshape(36),
        map_T_odom=map_T_odom,
    )


def simulate_chassis(traj: Trajectory, cfg: SensorConfig, rng: np.random.Generator) -> ChassisStream:
    """Chassis state at ``cfg.chassis_hz``: the controls in effect at each stamp."""
    t0, duration = int(traj.t_ns[0]), (traj.t_ns[-1] - traj.t_ns[0]) / NS
    stamps = _stamps(t0, duration, cfg.chassis_hz)
    # controls are held between simulation steps: take the last applied value, not an interpolation
    idx = np.clip(np.searchsorted(traj.t_ns, stamps, side="right") - 1, 0, len(traj) - 1)
    throttle = traj.throttle[idx].copy()
    return ChassisStream(
        stamp_ns=stamps,
        log_time_ns=_log_times(rng, stamps, cfg.latency_ms.get("chassis", 0.0), cfg.latency_jitter_ms),
        steering=traj.steering[idx].copy(),
        throttle=throttle,
        front_brake=np.clip(-throttle, 0.0, 1.0),
    )


def camera_timing(
    t0_ns: int, duration_s: float, camera_hz: float, cfg: SensorConfig, *, offset_ns: int, phase_ns: int,
    jump: TimeJump | None, rng: np.random.Generator,
) -> CameraTiming:
    """Capture times at ``camera_hz`` (hardware trigger: exact), header stamps on the camera clock, log times.

    ``stamp = capture + offset_ns`` (+ ``jump.jump_ms`` from ``jump.at_s`` on); ``log = capture + latency``.
    """
    capture = _stamps(t0_ns, duration_s, camera_hz, phase_ns)
    stamp = capture + int(offset_ns)
    if jump is not None:
        stamp = stamp + np.where(capture - t0_ns >= round(jump.at_s * NS), round(jump.jump_ms * 1e6), 0)
    log = _log_times(rng, capture, cfg.latency_ms.get("camera", 0.0), cfg.latency_jitter_ms)
    return CameraTiming(capture_ns=capture, stamp_ns=stamp.astype(np.int64), log_time_ns=log)
