"""ROS message construction and bag writing for the synthetic logs (ROS1, rosbag2 sqlite3, rosbag2 MCAP).

Everything goes through rosbags' own writers and typestores, so rosbags' ``AnyReader`` (and any ROS tool) reads
the result:

- ``ros1``: a ROS1 bag (format 2.0) with LZ4-compressed chunks, messages serialised with the ROS1 Noetic typestore;
- ``ros2``: a rosbag2 folder with sqlite3 storage, CDR messages, type definitions embedded (Humble typestore);
- ``mcap``: a rosbag2 folder with MCAP storage, otherwise as ``ros2``.

The AutoRally chassis message ``autorally_msgs/msg/chassisState`` is not part of any stock typestore; its real
definition is embedded here (:data:`CHASSIS_STATE_DEFINITION`) and registered on every typestore, so the bags carry
it and readers can decode it without AutoRally installed.

A :class:`BagWriter` writes to a hidden temporary name beside the target and renames it into place only when the
bag is complete, so an interrupted run never leaves a bag that looks finished.
"""

from __future__ import annotations

import os
import shutil
from enum import Enum
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
from pydantic import Field

from costmap_data.bags.reader import CHASSIS_STATE_MSG
from costmap_data.config import StageConfig
from costmap_data.errors import InputError
from costmap_data.sim.sensors import SensorLog

CHASSIS_STATE_MSGTYPE = "autorally_msgs/msg/chassisState"
"""The chassis state message type (AutoRally), as registered on the typestores."""

CHASSIS_STATE_DEFINITION = CHASSIS_STATE_MSG
"""The real ``autorally_msgs/chassisState.msg`` definition (one copy, shared with the bag reader)."""

DEFAULT_CALLERID = "/costmap_data_synth"
"""The ROS1 ``callerid`` recorded on every connection."""


class BagFormat(str, Enum):
    """On-disk log format written by ``synth``."""

    ros1 = "ros1"
    ros2 = "ros2"
    mcap = "mcap"


class BagWriteError(InputError):
    """A bag cannot be written (target exists and cannot be replaced, bad topic, bad message)."""


class Topics(StageConfig):
    """Topic names (AutoRally's by default) and frame ids of the logs."""

    imu: str = Field(default="/imu/imu", description="sensor_msgs/Imu topic.")
    gps: str = Field(default="/gpsRoverStatus", description="sensor_msgs/NavSatFix topic.")
    odom: str = Field(default="/pose_estimate", description="nav_msgs/Odometry (state estimate) topic.")
    chassis: str = Field(default="/chassisState", description="autorally_msgs/chassisState topic.")
    image: str = Field(default="/left_camera/image_color/compressed", description="sensor_msgs/CompressedImage topic.")
    camera_info: str = Field(default="/left_camera/camera_info", description="sensor_msgs/CameraInfo topic.")
    imu_frame: str = Field(default="imu", description="frame_id of the IMU messages.")
    gps_frame: str = Field(default="gps", description="frame_id of the GPS fixes.")
    odom_frame: str = Field(default="odom", description="frame_id of the state estimate (its local frame).")
    base_frame: str = Field(default="base_link", description="child_frame_id of the state estimate.")
    chassis_frame: str = Field(default="chassis", description="frame_id of the chassis state.")
    camera_frame: str = Field(default="left_camera_optical", description="frame_id of the images and camera_info.")
    commander: str = Field(default="RC", description="steering/throttle/brake commander written in chassisState.")


