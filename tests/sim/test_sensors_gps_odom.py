"""GPS and state-estimate models of costmap_data.sim.sensors: WGS84 round trip, odom frame, dropouts."""

from __future__ import annotations

import numpy as np

from costmap_data.geometry.geodesy import MARIETTA_DATUM, LocalENU
from costmap_data.geometry.rotations import rot_from_quat, rpy_from_rot, se3, transform_points
from costmap_data.sim.sensors import (
    NS,
    STATUS_GBAS_FIX,
    GpsDropout,
    SensorConfig,
    simulate_gps,
    simulate_odom,
)
from tests.sim.test_sensors_imu import T0, circle

BASE_T_GPS = se3(np.eye(3), [-0.1, 0.0, 0.45])


def test_gps_fixes_convert_back_into_map_within_5_cm() -> None:
    tr = circle(duration_s=20.0)
    gps = simulate_gps(tr, SensorConfig(), BASE_T_GPS, MARIETTA_DATUM, [], np.random.default_rng(0))
    assert len(gps.stamp_ns) == 201 and np.all(np.diff(gps.stamp_ns) == 100_000_000)
    assert np.all(gps.status == STATUS_GBAS_FIX) and gps.position_covariance_type == 2
    assert 1e-4 < gps.position_covariance[0] < 4e-4  # ~1 cm std
    e, n, u = LocalENU(MARIETTA_DATUM).to_enu(gps.latitude, gps.longitude, gps.altitude)
    truth = tr.sample(gps.stamp_ns)
    antenna = transform_points(np.eye(4), truth.position) + np.einsum(
        "nij,j->ni", truth.rotation(), BASE_T_GPS[:3, 3])
    err = np.stack([e, n, u], axis=-1) - antenna
    assert np.max(np.linalg.norm(err[:, :2], axis=1)) < 0.05
    assert np.max(np.abs(err[:, 2])) < 0.10
    assert 0.004 < np.std(err[:, 0]) < 0.03  # it is noisy, not exact
    assert np.all(gps.log_time_ns > gps.stamp_ns)


def test_gps_dropouts_remove_fixes_and_odom_starts_at_first_fix() -> None:
    tr = circle(duration_s=10.0)
    drops = [GpsDropout(start_s=0.0, duration_s=0.55), GpsDropout(start_s=4.0, duration_s=2.0)]
    cfg = SensorConfig(odom_yaw_deg=3.0)
    gps = simulate_gps(tr, cfg, BASE_T_GPS, MARIETTA_DATUM, drops, np.random.default_rng(1))
    t = (gps.stamp_ns - T0) / NS
    assert t[0] == 0.6 and not np.any((t >= 4.0) & (t < 6.0))
    assert len(gps.stamp_ns) == 101 - 6 - 20
    odom = simulate_odom(tr, cfg, gps, drops, np.random.default_rng(2))
    assert odom.stamp_ns[0] == gps.stamp_ns[0]
    assert np.all(np.diff(odom.stamp_ns) == 20_000_000)
    # odom's origin is the first fix (antenna), rotated by odom_yaw_deg about z: not the map frame
    np.testing.assert_allclose(odom.map_T_odom[:3, 3], gps.antenna_map[0])
    assert np.isclose(np.degrees(rpy_from_rot(odom.map_T_odom[:3, :3])[2]), 3.0)
    truth = tr.sample(odom.stamp_ns)
    in_map = transform_points(odom.map_T_odom, odom.position)
    err = np.linalg.norm(in_map[:, :2] - truth.position[:, :2], axis=1)
    ts = (odom.stamp_ns - T0) / NS
    assert np.max(err[ts < 4.0]) < 0.1  # few-cm estimator error with GPS
    assert np.max(err[(ts > 5.9) & (ts < 6.0)]) > 0.05  # drifted away during the dropout
    assert np.linalg.norm(odom.position[0] - transform_points(np.linalg.inv(odom.map_T_odom), truth.position[0])) < 0.1
    assert np.linalg.norm(odom.position[0]) > 0.3  # base_link sits below/behind the antenna: not at the origin
    # attitude in odom = map attitude less the frame yaw; twist in base_link
    yaw_odom = rpy_from_rot(rot_from_quat(odom.orientation))[:, 2]
    dyaw = np.angle(np.exp(1j * (yaw_odom + np.deg2rad(3.0) - truth.rpy[:, 2])))
    assert np.max(np.abs(np.degrees(dyaw))) < 2.0
    assert np.allclose(odom.linear_velocity[:, 0], 5.0, atol=0.1)
    assert np.allclose(odom.angular_velocity[:, 2], truth.angular_velocity_body[:, 2], atol=0.03)
