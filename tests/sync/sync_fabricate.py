"""Fabricated ground truth for the sync tests: an analytic drive around an ellipse with roll, pitch and slip.

``truth(t)`` gives, at times ``t`` (s), the ``map←base_link`` position (m), world velocity (m/s), world
acceleration (m/s²), attitude quaternion (xyzw) and body angular velocity (rad/s). Derivatives are central
differences of the analytic functions with tiny steps (errors ≪ 1e-6), so sensors made from them are
consistent to far below the tolerances tested.
"""

from __future__ import annotations

import numpy as np

from costmap_data.geometry.rotations import (
    quat_conjugate,
    quat_from_rpy,
    quat_from_yaw,
    quat_log_delta,
    quat_multiply,
    quat_rotate,
)
from costmap_data.sync.filter import GRAVITY, GpsFixes, ImuSeries
from costmap_data.sync.interp import PoseTrack


def _pos(t: np.ndarray) -> np.ndarray:
    th = 0.25 * t + 0.1 * np.sin(0.7 * t)
    return np.stack([20 * np.cos(th), 12 * np.sin(th), 0.2 * np.sin(0.3 * t)], axis=-1)


def _vel(t: np.ndarray, h: float = 1e-4) -> np.ndarray:
    return (_pos(t + h) - _pos(t - h)) / (2 * h)


def _quat(t: np.ndarray) -> np.ndarray:
    v = _vel(t)
    yaw = np.unwrap(np.arctan2(v[:, 1], v[:, 0])) + 0.03 * np.sin(1.3 * t)
    rpy = np.stack([0.05 * np.sin(0.9 * t), 0.03 * np.sin(1.1 * t + 0.5), yaw], axis=-1)
    return quat_from_rpy(rpy)


def truth(t: np.ndarray) -> dict[str, np.ndarray]:
    """Truth at times ``t`` (s); see the module docstring."""
    t = np.asarray(t, dtype=np.float64)
    h = 1e-3
    acc = (_pos(t + h) - 2 * _pos(t) + _pos(t - h)) / h**2
    hq = 1e-5
    omega = quat_log_delta(_quat(t - hq), _quat(t + hq)) / (2 * hq)
    return {"position": _pos(t), "velocity": _vel(t), "acceleration": acc, "quaternion": _quat(t),
            "omega_body": omega}


def imu_series(t0: float, t1: float, rate: float = 200.0, *, yaw_ref: float = 0.0, accel_sigma: float = 0.05,
               gyro_sigma: float = 0.002, seed: int = 0) -> ImuSeries:
    """An IMU aligned with base_link whose world frame is ``map`` rotated by ``-yaw_ref`` about z."""
    rng = np.random.default_rng(seed)
    stamp = np.round(np.arange(t0, t1, 1.0 / rate) * 1e9).astype(np.int64)
    tr = truth(stamp * 1e-9)
    q = tr["quaternion"]
    f = quat_rotate(quat_conjugate(q), tr["acceleration"] + [0.0, 0.0, GRAVITY])
    w_q = quat_multiply(quat_from_yaw(np.full(len(stamp), -yaw_ref)), q)
    return ImuSeries(stamp, w_q, tr["omega_body"] + rng.normal(0, gyro_sigma, (len(stamp), 3)),
                     f + rng.normal(0, accel_sigma, (len(stamp), 3)))


def gps_fixes(t0: float, t1: float, rate: float = 10.0, *, lever: np.ndarray | None = None, sigma: float = 0.02,
              seed: int = 1) -> GpsFixes:
    """GPS antenna fixes in ``map`` with white noise ``sigma`` (m) on each axis."""
    rng = np.random.default_rng(seed)
    stamp = np.round(np.arange(t0, t1, 1.0 / rate) * 1e9 + 3e6).astype(np.int64)
    tr = truth(stamp * 1e-9)
    arm = np.zeros(3) if lever is None else np.asarray(lever)
    pos = tr["position"] + quat_rotate(tr["quaternion"], np.broadcast_to(arm, (len(stamp), 3)))
    return GpsFixes(stamp, pos + rng.normal(0, sigma, pos.shape), np.full((len(stamp), 3), sigma))


def odom_track(t0: float, t1: float, rate: float = 50.0, *, odom_yaw: float = 0.0,
               odom_t: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> PoseTrack:
    """A noise-free state estimate in an ``odom`` frame with ``odom_T_map`` = yaw ``odom_yaw`` + ``odom_t``."""
    stamp = np.round(np.arange(t0, t1, 1.0 / rate) * 1e9).astype(np.int64)
    tr = truth(stamp * 1e-9)
    qz = quat_from_yaw(np.full(len(stamp), odom_yaw))
    pos = quat_rotate(qz, tr["position"]) + np.asarray(odom_t)
    return PoseTrack(stamp, pos, quat_multiply(qz, tr["quaternion"]), velocity=quat_rotate(qz, tr["velocity"]),
                     angular_velocity=tr["omega_body"])
