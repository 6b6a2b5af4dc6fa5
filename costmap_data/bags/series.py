"""Sensor messages -> rows of the raw-series groups (imu, gps, odom, chassis, camera_info), and stamp handling.

Every role topic is collected by a :class:`Collector`: each decoded message becomes one row (a dict of numbers
and small arrays) with its header stamp and log time. :meth:`Collector.finish` picks the stamp, sorts by it
(stable, so equal stamps keep log order), drops duplicate stamps (the first logged is kept) and returns arrays
plus the counts for the report. Field names follow ``docs/ARCHITECTURE.md`` (raw-series).
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def header_stamp_ns(msg: Any) -> int | None:
    """``header.stamp`` in int ns, or ``None`` when the message has no header."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    stamp = header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _xyz(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _xyzw(q: Any) -> list[float]:
    return [float(q.x), float(q.y), float(q.z), float(q.w)]


def _arr(v: Any, n: int) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size != n:
        raise ValueError(f"expected {n} values, got {a.size}")
    return a


def imu_row(msg: Any) -> dict[str, Any]:
    """sensor_msgs/Imu -> orientation (4,) xyzw, angular_velocity (3,) rad/s, linear_acceleration (3,) m/s²."""
    return {
        "orientation": _xyzw(msg.orientation),
        "angular_velocity": _xyz(msg.angular_velocity),
        "linear_acceleration": _xyz(msg.linear_acceleration),
        "orientation_covariance": _arr(msg.orientation_covariance, 9),
        "angular_velocity_covariance": _arr(msg.angular_velocity_covariance, 9),
        "linear_acceleration_covariance": _arr(msg.linear_acceleration_covariance, 9),
    }


def gps_row(msg: Any) -> dict[str, Any]:
    """sensor_msgs/NavSatFix -> latitude/longitude (deg), altitude (m), status, service, covariance (9,)."""
    return {
        "latitude": float(msg.latitude),
        "longitude": float(msg.longitude),
        "altitude": float(msg.altitude),
        "status": int(msg.status.status),
        "service": int(msg.status.service),
        "position_covariance": _arr(msg.position_covariance, 9),
        "position_covariance_type": int(msg.position_covariance_type),
    }


def odom_row(msg: Any) -> dict[str, Any]:
    """nav_msgs/Odometry -> pose in ``header.frame_id``, twist in ``child_frame_id``, covariances (36,)."""
    return {
        "position": _xyz(msg.pose.pose.position),
        "orientation": _xyzw(msg.pose.pose.orientation),
        "linear_velocity": _xyz(msg.twist.twist.linear),
        "angular_velocity": _xyz(msg.twist.twist.angular),
        "pose_covariance": _arr(msg.pose.covariance, 36),
        "twist_covariance": _arr(msg.twist.covariance, 36),
    }


_CHASSIS_NAMES = {"frontBrake": "front_brake"}


def chassis_row(msg: Any) -> dict[str, Any]:
    """Chassis message -> every top-level numeric/bool field by name (``frontBrake`` -> ``front_brake``)."""
    row: dict[str, Any] = {}
    for name in getattr(msg, "__dataclass_fields__", {}):
        value = getattr(msg, name)
        if isinstance(value, bool | np.bool_):
            row[_CHASSIS_NAMES.get(name, name)] = bool(value)
        elif isinstance(value, int | float | np.integer | np.floating):
            row[_CHASSIS_NAMES.get(name, name)] = float(value) if isinstance(value, float | np.floating) else int(value)
    return row


def _field(msg: Any, lower: str) -> Any:
    """ROS2 names fields ``k``/``d``; ROS1 definitions use ``K``/``D``."""
    return getattr(msg, lower) if hasattr(msg, lower) else getattr(msg, lower.upper())


def camera_info_row(msg: Any) -> dict[str, Any]:
    """sensor_msgs/CameraInfo -> width, height, K (9,), D (k,), R (9,), P (12,)."""
    return {
        "width": int(msg.width),
        "height": int(msg.height),
        "K": _arr(_field(msg, "k"), 9),
        "D": np.asarray(_field(msg, "d"), dtype=np.float64).reshape(-1),
        "R": _arr(_field(msg, "r"), 9),
        "P": _arr(_field(msg, "p"), 12),
        "_distortion_model": str(msg.distortion_model),
    }


_IMU_DOUBLES = 4 + 9 + 3 + 9 + 3 + 9


