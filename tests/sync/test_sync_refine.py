"""Refining a noisy state estimate: gyro-aided attitude and GPS-aided position beat the raw estimate."""

from __future__ import annotations

import numpy as np
from sync_fabricate import gps_fixes, truth

from costmap_data.geometry.rotations import quat_from_rpy, quat_log_delta, quat_multiply
from costmap_data.sync.interp import PoseTrack
from costmap_data.sync.refine import fuse_velocity_gps, gyro_smoothed_attitude, local_linear_smooth


def _gauss_markov(rng: np.random.Generator, n: int, dim: int, sigma: float, tau_s: float, dt: float) -> np.ndarray:
    a = np.exp(-dt / tau_s)
    w = rng.standard_normal((n, dim)) * sigma * np.sqrt(1 - a * a)
    out = np.empty((n, dim))
    out[0] = rng.standard_normal(dim) * sigma
    for k in range(1, n):
        out[k] = a * out[k - 1] + w[k]
    return out


def test_local_linear_smooth_keeps_lines_and_removes_noise() -> None:
    rng = np.random.default_rng(0)
    x = np.arange(2000, dtype=float)
    line = np.stack([0.01 * x - 3, -0.002 * x], axis=1)
    np.testing.assert_allclose(local_linear_smooth(line, 50.0), line, atol=1e-9)
    noisy = line + rng.normal(0, 1.0, line.shape)
    assert np.std(local_linear_smooth(noisy, 50.0) - line) < 0.15


def test_gyro_aided_attitude_reduces_a_correlated_attitude_error() -> None:
    rng = np.random.default_rng(1)
    odom_ns = np.arange(0, 40_000_000_000, 20_000_000, dtype=np.int64)
    q_true = truth(odom_ns * 1e-9)["quaternion"]
    err = _gauss_markov(rng, len(odom_ns), 3, np.radians(0.3), 2.0, 0.02)
    q_odom = quat_multiply(q_true, quat_from_rpy(err))
    imu_ns = np.arange(0, 40_000_000_000, 5_000_000, dtype=np.int64)
    omega = truth(imu_ns * 1e-9)["omega_body"] + [1e-3, -2e-3, 1.5e-3] + rng.normal(0, 1e-3 * np.sqrt(200),
                                                                                   (len(imu_ns), 3))
    q, rates, bias = gyro_smoothed_attitude(odom_ns, q_odom, imu_ns, omega, sigma_s=5.0)
    np.testing.assert_allclose(bias, [1e-3, -2e-3, 1.5e-3], atol=5e-4)
    raw = np.degrees(np.linalg.norm(quat_log_delta(q_true, q_odom), axis=1))
    new = np.degrees(np.linalg.norm(quat_log_delta(q_true, q), axis=1))
    assert np.sqrt(np.mean(new**2)) < 0.75 * np.sqrt(np.mean(raw**2))
    # what is left is the slow part of the estimate's own error (its mean over seconds), not sample noise
    step = np.degrees(np.linalg.norm(quat_log_delta(q[:-1], q[1:]) - quat_log_delta(q_true[:-1], q_true[1:]), axis=1))
    raw_step = np.degrees(np.linalg.norm(quat_log_delta(q_odom[:-1], q_odom[1:])
                                         - quat_log_delta(q_true[:-1], q_true[1:]), axis=1))
    assert np.sqrt(np.mean(step**2)) < min(0.02, 0.3 * np.sqrt(np.mean(raw_step**2)))  # gyro noise only
    want = truth(odom_ns * 1e-9)["omega_body"]
    assert np.sqrt(np.mean((rates - want) ** 2)) < 0.02


def test_gps_aided_position_beats_the_estimate_and_the_gps() -> None:
    rng = np.random.default_rng(2)
    odom_ns = np.arange(0, 30_000_000_000, 20_000_000, dtype=np.int64)
    tr = truth(odom_ns * 1e-9)
    pos = tr["position"] + _gauss_markov(rng, len(odom_ns), 3, 0.02, 2.0, 0.02)
    vel = tr["velocity"] + rng.normal(0, 0.02, tr["velocity"].shape)
    track = PoseTrack(odom_ns, pos, tr["quaternion"], velocity=vel)
    lever = np.array([-0.1, 0.0, 0.45])
    gps = gps_fixes(0.0, 30.0, lever=lever, sigma=0.01, seed=3)
    fused, sigma = fuse_velocity_gps(track, gps, base_p_gps=lever)
    rms = np.sqrt(np.mean(np.sum((fused - tr["position"]) ** 2, axis=1)))
    raw = np.sqrt(np.mean(np.sum((pos - tr["position"]) ** 2, axis=1)))
    assert rms < 0.01 and rms < 0.4 * raw
    assert np.all(sigma[len(sigma) // 2] < 0.01)
