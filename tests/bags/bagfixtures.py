"""Tiny synthetic AutoRally-like logs written with rosbags' own writers (and the mcap library for ROS1 MCAP)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from costmap_data.bags.reader import make_typestore

CAMERA = "/left_camera/image_color/compressed"
CAMERA_INFO = "/left_camera/camera_info"
IMU = "/imu/imu"
GPS = "/gpsRoverStatus"
ODOM = "/pose_estimate"
CHASSIS = "/chassisState"
T0 = 1_700_000_000_000_000_000
LOG_DELAY = 3_000_000  # log time = header stamp + 3 ms

TYPES = {
    CAMERA: "sensor_msgs/msg/CompressedImage", CAMERA_INFO: "sensor_msgs/msg/CameraInfo",
    IMU: "sensor_msgs/msg/Imu", GPS: "sensor_msgs/msg/NavSatFix", ODOM: "nav_msgs/msg/Odometry",
    CHASSIS: "autorally_msgs/msg/chassisState",
}


def build(store: Any, typename: str, values: dict[str, Any] | None = None, prefix: str = "") -> Any:
    """A message of ``typename`` with zero defaults; ``values`` maps dotted field paths to values."""
    values = values or {}
    _, fields = store.fielddefs[typename]
    kwargs = {}
    for name, (node, spec) in fields:
        path = f"{prefix}{name}"
        if path in values:
            kwargs[name] = values[path]
        elif node == 1:  # BASE
            base = spec[0]
            kwargs[name] = "" if base == "string" else False if base == "bool" else (
                0.0 if base.startswith("float") else 0)
        elif node == 2:  # NAME
            kwargs[name] = build(store, spec, values, path + ".")
        elif node == 3:  # ARRAY
            sub, n = spec
            kwargs[name] = np.zeros(n, dtype=np.dtype(sub[1][0]))
        else:  # SEQUENCE
            sub, _ = spec
            kwargs[name] = np.zeros(0, np.uint8) if sub == (1, ("uint8", 0)) else []
    return store.types[typename](**kwargs)


def stamp(ns: int) -> dict[str, int]:
    return {"header.stamp.sec": ns // 1_000_000_000, "header.stamp.nanosec": ns % 1_000_000_000}


def jpeg(i: int, w: int = 64, h: int = 48) -> bytes:
    rng = np.random.default_rng(i)
    img = cv2.GaussianBlur(rng.integers(0, 255, (h, w, 3), dtype=np.uint8), (5, 5), 0)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


@dataclass
class Synth:
    """What a synthetic log holds (for the assertions)."""

    path: Path
    frames: list[tuple[int, bytes]] = field(default_factory=list)  # (header stamp, bytes) of the good frames
    corrupt: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    imu_gyro_z: list[float] = field(default_factory=list)
    gps_lat: list[float] = field(default_factory=list)
    steering: list[float] = field(default_factory=list)


def messages(store: Any, n_frames: int = 6, corrupt_index: int = 2, images: list[bytes] | None = None
             ) -> tuple[list[tuple[str, int, Any]], Synth]:
    """(topic, log time, message) in log order, and the expected content (``images``: the camera frames' bytes
    instead of :func:`jpeg`'s)."""
    out: list[tuple[str, int, Any]] = []
    syn = Synth(Path())
    for i in range(n_frames):
        t = T0 + i * 50_000_000
        data = images[i] if images is not None else jpeg(i)
        if i == corrupt_index:
            data = data[: len(data) // 2]  # truncated JPEG: must be dropped
            syn.corrupt += 1
        else:
            syn.frames.append((t, data))
        out.append((CAMERA, t + LOG_DELAY, build(store, TYPES[CAMERA], {
            **stamp(t), "header.frame_id": "left_camera", "format": "jpeg",
            "data": np.frombuffer(data, np.uint8)})))
    ci = "k" if "k" in dict(store.fielddefs[TYPES[CAMERA_INFO]][1]) else "K"
    for i in range(2):
        t = T0 + i * 100_000_000
        out.append((CAMERA_INFO, t + LOG_DELAY, build(store, TYPES[CAMERA_INFO], {
            **stamp(t), "width": 64, "height": 48, "distortion_model": "plumb_bob",
            ci: np.array([817.5, 0, 31.5, 0, 821.0, 23.5, 0, 0, 1.0]),
            ci.replace("k", "d").replace("K", "D"): np.array([-0.2, 0.07, 0.0, 0.0, 0.0])})))
    for i in range(10):
        t = T0 + i * 25_000_000
        syn.imu_gyro_z.append(0.1 * i)
        out.append((IMU, t + LOG_DELAY, build(store, TYPES[IMU], {
            **stamp(t), "orientation.w": 1.0, "angular_velocity.z": 0.1 * i, "linear_acceleration.z": 9.81})))
    for i in range(3):
        t = T0 + i * 100_000_000
        syn.gps_lat.append(33.774497 + 1e-6 * i)
        out.append((GPS, t + LOG_DELAY, build(store, TYPES[GPS], {
            **stamp(t), "latitude": 33.774497 + 1e-6 * i, "longitude": -84.405001, "altitude": 300.0,
            "status.status": 2, "status.service": 1, "position_covariance_type": 2})))
    for i in range(5):
        t = T0 + i * 50_000_000
        out.append((ODOM, t + LOG_DELAY, build(store, TYPES[ODOM], {
            **stamp(t), "header.frame_id": "odom", "child_frame_id": "base_link",
            "pose.pose.position.x": float(i), "pose.pose.orientation.w": 1.0, "twist.twist.linear.x": 5.0})))
    for i in range(4):
        t = T0 + i * 60_000_000
        syn.steering.append(-0.5 + 0.25 * i)
        out.append((CHASSIS, t + LOG_DELAY, build(store, TYPES[CHASSIS], {
            **stamp(t), "steering": -0.5 + 0.25 * i, "throttle": 0.3, "frontBrake": 0.0,
            "steeringCommander": "joystick", "autonomousEnabled": True})))
    out.sort(key=lambda x: x[1])
    for topic, _, _ in out:
        syn.counts[topic] = syn.counts.get(topic, 0) + 1
    return out, syn


def write_ros1(path: Path, msgs: list[tuple[str, int, Any]], store: Any) -> None:
    from rosbags.rosbag1 import Writer

    with Writer(path) as w:
        conns = {}
        for topic, t, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, TYPES.get(topic, msg.__msgtype__), typestore=store)
            w.write(conns[topic], t, store.serialize_ros1(msg, msg.__msgtype__))


def write_ros2(path: Path, msgs: list[tuple[str, int, Any]], store: Any, storage: str,
               compression: str | None = None) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    w = Writer(path, version=9, storage_plugin=plugin)
    if compression:
        w.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    with w:
        conns = {}
        for topic, t, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=store)
            w.write(conns[topic], t, store.serialize_cdr(msg, msg.__msgtype__))