IMU_SLICES = {
    "orientation": slice(0, 4), "orientation_covariance": slice(4, 13), "angular_velocity": slice(13, 16),
    "angular_velocity_covariance": slice(16, 25), "linear_acceleration": slice(25, 28),
    "linear_acceleration_covariance": slice(28, 37),
}
"""Where each raw-series imu field sits among the 37 float64 after an Imu message's header."""


_ROS1_HEAD = struct.Struct("<4xLLL")
"""ROS1 header: seq (skipped), stamp sec, nsec, then the frame_id's length."""
_CDR_HEAD = struct.Struct("<4xlLL")
"""CDR: the encapsulation header (skipped), stamp sec (signed), nanosec, then the frame_id's length."""


def imu_payload(raw: bytes | memoryview, is_ros1: bool) -> tuple[int, str, bytes]:
    """(header stamp ns, frame_id, the 37 little-endian float64 as bytes) of a serialised ``sensor_msgs/Imu``.

    After the header the message is 37 float64 (orientation 4, its covariance 9, angular velocity 3, covariance
    9, linear acceleration 3, covariance 9); CDR aligns them to 8 bytes. Raises ValueError when the size does
    not add up (big-endian CDR, an unexpected definition): the caller then deserialises normally.
    """
    buf = memoryview(raw).cast("B")
    if len(buf) < 16:
        raise ValueError("too short")
    if is_ros1:
        sec, nsec, n = _ROS1_HEAD.unpack_from(buf)
        frame_id = buf[16:16 + n].tobytes()
        pos = 16 + n
    else:
        if buf[:2] != b"\x00\x01":
            raise ValueError("not little-endian CDR")
        sec, nsec, n = _CDR_HEAD.unpack_from(buf)
        frame_id = buf[16:16 + n].tobytes().rstrip(b"\0")
        pos = 4 + ((12 + n + 7) & ~7)
    if len(buf) - pos != 8 * _IMU_DOUBLES:
        raise ValueError("size does not match sensor_msgs/Imu")
    return sec * 1_000_000_000 + nsec, frame_id.decode("utf-8"), buf[pos:].tobytes()


def imu_block(raws: Sequence[bytes | memoryview], is_ros1: bool) -> tuple[np.ndarray, str, np.ndarray]:
    """:func:`imu_payload` of many messages at once: (header stamps ns, int64; the frame_id; the payloads, one
    uint8 row of 37 float64 each), when every message has the first one's size, frame_id and layout (a recorder
    writes them so); raises ValueError otherwise (the caller then takes them one by one)."""
    _, frame_id, _ = imu_payload(raws[0], is_ros1)
    size = len(raws[0])
    if any(len(r) != size for r in raws):
        raise ValueError("messages of different sizes")
    rows = np.frombuffer(b"".join(raws), np.uint8).reshape(len(raws), size)
    n = int.from_bytes(rows[0, 12:16].tobytes(), "little")
    pos = 16 + n if is_ros1 else 4 + ((12 + n + 7) & ~7)
    same = rows[:, 12:16 + n] == rows[0, 12:16 + n]  # frame_id length and text
    if not is_ros1:
        same = np.concatenate([same, rows[:, 0:2] == np.array([0, 1], np.uint8)], axis=1)  # little-endian CDR
    if not same.all():
        raise ValueError("messages of different layouts")
    sec = rows[:, 4:8].copy().view("<u4" if is_ros1 else "<i4").astype(np.int64)
    nsec = rows[:, 8:12].copy().view("<u4").astype(np.int64)
    return (sec * 1_000_000_000 + nsec).reshape(-1), frame_id, rows[:, pos:]


def parse_imu(raw: bytes | memoryview, is_ros1: bool) -> tuple[int, str, dict[str, Any]]:
    """(header stamp ns, frame_id, row) of a serialised ``sensor_msgs/Imu`` (see :func:`imu_payload`)."""
    header_ns, frame_id, payload = imu_payload(raw, is_ros1)
    v = np.frombuffer(payload, "<f8")
    return header_ns, frame_id, {name: v[sl].copy() for name, sl in IMU_SLICES.items()}


ROW_MAKERS: dict[str, Callable[[Any], dict[str, Any]]] = {
    "imu": imu_row, "gps": gps_row, "odom": odom_row, "chassis": chassis_row, "camera_info": camera_info_row,
}
_DTYPES = {"status": np.int8, "service": np.uint16, "position_covariance_type": np.uint8, "width": np.int32,
           "height": np.int32}