def make_typestore(fmt: BagFormat) -> Any:
    """A rosbags typestore for ``fmt`` (ROS1 Noetic or ROS2 Humble) with ``chassisState`` registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if fmt == BagFormat.ros1 else Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(CHASSIS_STATE_DEFINITION, CHASSIS_STATE_MSGTYPE))
    return store


def bag_path(bags_dir: Path, run: str, fmt: BagFormat) -> Path:
    """Where the bag of ``run`` lives: ``bags/<run>.bag`` (ROS1) or the folder ``bags/<run>/`` (rosbag2)."""
    return Path(bags_dir) / (f"{run}.bag" if fmt == BagFormat.ros1 else run)


def _covariance(values: Any, size: int, what: str) -> np.ndarray:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size != size:
        raise BagWriteError(f"{what} needs {size} values, got {arr.size}")
    return arr


class Messages:
    """Builds ROS message objects for one typestore from plain numbers.

    All stamps are integer nanoseconds; vectors are length-3 sequences, quaternions ``(x, y, z, w)``, covariances
    row-major flat (9 or 36 values). ``seq`` only matters for ROS1 headers (ROS2 headers have none).
    """

    def __init__(self, typestore: Any) -> None:
        self.store = typestore
        t = typestore.types
        self._Header = t["std_msgs/msg/Header"]
        self._Time = t["builtin_interfaces/msg/Time"]
        self._has_seq = "seq" in self._Header.__dataclass_fields__
        self._Vector3 = t["geometry_msgs/msg/Vector3"]
        self._Quaternion = t["geometry_msgs/msg/Quaternion"]
        self._Point = t["geometry_msgs/msg/Point"]
        self._Pose = t["geometry_msgs/msg/Pose"]
        self._PoseCov = t["geometry_msgs/msg/PoseWithCovariance"]
        self._Twist = t["geometry_msgs/msg/Twist"]
        self._TwistCov = t["geometry_msgs/msg/TwistWithCovariance"]
        self._Imu = t["sensor_msgs/msg/Imu"]
        self._NavSatFix = t["sensor_msgs/msg/NavSatFix"]
        self._NavSatStatus = t["sensor_msgs/msg/NavSatStatus"]
        self._Odometry = t["nav_msgs/msg/Odometry"]
        self._CompressedImage = t["sensor_msgs/msg/CompressedImage"]
        self._CameraInfo = t["sensor_msgs/msg/CameraInfo"]
        self._RegionOfInterest = t["sensor_msgs/msg/RegionOfInterest"]
        self._Chassis = t[CHASSIS_STATE_MSGTYPE]
        fields = self._CameraInfo.__dataclass_fields__
        self._info_upper = "K" in fields  # ROS1 spells D, K, R, P; ROS2 d, k, r, p

    def header(self, stamp_ns: int, frame_id: str, seq: int = 0) -> Any:
        """A ``std_msgs/Header`` at ``stamp_ns`` (ns since the epoch) in ``frame_id``."""
        stamp_ns = int(stamp_ns)
        if stamp_ns < 0:
            raise BagWriteError(f"header stamp {stamp_ns} ns is negative; stamps are ns since the epoch")
        stamp = self._Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        if self._has_seq:
            return self._Header(seq=int(seq) & 0xFFFFFFFF, stamp=stamp, frame_id=frame_id)
        return self._Header(stamp=stamp, frame_id=frame_id)

    def _vec(self, v: Any) -> Any:
        return self._Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def _quat(self, q: Any) -> Any:
        return self._Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def imu(
        self,
        stamp_ns: int,
        frame_id: str,
        *,
        orientation: Any,
        orientation_covariance: Any,
        angular_velocity: Any,
        angular_velocity_covariance: Any,
        linear_acceleration: Any,
        linear_acceleration_covariance: Any,
        seq: int = 0,
    ) -> Any:
        """``sensor_msgs/Imu``: orientation xyzw, angular velocity rad/s and specific force m/s² in ``frame_id``."""
        return self._Imu(
            header=self.header(stamp_ns, frame_id, seq),
            orientation=self._quat(orientation),
            orientation_covariance=_covariance(orientation_covariance, 9, "orientation_covariance"),
            angular_velocity=self._vec(angular_velocity),
            angular_velocity_covariance=_covariance(angular_velocity_covariance, 9, "angular_velocity_covariance"),
            linear_acceleration=self._vec(linear_acceleration),
            linear_acceleration_covariance=_covariance(
                linear_acceleration_covariance, 9, "linear_acceleration_covariance"
            ),
        )

    def navsatfix(
        self,
        stamp_ns: int,
        frame_id: str,
        *,
        latitude: float,
        longitude: float,
        altitude: float,
        status: int,
        service: int,
        position_covariance: Any,
        position_covariance_type: int,
        seq: int = 0,
    ) -> Any:
        """``sensor_msgs/NavSatFix``: WGS84 degrees and ellipsoid height (m), ENU covariance (m²)."""
        return self._NavSatFix(
            header=self.header(stamp_ns, frame_id, seq),
            status=self._NavSatStatus(status=int(status), service=int(service)),
            latitude=float(latitude),
            longitude=float(longitude),
            altitude=float(altitude),
            position_covariance=_covariance(position_covariance, 9, "position_covariance"),
            position_covariance_type=int(position_covariance_type),
        )

    def odometry(
        self,
        stamp_ns: int,
        frame_id: str,
        child_frame_id: str,
        *,
        position: Any,
        orientation: Any,
        pose_covariance: Any,
        linear_velocity: Any,
        angular_velocity: Any,
        twist_covariance: Any,
        seq: int = 0,
    ) -> Any:
        """``nav_msgs/Odometry``: pose of ``child_frame_id`` in ``frame_id``; twist in ``child_frame_id``."""
        pose = self._Pose(
            position=self._Point(x=float(position[0]), y=float(position[1]), z=float(position[2])),
            orientation=self._quat(orientation),
        )
        twist = self._Twist(linear=self._vec(linear_velocity), angular=self._vec(angular_velocity))
        return self._Odometry(
            header=self.header(stamp_ns, frame_id, seq),
            child_frame_id=child_frame_id,
            pose=self._PoseCov(pose=pose, covariance=_covariance(pose_covariance, 36, "pose_covariance")),
            twist=self._TwistCov(twist=twist, covariance=_covariance(twist_covariance, 36, "twist_covariance")),
        )

    def chassis_state(
        self,
        stamp_ns: int,
        frame_id: str,
        *,
        steering: float,
        throttle: float,
        front_brake: float,
        commander: str,
        autonomous_enabled: bool = False,
        runstop_motion_enabled: bool = True,
        seq: int = 0,
    ) -> Any:
        """``autorally_msgs/chassisState``: normalised steering/throttle/brake and who commands them.

        ``steering`` is the simulator's (+ = left, REP-103); AutoRally's chassis messages count + = right (its
        Gazebo controller sets the wheel angle to -25 deg x steering), so the message carries ``-steering``.
        """
        return self._Chassis(
            header=self.header(stamp_ns, frame_id, seq),
            steering=-float(steering),
            throttle=float(throttle),
            frontBrake=float(front_brake),
            steeringCommander=commander,
            throttleCommander=commander,
            frontBrakeCommander=commander,
            autonomousEnabled=bool(autonomous_enabled),
            runstopMotionEnabled=bool(runstop_motion_enabled),
        )

    def compressed_image(self, stamp_ns: int, frame_id: str, data: bytes, fmt: str = "jpeg", seq: int = 0) -> Any:
        """``sensor_msgs/CompressedImage`` holding the encoded bytes ``data`` (``fmt`` as image_transport)."""
        return self._CompressedImage(
            header=self.header(stamp_ns, frame_id, seq),
            format=fmt,
            data=np.frombuffer(data, dtype=np.uint8),
        )

    def camera_info(
        self,
        stamp_ns: int,
        frame_id: str,
        *,
        width: int,
        height: int,
        distortion_model: str,
        D: Any,
        K: Any,
        R: Any,
        P: Any,
        seq: int = 0,
    ) -> Any:
        """``sensor_msgs/CameraInfo`` (ROS calibration: ``K`` 3×3, ``R`` 3×3, ``P`` 3×4, ``D`` plumb_bob)."""
        mats = {
            "D": np.asarray(D, dtype=np.float64).reshape(-1),
            "K": _covariance(K, 9, "K"),
            "R": _covariance(R, 9, "R"),
            "P": _covariance(P, 12, "P"),
        }
        if not self._info_upper:
            mats = {k.lower(): v for k, v in mats.items()}
        return self._CameraInfo(
            header=self.header(stamp_ns, frame_id, seq),
            height=int(height),
            width=int(width),
            distortion_model=distortion_model,
            binning_x=0,
            binning_y=0,
            roi=self._RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
            **mats,
        )


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of a BGR uint8 image (OpenCV/libjpeg, deterministic for the same pixels and quality)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise BagWriteError(f"JPEG encoding failed for an image of shape {image.shape}")
    return buf.tobytes()


class BagWriter:
    """Write one bag in ``fmt`` at ``path`` (``bag_path``'s layout), atomically.

    Use as a context manager: ``add_topic`` each topic once, then ``write(topic, log_time_ns, message)`` in any
    order (readers sort by log time; ``synth`` writes in time order). On a clean exit the bag is renamed onto
    ``path`` (replacing an older one); on an exception the partial bag is removed and ``path`` is untouched.
    """

    def __init__(self, path: Path, fmt: BagFormat, *, callerid: str = DEFAULT_CALLERID) -> None:
        self.path = Path(path)
        self.fmt = BagFormat(fmt)
        self.callerid = callerid
        self.typestore = make_typestore(self.fmt)
        self.messages = Messages(self.typestore)
        self._writer: Any = None
        self._connections: dict[str, tuple[Any, str]] = {}
        self._counts: dict[str, int] = {}
        # ROS1 writes a file; rosbag2 writes a folder whose storage file is named after the folder, so the
        # temporary folder holds a sub-folder with the final name.
        self._tmp_root = self.path.parent / f".{self.path.name}.partial"
        self._tmp_bag = self._tmp_root / self.path.name

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, per topic."""
        return dict(self._counts)

    def open(self) -> None:
        """Create the temporary bag (removing a stale one from an interrupted run)."""
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as Writer2

        if self._tmp_root.exists():
            shutil.rmtree(self._tmp_root)
        self._tmp_root.mkdir(parents=True)
        if self.fmt == BagFormat.ros1:
            writer: Any = Writer1(self._tmp_bag)
            writer.set_compression(Writer1.CompressionFormat.LZ4)
        else:
            plugin = StoragePlugin.SQLITE3 if self.fmt == BagFormat.ros2 else StoragePlugin.MCAP
            writer = Writer2(self._tmp_bag, version=Writer2.VERSION_LATEST, storage_plugin=plugin)
        writer.open()
        self._writer = writer

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Register ``topic`` with message type ``msgtype`` (e.g. ``sensor_msgs/msg/Imu``)."""
        if self._writer is None:
            raise BagWriteError("bag is not open; use BagWriter as a context manager", path=self.path)
        if topic in self._connections:
            raise BagWriteError(f"topic {topic!r} was added twice", path=self.path)
        if msgtype not in self.typestore.types:
            raise BagWriteError(f"message type {msgtype!r} is unknown to the typestore", path=self.path)
        if self.fmt == BagFormat.ros1:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore, callerid=self.callerid)
        else:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
        self._connections[topic] = (conn, msgtype)
        self._counts[topic] = 0

    def write(self, topic: str, log_time_ns: int, message: Any) -> None:
        """Serialise ``message`` with the typestore and record it on ``topic`` at ``log_time_ns``."""
        try:
            conn, msgtype = self._connections[topic]
        except KeyError:
            raise BagWriteError(f"topic {topic!r} was not added before writing", path=self.path) from None
        if self.fmt == BagFormat.ros1:
            data = self.typestore.serialize_ros1(message, msgtype)
        else:
            data = self.typestore.serialize_cdr(message, msgtype)
        self._writer.write(conn, int(log_time_ns), data)
        self._counts[topic] += 1

    def close(self) -> None:
        """Finish the bag and move it onto ``path``."""
        self._writer.close()
        self._writer = None
        if self.path.is_dir():
            shutil.rmtree(self.path)
        elif self.path.exists():
            self.path.unlink()
        os.replace(self._tmp_bag, self.path)
        self._tmp_root.rmdir()

    def abort(self) -> None:
        """Drop the partial bag; ``path`` is left as it was."""
        writer, self._writer = self._writer, None
        if writer is not None and self.fmt != BagFormat.ros1:
            writer.abort()
        elif writer is not None and getattr(writer, "bio", None) is not None:
            writer.bio.close()
        if self._tmp_root.exists():
            shutil.rmtree(self._tmp_root)

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


# ------------------------------------------------------------------------------ sensor streams -> messages
def sensor_events(log: SensorLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All non-camera messages as (log_time, stream, row) sorted by log time (ties: stream order, then row)."""
    streams = [log.imu.log_time_ns, log.gps.log_time_ns, log.odom.log_time_ns, log.chassis.log_time_ns]
    times = np.concatenate(streams)
    kinds = np.concatenate([np.full(len(s), i) for i, s in enumerate(streams)])
    rows = np.concatenate([np.arange(len(s)) for s in streams])
    order = np.lexsort((rows, kinds, times))
    return times[order], kinds[order], rows[order]


def sensor_message(m: Messages, log: SensorLog, topics: Topics, kind: int, k: int) -> tuple[str, Any]:
    """``(topic, message)`` of row ``k`` of stream ``kind`` (0 IMU, 1 GPS, 2 odom, 3 chassis; see sensor_events)."""
    if kind == 0:
        imu = log.imu
        return topics.imu, m.imu(
            imu.stamp_ns[k], topics.imu_frame, orientation=imu.orientation[k],
            orientation_covariance=imu.orientation_covariance, angular_velocity=imu.angular_velocity[k],
            angular_velocity_covariance=imu.angular_velocity_covariance,
            linear_acceleration=imu.linear_acceleration[k],
            linear_acceleration_covariance=imu.linear_acceleration_covariance, seq=k)
    if kind == 1:
        gps = log.gps
        return topics.gps, m.navsatfix(
            gps.stamp_ns[k], topics.gps_frame, latitude=gps.latitude[k], longitude=gps.longitude[k],
            altitude=gps.altitude[k], status=int(gps.status[k]), service=gps.service,
            position_covariance=gps.position_covariance, position_covariance_type=gps.position_covariance_type, seq=k)
    if kind == 2:
        od = log.odom
        return topics.odom, m.odometry(
            od.stamp_ns[k], topics.odom_frame, topics.base_frame, position=od.position[k],
            orientation=od.orientation[k], pose_covariance=od.pose_covariance, linear_velocity=od.linear_velocity[k],
            angular_velocity=od.angular_velocity[k], twist_covariance=od.twist_covariance, seq=k)
    ch = log.chassis
    return topics.chassis, m.chassis_state(
        ch.stamp_ns[k], topics.chassis_frame, steering=ch.steering[k], throttle=ch.throttle[k],
        front_brake=ch.front_brake[k], commander=topics.commander, seq=k)


def camera_info_fields(camera: Any) -> dict[str, Any]:
    """The keyword arguments of :meth:`Messages.camera_info` for a ``CameraModel``."""
    return {"width": camera.width, "height": camera.height, "distortion_model": camera.distortion_model,
            "D": camera.D, "K": camera.K, "R": camera.R, "P": camera.P}
