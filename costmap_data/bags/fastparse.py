"""Rows of ``nav_msgs/Odometry`` and ``sensor_msgs/CameraInfo`` read straight from their serialised bytes.

Extract otherwise deserialises these with rosbags (~40 µs a message) and then picks the fields; a make demo log
has 1.25 Odometry and 1 CameraInfo per camera frame, so that was ~15 % of header-mode extract. The parsers return
the same rows as :func:`~costmap_data.bags.series.odom_row` and :func:`~costmap_data.bags.series.camera_info_row`
(tested equal on rosbags' own serialisation, ROS1 and CDR). Any layout that does not add up raises ValueError and
the caller deserialises the message the usual way.

ROS1: ``seq u32, sec u32, nsec u32, frame_id`` then the fields, packed. CDR (little-endian only): a 4-byte
encapsulation header, ``sec i32, nanosec u32, frame_id``, strings and sequence counts 4-aligned, float64 8-aligned
(offsets from the end of the encapsulation header).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from costmap_data.bags.frames import _string

ODOM_TYPE = "nav_msgs/msg/Odometry"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
_ODOM_DOUBLES = 3 + 4 + 36 + 3 + 3 + 36


def _header(raw: bytes | memoryview, is_ros1: bool) -> tuple[memoryview, int, str, int]:
    """(payload view, header stamp ns, frame_id, position after the header)."""
    buf = memoryview(raw).cast("B")
    if is_ros1:
        if len(buf) < 16:
            raise ValueError("too short")
        sec, nsec = int.from_bytes(buf[4:8], "little"), int.from_bytes(buf[8:12], "little")
        frame_id, pos = _string(buf, 12, False)
    else:
        if len(buf) < 16 or bytes(buf[:2]) != b"\x00\x01":
            raise ValueError("not little-endian CDR")
        buf = buf[4:]
        sec, nsec = int.from_bytes(buf[0:4], "little", signed=True), int.from_bytes(buf[4:8], "little")
        frame_id, pos = _string(buf, 8, True)
    return buf, sec * 1_000_000_000 + nsec, frame_id, pos


def _doubles(buf: memoryview, pos: int, n: int, cdr: bool) -> tuple[np.ndarray, int]:
    if cdr:
        pos = (pos + 7) & ~7
    end = pos + 8 * n
    if end > len(buf):
        raise ValueError("doubles run past the end")
    return np.frombuffer(buf[pos:end], "<f8").astype(np.float64), end


def parse_odometry(raw: bytes | memoryview, is_ros1: bool) -> tuple[int, str, str, dict[str, Any]]:
    """(header stamp ns, frame_id, child_frame_id, :func:`~costmap_data.bags.series.odom_row`) of an Odometry."""
    cdr = not is_ros1
    buf, header_ns, frame_id, pos = _header(raw, is_ros1)
    child, pos = _string(buf, pos, cdr)
    v, end = _doubles(buf, pos, _ODOM_DOUBLES, cdr)
    if end != len(buf):
        raise ValueError("size does not match nav_msgs/Odometry")
    row = {"position": v[0:3], "orientation": v[3:7], "linear_velocity": v[43:46], "angular_velocity": v[46:49],
           "pose_covariance": v[7:43], "twist_covariance": v[49:85]}
    return header_ns, frame_id, child, row


def parse_camera_info(raw: bytes | memoryview, is_ros1: bool) -> tuple[int, str, str, dict[str, Any]]:
    """(header stamp ns, frame_id, "", :func:`~costmap_data.bags.series.camera_info_row`) of a CameraInfo."""
    cdr = not is_ros1
    buf, header_ns, frame_id, pos = _header(raw, is_ros1)
    if cdr:
        pos = (pos + 3) & ~3
    if pos + 8 > len(buf):
        raise ValueError("too short")
    height, width = int.from_bytes(buf[pos:pos + 4], "little"), int.from_bytes(buf[pos + 4:pos + 8], "little")
    model, pos = _string(buf, pos + 8, cdr)
    if cdr:
        pos = (pos + 3) & ~3
    if pos + 4 > len(buf):
        raise ValueError("too short")
    nd = int.from_bytes(buf[pos:pos + 4], "little")
    if nd > (len(buf) - pos) // 8:
        raise ValueError("D runs past the end")
    d, pos = _doubles(buf, pos + 4, nd, cdr)
    k, pos = _doubles(buf, pos, 9, cdr)
    r, pos = _doubles(buf, pos, 9, cdr)
    p, pos = _doubles(buf, pos, 12, cdr)
    rest = len(buf) - pos  # binning_x, binning_y, roi (4 x u32, bool); CDR may pad the end to 4 bytes
    if not (rest == 25 or (cdr and 25 <= rest <= 28)):
        raise ValueError("size does not match sensor_msgs/CameraInfo")
    row = {"width": width, "height": height, "K": k, "D": d, "R": r, "P": p, "_distortion_model": model}
    return header_ns, frame_id, "", row


FAST_ROWS = {ODOM_TYPE: ("odom", parse_odometry), CAMERA_INFO_TYPE: ("camera_info", parse_camera_info)}
"""msgtype -> (the series role whose rows it makes, parser returning ``(header ns, frame_id, child_frame_id, row)``
for :meth:`~costmap_data.bags.series.Collector.add_row`)."""