class StampChooser:
    """Picks each message's stamp: header by default, log time with ``use_log_time``.

    When the first message of a topic has a zero (unset) header stamp, the topic uses log time (a warning
    says so). A later zero stamp on a header-stamped topic returns ``None`` (the message is dropped).
    """

    def __init__(self, topic: str, use_log_time: bool) -> None:
        self.topic = topic
        self.use_log = use_log_time
        self.decided = use_log_time
        self.warning: str | None = None

    def choose(self, header_ns: int | None, log_ns: int) -> int | None:
        if not self.decided:
            self.decided = True
            if not header_ns:
                self.use_log = True
                self.warning = (
                    f"{self.topic}: messages carry no header stamp (zero or no header): the log time is used"
                )
        if self.use_log:
            return log_ns
        return header_ns if header_ns else None


@dataclass
class StampOrder:
    """Sort + dedup of one topic's stamps: ``keep`` indexes (in stamp order), counts for the report."""

    keep: np.ndarray
    out_of_order: int
    duplicates: int


def order_stamps(stamps: np.ndarray) -> StampOrder:
    """Stable sort by stamp; of equal stamps the first (in log order) is kept."""
    stamps = np.asarray(stamps, dtype=np.int64)
    if stamps.size == 0:
        return StampOrder(np.zeros(0, np.int64), 0, 0)
    out_of_order = int(np.count_nonzero(np.diff(stamps) < 0))
    order = np.argsort(stamps, kind="stable")
    s = stamps[order]
    first = np.ones(s.size, bool)
    first[1:] = s[1:] != s[:-1]
    return StampOrder(order[first], out_of_order, int(np.count_nonzero(~first)))


class _Columns:
    """Growable column store: fixed-shape columns in preallocated numpy buffers, ragged ones in lists.

    A row that does not fit (wrong shape) raises ValueError before anything of it is stored.
    """

    RAGGED = frozenset({"D"})

    def __init__(self, capacity: int) -> None:
        self.n = 0
        self.capacity = max(16, int(capacity))
        self.fixed: dict[str, np.ndarray] = {}
        self.fill: dict[str, Any] = {}
        self.ragged: dict[str, list[Any]] = {}

    def _column(self, name: str, value: Any) -> np.ndarray:
        arr = np.asarray(value)
        dtype: Any = _DTYPES.get(name) or (np.bool_ if arr.dtype == np.bool_ else np.float64)
        fill = False if dtype is np.bool_ else (0 if np.issubdtype(dtype, np.integer) else np.nan)
        self.fill[name] = fill
        buf = np.full((self.capacity, *arr.shape), fill, dtype=dtype)
        self.fixed[name] = buf
        return buf

    def append(self, row: dict[str, Any]) -> None:
        i = self.n
        if i == self.capacity:
            self.capacity *= 2
            for name, buf in self.fixed.items():
                grown = np.full((self.capacity, *buf.shape[1:]), self.fill[name], dtype=buf.dtype)
                grown[:i] = buf[:i]
                self.fixed[name] = grown
        ragged = {}
        for name, value in row.items():
            if name.startswith("_") or name in self.RAGGED:
                ragged[name] = value
                continue
            target = self.fixed.get(name)
            if target is None:
                target = self._column(name, value)
            target[i] = value
        for name, value in ragged.items():
            self.ragged.setdefault(name, [None] * i).append(value)
        for col in self.ragged.values():
            if len(col) == i:
                col.append(None)
        self.n = i + 1


