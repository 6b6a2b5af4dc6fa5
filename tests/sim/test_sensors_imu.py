"""IMU, chassis and camera-timing models of costmap_data.sim.sensors on analytic trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.geometry.rotations import rot_from_quat, rot_from_rpy, rpy_from_rot, se3
from costmap_data.sim.sensors import (
    GRAVITY,
    NS,
    SensorConfig,
    TimeJump,
    Trajectory,
    body_rates,
    camera_timing,
    euler_rates,
    simulate_chassis,
    simulate_imu,
)

T0 = 1_500_000_000 * NS


def circle(duration_s: float = 4.0, hz: float = 200.0, speed: float = 5.0, radius: float = 8.0,
           roll_amp: float = 0.03) -> Trajectory:
    """Counter-clockwise circle at constant speed with a gently oscillating roll (all derivatives analytic)."""
    t = np.arange(int(duration_s * hz) + 1) / hz
    w = speed / radius
    yaw = np.pi / 2 + w * t
    pos = np.stack([radius * np.cos(w * t), radius * np.sin(w * t), np.zeros_like(t)], axis=-1)
    vel = np.stack([-speed * np.sin(w * t), speed * np.cos(w * t), np.zeros_like(t)], axis=-1)
    acc = np.stack([-speed * w * np.cos(w * t), -speed * w * np.sin(w * t), np.zeros_like(t)], axis=-1)
    roll = roll_amp * np.sin(2 * np.pi * 0.5 * t)
    roll_rate = roll_amp * 2 * np.pi * 0.5 * np.cos(2 * np.pi * 0.5 * t)
    rpy = np.stack([roll, np.zeros_like(t), np.angle(np.exp(1j * yaw))], axis=-1)
    omega = body_rates(rpy, np.stack([roll_rate, np.zeros_like(t), np.full_like(t, w)], axis=-1))
    return Trajectory(
        t_ns=T0 + np.round(t * NS).astype(np.int64), position=pos, rpy=rpy, velocity_map=vel,
        acceleration_map=acc, angular_velocity_body=omega, steering=np.full_like(t, 0.3),
        throttle=np.where(t < 2.0, 0.4, -0.2),
    )


def integrate_gyro(w: np.ndarray, dt: float) -> np.ndarray:
    """Rotation (3, 3) from integrating body rates (N, 3) sampled every dt (midpoint, exponential map)."""
    R = np.eye(3)
    for a, b in zip(w[:-1], w[1:], strict=True):
        phi = 0.5 * (a + b) * dt
        th = np.linalg.norm(phi)
        K = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
        R = R @ (np.eye(3) + np.sin(th) / max(th, 1e-12) * K + (1 - np.cos(th)) / max(th, 1e-12) ** 2 * K @ K)
    return R


def angle_between(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def test_euler_rates_inverts_body_rates() -> None:
    rng = np.random.default_rng(0)
    rpy = rng.uniform(-0.5, 0.5, (50, 3))
    rates = rng.normal(size=(50, 3))
    np.testing.assert_allclose(euler_rates(rpy, body_rates(rpy, rates)), rates, atol=1e-12)


def test_sample_reproduces_grid_and_interpolates_smoothly() -> None:
    tr = circle()
    same = tr.sample(tr.t_ns[::7])
    np.testing.assert_allclose(same.position, tr.position[::7], atol=1e-12)
    mid = tr.sample(tr.t_ns[:-1] + 2_500_000)  # half way between 200 Hz samples
    t = (mid.t_ns - T0) / NS
    w = 5.0 / 8.0
    exact = np.stack([8 * np.cos(w * t), 8 * np.sin(w * t)], axis=-1)
    assert np.max(np.linalg.norm(mid.position[:, :2] - exact, axis=1)) < 1e-5
    assert np.max(np.abs(np.angle(np.exp(1j * (mid.rpy[:, 2] - (np.pi / 2 + w * t)))))) < 1e-6


def test_imu_rates_and_gravity_at_rest() -> None:
    tr = circle(speed=0.0, roll_amp=0.0)
    imu = simulate_imu(tr, SensorConfig(), np.eye(4), np.random.default_rng(1))
    assert len(imu.stamp_ns) == 801
    assert np.all(np.diff(imu.stamp_ns) == 5_000_000)
    # specific force INCLUDES gravity: +g along z of a level IMU, within noise + bias
    mean = imu.linear_acceleration.mean(axis=0)
    assert abs(mean[2] - GRAVITY) < 0.2 and np.all(np.abs(mean[:2]) < 0.2)
    assert np.all(np.abs(imu.angular_velocity.mean(axis=0)) < 0.01)
    assert np.all(imu.log_time_ns >= imu.stamp_ns)


def test_imu_specific_force_in_a_turn_with_tilted_mount() -> None:
    tr = circle(roll_amp=0.0)
    base_T_imu = se3(rot_from_rpy([0.0, 0.0, np.pi / 2]), [0.0, 0.0, 0.0])  # IMU x = base y
    imu = simulate_imu(tr, SensorConfig(), base_T_imu, np.random.default_rng(2))
    centripetal = 5.0**2 / 8.0  # toward the centre = base +y (left) on a ccw circle
    mean = imu.linear_acceleration.mean(axis=0)
    assert mean[0] == pytest.approx(centripetal, abs=0.2)  # imu x is base y
    assert mean[1] == pytest.approx(0.0, abs=0.2)
    assert mean[2] == pytest.approx(GRAVITY, abs=0.2)
    assert imu.angular_velocity.mean(axis=0)[2] == pytest.approx(5.0 / 8.0, abs=0.01)


def test_imu_integrates_to_true_attitude_change_within_one_degree() -> None:
    tr = circle(roll_amp=0.05)
    base_T_imu = se3(rot_from_rpy([0.02, -0.03, 0.1]), [0.05, 0.0, 0.15])
    imu = simulate_imu(tr, SensorConfig(), base_T_imu, np.random.default_rng(3))
    R_bi = base_T_imu[:3, :3]
    R_true = rot_from_rpy(tr.rpy)
    for start in (0, 200, 500):
        stop = start + 200  # 1 s at 200 Hz
        delta_true = R_bi.T @ R_true[start].T @ R_true[stop] @ R_bi
        delta_imu = integrate_gyro(imu.angular_velocity[start:stop + 1], 1 / 200)
        assert angle_between(delta_true, delta_imu) < 1.0
        assert angle_between(delta_true, np.eye(3)) > 30.0  # a real turn was measured
    # reported orientation is map <- imu within a degree
    R_meas = rot_from_quat(imu.orientation)
    errs = [angle_between(R_meas[k], R_true[k] @ R_bi) for k in range(0, 800, 50)]
    assert max(errs) < 2.0
    np.testing.assert_allclose(rpy_from_rot(R_true), tr.rpy, atol=1e-12)


def test_imu_is_deterministic_for_a_seed() -> None:
    tr = circle(duration_s=1.0)
    a = simulate_imu(tr, SensorConfig(), np.eye(4), np.random.default_rng(7))
    b = simulate_imu(tr, SensorConfig(), np.eye(4), np.random.default_rng(7))
    c = simulate_imu(tr, SensorConfig(), np.eye(4), np.random.default_rng(8))
    assert np.array_equal(a.linear_acceleration, b.linear_acceleration)
    assert not np.array_equal(a.linear_acceleration, c.linear_acceleration)


def test_chassis_holds_controls_and_brakes_on_negative_throttle() -> None:
    ch = simulate_chassis(circle(), SensorConfig(chassis_hz=50), np.random.default_rng(0))
    assert len(ch.stamp_ns) == 201
    assert np.all(ch.steering == 0.3)
    t = (ch.stamp_ns - T0) / NS
    assert np.all(ch.front_brake[t < 2.0] == 0.0) and np.allclose(ch.front_brake[t >= 2.0], 0.2)


def test_camera_timing_offset_and_jump() -> None:
    cfg = SensorConfig()
    cam = camera_timing(T0, 2.0, 40.0, cfg, offset_ns=-7_000_000, phase_ns=2_000_000,
                        jump=TimeJump(at_s=1.0, jump_ms=30.0), rng=np.random.default_rng(0))
    assert len(cam.capture_ns) == 80
    assert np.all(np.diff(cam.capture_ns) == 25_000_000)
    before = cam.capture_ns - T0 < NS
    assert np.all(cam.stamp_ns[before] - cam.capture_ns[before] == -7_000_000)
    assert np.all(cam.stamp_ns[~before] - cam.capture_ns[~before] == 23_000_000)
    lat = (cam.log_time_ns - cam.capture_ns) / 1e6
    assert np.all(lat >= 12.0) and np.all(lat < 15.0)