def write_mcap_ros1(path: Path, msgs: list[tuple[str, int, Any]], store: Any) -> None:
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros1", library="costmap-data tests")
        channels: dict[str, int] = {}
        for topic, t, msg in msgs:
            if topic not in channels:
                name = msg.__msgtype__.replace("/msg/", "/")
                sid = w.register_schema(name=name, encoding="ros1msg",
                                        data=store.generate_msgdef(msg.__msgtype__)[0].encode())
                channels[topic] = w.register_channel(topic=topic, message_encoding="ros1", schema_id=sid)
            w.add_message(channel_id=channels[topic], log_time=t, publish_time=t,
                          data=store.serialize_ros1(msg, msg.__msgtype__))
        w.finish()


def make_log(folder: Path, fmt: str, name: str = "run1", **kw: Any) -> Synth:
    """Write a synthetic log in ``fmt`` (ros1 | sqlite3 | mcap | mcap_ros1 | sqlite3_zstd_message)."""
    ros1 = fmt in ("ros1", "mcap_ros1")
    store = make_typestore("ros1_noetic" if ros1 else "ros2_humble")
    msgs, syn = messages(store, **kw)
    folder.mkdir(parents=True, exist_ok=True)
    if fmt == "ros1":
        path = folder / f"{name}.bag"
        write_ros1(path, msgs, store)
    elif fmt == "mcap_ros1":
        path = folder / f"{name}.mcap"
        write_mcap_ros1(path, msgs, store)
    else:
        path = folder / name
        storage = "mcap" if fmt.startswith("mcap") else "sqlite3"
        write_ros2(path, msgs, store, storage, "message" if "zstd_message" in fmt else None)
    syn.path = path
    return syn


REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"