@dataclass
class Collector:
    """Rows of one role topic, stored by column; ``dropped`` counts reasons of messages not kept.

    ``expected`` (the log's message count for the topic) sizes the column buffers up front.
    """

    role: str
    topic: str
    msgtype: str
    use_log_time: bool
    expected: int = 0
    stamps: list[int] = field(default_factory=list)
    dropped: Counter[str] = field(default_factory=Counter)
    frame_id: str = ""
    child_frame_id: str = ""

    def __post_init__(self) -> None:
        self.chooser = StampChooser(self.topic, self.use_log_time)
        self.make = ROW_MAKERS[self.role]
        self.columns = _Columns(self.expected)
        self.packed: list[bytes] = []  # IMU fast path: 37 float64 per message, unpacked in bulk

    def add_packed(self, payload: bytes, header_ns: int, frame_id: str, log_ns: int) -> None:
        """Add one IMU message given as :func:`imu_payload` bytes (unpacked in bulk later)."""
        stamp = self.chooser.choose(header_ns, log_ns)
        if stamp is None:
            self.dropped["zero_header_stamp"] += 1
            return
        if not self.stamps:
            self.frame_id = frame_id
        self.packed.append(payload)
        self.stamps.append(stamp)

    def add_packed_block(self, header_ns: np.ndarray, frame_id: str, payload: np.ndarray, log_ns: np.ndarray) -> None:
        """:meth:`add_packed` of many IMU messages at once (:func:`imu_block`): the same stamps, drops and rows."""
        if not header_ns.size:
            return
        chooser = self.chooser
        if not chooser.decided:  # the first message decides between header and log time
            chooser.choose(int(header_ns[0]), int(log_ns[0]))
        if chooser.use_log:
            keep, stamps = None, log_ns
        else:
            keep = header_ns != 0
            stamps = header_ns[keep]
            if stamps.size < header_ns.size:
                self.dropped["zero_header_stamp"] += int(header_ns.size - stamps.size)
        if not stamps.size:
            return
        if not self.stamps:
            self.frame_id = frame_id
        self.packed.append((payload if keep is None else payload[keep]).tobytes())
        self.stamps.extend(stamps.tolist())

    def _unpack(self) -> None:
        if not self.packed:
            return
        v = np.frombuffer(b"".join(self.packed), "<f8").reshape(-1, _IMU_DOUBLES)
        self.packed = []
        for row in v:
            self.columns.append({name: row[sl] for name, sl in IMU_SLICES.items()})

    def add(self, msg: Any, log_ns: int) -> None:
        """Add one decoded message (raises ValueError/AttributeError for a malformed one)."""
        row = self.make(msg)
        header = getattr(msg, "header", None)
        self.add_row(row, header_stamp_ns(msg), str(getattr(header, "frame_id", "")),
                     str(getattr(msg, "child_frame_id", "")), log_ns)

    def add_row(self, row: dict[str, Any], header_ns: int | None, frame_id: str, child_frame_id: str,
                log_ns: int) -> None:
        """Add one row made without a decoded message (see :func:`parse_imu`)."""
        stamp = self.chooser.choose(header_ns, log_ns)
        if stamp is None:
            self.dropped["zero_header_stamp"] += 1
            return
        self._unpack()  # keep rows in arrival order if both paths were used
        self.columns.append(row)
        if not self.stamps:
            self.frame_id, self.child_frame_id = frame_id, child_frame_id
        self.stamps.append(stamp)

    def finish(self) -> tuple[dict[str, np.ndarray], dict[str, Any], StampOrder]:
        """Arrays (``stamp_ns`` first) in stamp order without duplicates, group attrs, and the stamp order."""
        if self.packed and not self.columns.n:  # only fast-path rows: build the columns in one go
            v = np.frombuffer(b"".join(self.packed), "<f8").reshape(-1, _IMU_DOUBLES)
            self.packed = []
            self.columns.n = v.shape[0]
            self.columns.fixed = {name: v[:, sl] for name, sl in IMU_SLICES.items()}
        self._unpack()
        order = order_stamps(np.asarray(self.stamps, np.int64))
        keep = order.keep
        attrs: dict[str, Any] = {"topic": self.topic, "msgtype": self.msgtype, "frame_id": self.frame_id}
        if self.role == "odom":
            attrs["child_frame_id"] = self.child_frame_id
        cols = self.columns
        arrays: dict[str, np.ndarray] = {"stamp_ns": np.asarray(self.stamps, np.int64)[keep]}
        for name, buf in cols.fixed.items():
            arrays[name] = buf[: cols.n][keep]
        if "D" in cols.ragged:
            rows = [np.asarray(cols.ragged["D"][i], np.float64).reshape(-1) for i in keep.tolist()]
            d = np.full((len(rows), max((r.size for r in rows), default=0)), np.nan)
            for i, r in enumerate(rows):
                d[i, : r.size] = r
            arrays["D"] = d
        if self.role == "camera_info":
            models = sorted({str(cols.ragged["_distortion_model"][i]) for i in keep.tolist()})
            attrs["distortion_model"] = models[0] if len(models) == 1 else ",".join(models)
        return arrays, attrs, order
