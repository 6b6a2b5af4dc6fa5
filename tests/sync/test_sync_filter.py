"""GPS + IMU fusion tracks a fabricated drive (position, velocity, attitude, yaw reference)."""

from __future__ import annotations

import numpy as np
import pytest
from sync_fabricate import gps_fixes, imu_series, truth

from costmap_data.errors import SyncError
from costmap_data.geometry.rotations import quat_log_delta
from costmap_data.sync.filter import GpsFixes, estimate_yaw_offset, fuse_gps_imu
from costmap_data.sync.interp import interpolate


def test_filter_tracks_a_fabricated_drive_with_lever_arm_and_yaw_reference() -> None:
    lever = np.array([-0.1, 0.05, 0.45])
    imu = imu_series(0.0, 30.0, yaw_ref=0.35)
    gps = gps_fixes(0.0, 30.0, lever=lever, sigma=0.02)
    fused = fuse_gps_imu(imu, gps, base_p_gps=lever)
    assert abs(fused.yaw_offset - 0.35) < 0.01
    q = np.arange(2_000_000_000, 28_000_000_000, 33_333_333, dtype=np.int64)  # 30 Hz "camera"
    at = interpolate(fused.track, q)
    tr = truth(q * 1e-9)
    err = np.linalg.norm(at.position - tr["position"], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.015  # GPS noise is 2 cm per axis, the smoother beats it
    verr = np.linalg.norm(at.velocity - tr["velocity"], axis=1)
    assert np.sqrt(np.mean(verr**2)) < 0.05
    ang = np.linalg.norm(quat_log_delta(at.quaternion, tr["quaternion"]), axis=1)
    assert np.degrees(ang).max() < 0.6
    assert np.all(fused.position_sigma[len(fused.position_sigma) // 2] < 0.02)


def test_filter_bridges_a_dropout_and_its_sigma_grows() -> None:
    imu = imu_series(0.0, 20.0, seed=4)
    gps = gps_fixes(0.0, 20.0, seed=5)
    keep = (gps.stamp_ns < 8e9) | (gps.stamp_ns > 10e9)
    cut = GpsFixes(gps.stamp_ns[keep], gps.position[keep], gps.sigma[keep])
    fused = fuse_gps_imu(imu, cut, estimate_yaw=False)
    mid = np.searchsorted(fused.track.stamp_ns, 9_000_000_000)
    early = np.searchsorted(fused.track.stamp_ns, 4_000_000_000)
    assert fused.position_sigma[mid, 0] > 3 * fused.position_sigma[early, 0]
    at = interpolate(fused.track, np.array([9_000_000_000]))
    assert np.linalg.norm(at.position[0] - truth(np.array([9.0]))["position"][0]) < 0.3


def test_yaw_reference_needs_motion() -> None:
    imu = imu_series(0.0, 5.0)
    gps = gps_fixes(0.0, 0.15)
    with pytest.raises(SyncError, match="windows of at least 5 GPS fixes"):
        estimate_yaw_offset(imu, gps)
