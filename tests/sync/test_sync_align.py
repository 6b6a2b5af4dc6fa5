"""GPS → map and the odom → map rigid fit: recovery of a known transform, weights, lever arm, refusal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from costmap_data.geometry.rotations import quat_from_yaw, quat_rotate
from costmap_data.sync.align import (
    WGS84_A,
    WGS84_F,
    AlignmentError,
    align_odom_to_map,
    fix_weights,
    gps_to_map,
    rigid_fit,
)
from costmap_data.sync.interp import PoseTrack


@dataclass
class _Datum:
    lat: float
    lon: float
    alt: float


CCRF = _Datum(33.9111190465, -84.529998023, 297.544)


def _ecef(lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
    e2 = WGS84_F * (2 - WGS84_F)
    la, lo = np.radians(lat), np.radians(lon)
    n = WGS84_A / np.sqrt(1 - e2 * np.sin(la) ** 2)
    return np.stack([(n + h) * np.cos(la) * np.cos(lo), (n + h) * np.cos(la) * np.sin(lo),
                     (n * (1 - e2) + h) * np.sin(la)], axis=-1)


def test_gps_to_map_agrees_with_closed_form_ecef_enu_over_500m() -> None:
    rng = np.random.default_rng(0)
    lat = CCRF.lat + rng.uniform(-0.0025, 0.0025, 200)  # ~ ±280 m
    lon = CCRF.lon + rng.uniform(-0.003, 0.003, 200)
    alt = CCRF.alt + rng.uniform(-5, 5, 200)
    enu = gps_to_map(lat, lon, alt, CCRF)
    la, lo = np.radians(CCRF.lat), np.radians(CCRF.lon)
    r = np.array([[-np.sin(lo), np.cos(lo), 0], [-np.sin(la) * np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la)],
                  [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)]])
    ref = (_ecef(lat, lon, alt) - _ecef(np.array(CCRF.lat), np.array(CCRF.lon), np.array(CCRF.alt))) @ r.T
    assert np.abs(enu - ref).max() < 1e-3
    # round trip WGS84 -> map -> WGS84 within 1 mm (as ECEF distance)
    from costmap_data.geometry.geodesy import Datum, LocalENU

    lat2, lon2, alt2 = LocalENU(Datum(CCRF.lat, CCRF.lon, CCRF.alt)).to_wgs84(enu[:, 0], enu[:, 1], enu[:, 2])
    assert np.linalg.norm(_ecef(np.asarray(lat2), np.asarray(lon2), np.asarray(alt2)) - _ecef(lat, lon, alt),
                          axis=1).max() < 1e-3
    assert np.abs(enu[:, :2]).max() > 250  # the area really spans hundreds of metres
    np.testing.assert_allclose(gps_to_map(np.array([CCRF.lat]), np.array([CCRF.lon]), np.array([CCRF.alt]),
                                          CCRF), [[0, 0, 0]], atol=1e-6)


@pytest.mark.parametrize("mode", ["yaw", "full"])
def test_rigid_fit_recovers_a_known_transform(mode: str) -> None:
    rng = np.random.default_rng(1)
    src = rng.uniform(-30, 30, size=(300, 3)) * [1, 1, 0.1]
    rot = Rotation.from_euler("ZYX", [0.7, 0.0, 0.0] if mode == "yaw" else [0.7, 0.05, -0.03])
    t = np.array([12.0, -40.0, 1.5])
    dst = rot.apply(src) + t + rng.normal(0, 0.02, size=src.shape)
    fit = rigid_fit(src, dst, mode=mode)
    np.testing.assert_allclose(fit.dst_T_src[:3, :3], rot.as_matrix(), atol=2e-3)
    np.testing.assert_allclose(fit.dst_T_src[:3, 3], t, atol=1e-2)
    assert 0.02 < fit.rms_m < 0.05
    assert fit.used.all()
    assert np.isclose(fit.yaw, 0.7, atol=1e-3)


def test_weights_and_outliers_are_honoured() -> None:
    rng = np.random.default_rng(2)
    src = rng.uniform(-20, 20, size=(200, 3))
    src[:, 2] = 0
    dst = quat_rotate(quat_from_yaw(np.full(200, -0.4)), src) + [3.0, 4.0, 0.0]
    noisy = dst.copy()
    noisy[:20] += rng.normal(0, 3.0, size=(20, 3))  # 20 bad fixes with a large covariance
    cov = np.zeros((200, 9))
    cov[:, [0, 4, 8]] = 0.01**2
    cov[:20, [0, 4, 8]] = 3.0**2
    w = fix_weights(cov, np.full(200, 2, dtype=np.uint8), 200, default_sigma_m=0.5)
    assert np.isclose(w[0], 1 / 9.0) and np.isclose(w[50], 1e4)
    fit = rigid_fit(src, noisy, w)
    assert abs(fit.yaw + 0.4) < 1e-3 and np.abs(fit.dst_T_src[:2, 3] - [3, 4]).max() < 0.01
    unknown = fix_weights(cov, np.zeros(200, dtype=np.uint8), 200, default_sigma_m=0.5)
    np.testing.assert_allclose(unknown, 4.0)


def _odom_track(n: int = 400) -> tuple[PoseTrack, np.ndarray]:
    stamp = np.arange(n, dtype=np.int64) * 20_000_000
    t = stamp * 1e-9
    yaw = 0.3 * t
    pos = np.stack([5 * np.sin(0.3 * t), 5 * (1 - np.cos(0.3 * t)), np.zeros(n)], axis=1)
    return PoseTrack(stamp, pos, quat_from_yaw(yaw)), stamp


def test_odom_to_map_fit_with_lever_arm_recovers_transform() -> None:
    odom, stamp = _odom_track()
    gps_ns = stamp[::5] + 7_000_000
    lever = np.array([0.4, 0.1, 0.9])
    from costmap_data.sync.interp import interpolate

    at = interpolate(odom, gps_ns)
    ant_odom = at.position + quat_rotate(at.quaternion, np.tile(lever, (len(gps_ns), 1)))
    map_R = Rotation.from_euler("z", 1.1)
    gps_map = map_R.apply(ant_odom) + [100.0, -50.0, 2.0]
    ok = at.valid
    fit = align_odom_to_map(odom, gps_ns[ok], gps_map[ok], np.ones(ok.sum()), base_p_gps=lever)
    assert fit.rms_m < 1e-6
    assert np.isclose(fit.yaw, 1.1)
    # ignoring the lever arm leaves a residual of the arm's horizontal size on this circle
    plain = align_odom_to_map(odom, gps_ns[ok], gps_map[ok], np.ones(ok.sum()))
    assert 0.05 < plain.rms_m < 1.0


def test_fit_is_refused_above_threshold_with_a_clear_message() -> None:
    odom, stamp = _odom_track()
    rng = np.random.default_rng(3)
    gps_ns = stamp[::4]
    gps_map = rng.uniform(-50, 50, size=(len(gps_ns), 3))  # GPS that has nothing to do with this odom
    with pytest.raises(AlignmentError) as err:
        align_odom_to_map(odom, gps_ns, gps_map, np.ones(len(gps_ns)), where="run7")
    msg = str(err.value)
    assert "residual RMS" in msg and "exceeds 1.00 m" in msg and "run7" in msg
    assert "different places" in msg
    # GPS far from the surveyed track's bounding box: refused before fitting
    far = np.tile([5000.0, 0, 0], (len(gps_ns), 1)) + rng.normal(0, 1, (len(gps_ns), 3))
    with pytest.raises(AlignmentError, match="from the surveyed track"):
        align_odom_to_map(odom, gps_ns, far, np.ones(len(gps_ns)), track_bounds=np.array([[-30, -30], [30, 30]]))
