"""Write a fabricated raw run (``DATA/raw/<run>/``) and a GeoJSON survey for the sync stage tests.

The run follows :mod:`sync_fabricate`'s analytic drive: IMU 200 Hz, GPS 10 Hz (antenna on a lever arm, 1 cm
noise, optional dropout), a state estimate at 50 Hz in an ``odom`` frame rotated and shifted from ``map``
(slowly varying errors), and 30 Hz camera frames (160x96 JPEGs of a wrap-around panorama turned by the true
yaw) whose header stamps run ``offset_ns`` ahead of the true capture time, with an optional camera clock jump.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from sync_fabricate import GRAVITY, truth

from costmap_data.geometry.geodesy import Datum, LocalENU
from costmap_data.geometry.rotations import (
    quat_conjugate,
    quat_from_rpy,
    quat_from_yaw,
    quat_multiply,
    quat_rotate,
    rpy_from_quat,
)
from costmap_data.shards.layout import RAW_FRAMES, RAW_SERIES
from costmap_data.shards.writer import write_file

DATUM = Datum(33.774497, -84.405001, 300.0)
LEVER = np.array([-0.1, 0.05, 0.45])
PANO_W = 640
FX = PANO_W / (2 * np.pi)


def write_survey(path: Path) -> Path:
    """A GeoJSON survey: the builtin track at :data:`DATUM`."""
    from costmap_data.track import builtin_track, write_geojson

    write_geojson(builtin_track(), path, DATUM)
    return path


def write_extrinsics(path: Path) -> Path:
    """Extrinsics YAML with the GPS lever arm :data:`LEVER` and a level, forward-looking camera (the panorama's)."""
    path.write_text(
        "T_base_camera: {translation: [0.4, 0.0, 0.4], rotation_quaternion: [0.5, -0.5, 0.5, -0.5]}\n"
        f"T_base_gps: {{translation: [{LEVER[0]}, {LEVER[1]}, {LEVER[2]}], rotation_rpy: [0, 0, 0]}}\n"
    )
    return path


def _panorama() -> np.ndarray:
    rng = np.random.default_rng(7)
    pano = rng.uniform(0, 255, size=(96, PANO_W)).astype(np.float32)
    wide = cv2.GaussianBlur(np.concatenate([pano, pano, pano], axis=1), (0, 0), 1.5)
    return np.ascontiguousarray(wide[:, PANO_W:2 * PANO_W])  # periodic blur: the middle copy


def write_raw_run(
    raw_dir: Path,
    *,
    seconds: float = 20.0,
    offset_ns: int = 0,
    dropout: tuple[float, float] | None = None,
    jump: tuple[float, float] | None = None,
    odom: bool = True,
    no_fix: tuple[float, float] | None = None,
    gps_far_m: float = 0.0,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Write ``series.h5`` and ``frames-00000.h5``; returns the true capture times (ns) and stamps."""
    rng = np.random.default_rng(seed)
    raw_dir.mkdir(parents=True, exist_ok=True)
    t0 = 1_700_000_000_000_000_000
    groups: dict[str, dict[str, np.ndarray]] = {}
    attrs: dict[str, dict[str, str]] = {}

    imu_t = np.arange(0.0, seconds, 0.005)
    tr = truth(imu_t)
    f = quat_rotate(quat_conjugate(tr["quaternion"]), tr["acceleration"] + [0.0, 0.0, GRAVITY])
    groups["imu"] = {
        "stamp_ns": t0 + np.round(imu_t * 1e9).astype(np.int64),
        "orientation": tr["quaternion"],
        "angular_velocity": tr["omega_body"] + rng.normal(0, 0.01, (len(imu_t), 3)) + [5e-4, -5e-4, 8e-4],
        "linear_acceleration": f + rng.normal(0, 0.05, (len(imu_t), 3)),
        "orientation_covariance": np.tile(np.diag([1e-5] * 3).reshape(9), (len(imu_t), 1)),
        "angular_velocity_covariance": np.zeros((len(imu_t), 9)),
        "linear_acceleration_covariance": np.zeros((len(imu_t), 9)),
    }
    gps_t = np.arange(0.0, seconds, 0.1) + 0.003
    status = np.full(len(gps_t), 2, dtype=np.int8)
    if no_fix is not None:
        status[(gps_t >= no_fix[0]) & (gps_t < no_fix[1])] = -1
    keep = np.ones(len(gps_t), bool) if dropout is None else ~((gps_t >= dropout[0]) & (gps_t < dropout[1]))
    gps_t, status = gps_t[keep], status[keep]
    tg = truth(gps_t)
    ant = tg["position"] + quat_rotate(tg["quaternion"], np.broadcast_to(LEVER, (len(gps_t), 3)))
    ant = ant + rng.normal(0, 0.01, ant.shape) + [gps_far_m, 0.0, 0.0]
    lat, lon, alt = LocalENU(DATUM).to_wgs84(ant[:, 0], ant[:, 1], ant[:, 2])
    cov = np.tile(np.diag([1e-4, 1e-4, 4e-4]).reshape(9), (len(gps_t), 1))
    groups["gps"] = {
        "stamp_ns": t0 + np.round(gps_t * 1e9).astype(np.int64),
        "latitude": np.asarray(lat), "longitude": np.asarray(lon), "altitude": np.asarray(alt),
        "status": status, "service": np.ones(len(gps_t), np.uint16), "position_covariance": cov,
        "position_covariance_type": np.full(len(gps_t), 2, np.uint8),
    }
    if odom:
        od_t = np.arange(0.0, seconds, 0.02)
        to = truth(od_t)
        qz = quat_from_yaw(np.full(len(od_t), 0.2))
        # a state estimate's slowly varying errors: 2 cm position, 0.2 deg tilt, 0.3 deg heading (2 s)
        a = np.exp(-0.02 / 2.0)
        white = rng.standard_normal((len(od_t), 6))
        err = np.empty_like(white)
        err[0] = white[0]
        for k in range(1, len(od_t)):
            err[k] = a * err[k - 1] + np.sqrt(1 - a * a) * white[k]
        err *= [0.02, 0.02, 0.01, np.radians(0.2), np.radians(0.2), np.radians(0.3)]
        pos = quat_rotate(qz, to["position"] + err[:, :3]) + [-20.0, 3.0, 0.1]
        groups["odom"] = {
            "stamp_ns": t0 + np.round(od_t * 1e9).astype(np.int64),
            "position": pos,
            "orientation": quat_multiply(qz, quat_multiply(to["quaternion"], quat_from_rpy(err[:, 3:]))),
            "linear_velocity": quat_rotate(quat_conjugate(to["quaternion"]), to["velocity"]),
            "angular_velocity": to["omega_body"],
            "pose_covariance": np.zeros((len(od_t), 36)), "twist_covariance": np.zeros((len(od_t), 36)),
        }
        attrs["odom"] = {"topic": "/pose_estimate", "msgtype": "nav_msgs/msg/Odometry", "frame_id": "odom",
                         "child_frame_id": "base_link"}
    for name in groups:
        attrs.setdefault(name, {"topic": f"/{name}", "msgtype": "x", "frame_id": name})
    write_file(raw_dir / "series.h5", RAW_SERIES, config={}, inputs=[], groups=groups, group_attrs=attrs)

    cap_t = np.arange(0.2, seconds - 0.2, 1 / 30)
    capture_ns = t0 + np.round(cap_t * 1e9).astype(np.int64)
    header = capture_ns + offset_ns
    if jump is not None:
        header = header + np.where(cap_t >= jump[0], int(jump[1] * 1e6), 0)
    log = capture_ns + 12_000_000 + rng.integers(0, 300_000, len(cap_t))
    order = np.argsort(header, kind="stable")
    pano = _panorama()
    yaw = rpy_from_quat(truth(cap_t)["quaternion"])[:, 2]
    images = []
    for y in yaw:
        m = np.array([[1.0, 0.0, (-FX * y) % PANO_W], [0.0, 1.0, 0.0]])
        img = cv2.warpAffine(pano, m, (160, 96), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_WRAP)
        ok, buf = cv2.imencode(".jpg", np.clip(img, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 95])
        images.append(buf.tobytes())
    n = len(cap_t)
    write_file(raw_dir / "frames-00000.h5", RAW_FRAMES, config={}, inputs=[], datasets={
        "stamp_ns": header[order], "header_stamp_ns": header[order], "log_time_ns": log[order],
        "image": [images[i] for i in order], "image_format": ["jpeg"] * n,
        "width": np.full(n, 160, np.int32), "height": np.full(n, 96, np.int32),
    }, attrs={"topic": "/camera/image_color/compressed", "msgtype": "sensor_msgs/msg/CompressedImage",
              "frame_id": "camera"})
    return {"capture_ns": capture_ns[order], "stamp_ns": header[order], "t0_ns": np.array([t0])}
