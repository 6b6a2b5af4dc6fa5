"""Typed configs of the bag commands (``info``, ``extract``) and the topic-role overrides they share."""

from __future__ import annotations

import os
from enum import Enum
from pathlib import Path

from pydantic import Field, field_validator, model_validator

from costmap_data.config import StageConfig
from costmap_data.errors import ConfigError

ABSOLUTE_S = 1e9
"""A window bound from this many seconds on (2001-09-09) is an absolute UNIX time, below it relative to the log."""


class ImageCheck(str, Enum):
    """How CompressedImage bytes are validated before they are kept as-is.

    ``decode``: the structure is parsed (size from the JPEG SOF / PNG IHDR header) *and* the image is decoded
    once, strictly (JPEG with libjpeg-turbo at 1/8 scale, plus the table, zeroed-data and neighbour tests of
    :mod:`costmap_data.bags.jpegcheck`); ``full``: all of that plus a strict full-resolution decode of each JPEG
    and the garbage-block test of :mod:`costmap_data.bags.jpegblocks` (catches most of the damage that decodes
    without a complaint and ``decode`` lets through, for about 2.7x its CPU time); ``header``: only the structure
    is parsed (markers, size, end of image), which is several times faster but misses damage inside the
    entropy-coded data.
    """

    decode = "decode"
    full = "full"
    header = "header"


class TopicRoles(StageConfig):
    """Topic chosen for each role; ``None`` = auto-detect from the message types."""

    camera: str | None = Field(default=None, description="Camera topic (sensor_msgs/CompressedImage or Image).")
    camera_info: str | None = Field(default=None, description="Camera calibration topic (sensor_msgs/CameraInfo).")
    imu: str | None = Field(default=None, description="IMU topic (sensor_msgs/Imu).")
    gps: str | None = Field(default=None, description="GPS fix topic (sensor_msgs/NavSatFix).")
    odom: str | None = Field(default=None, description="State-estimate topic (nav_msgs/Odometry).")
    chassis: str | None = Field(default=None, description="Chassis topic (autorally_msgs/chassisState or similar).")


def _check_typestore(value: str) -> str:
    from rosbags.typesys import Stores

    names = sorted(s.value for s in Stores)
    if value != "auto" and value not in names:
        raise ValueError(f"unknown typestore {value!r}; use 'auto' or one of {', '.join(names)}")
    return value


class BagReadConfig(StageConfig):
    """What every bag command shares: the default type store and the topic-role overrides."""

    typestore: str = Field(
        "auto",
        description="Type store for logs without embedded definitions (rosbags Stores name, e.g. ros2_humble); "
        "'auto' = ros1_noetic for ROS1, ros2_humble for ROS2.",
    )
    topics: TopicRoles = Field(default_factory=lambda: TopicRoles(), description="Topic-role overrides.")
    include_topics: list[str] = Field(
        default_factory=list, description="Only topics matching one of these globs (fnmatch, e.g. '/left_camera/*') "
        "are auto-detected for a role; empty: every topic. An explicit role override is always used.")
    exclude_topics: list[str] = Field(
        default_factory=list, description="Topics matching one of these globs are never auto-detected for a role.")

    @field_validator("typestore")
    @classmethod
    def _typestore(cls, value: str) -> str:
        return _check_typestore(value)


class InfoConfig(BagReadConfig):
    """Config of ``costmap-data info``."""

    gap_factor: float = Field(
        5.0, gt=1.0, description="A gap is a pause between messages longer than this many median periods."
    )


class ExtractConfig(BagReadConfig):
    """Config of the ``extract`` stage (everything that changes its output; workers do not)."""

    use_log_time: bool = Field(
        False, description="Use the log (receive) time as the frame/sample stamp instead of the header stamp."
    )
    image_check: ImageCheck = Field(ImageCheck.decode, description="Validation of CompressedImage bytes.")
    max_shard_bytes: int = Field(
        1 << 30, gt=0, description="Upper bound on the bytes of one frames-*.h5 shard."
    )
    cameras: list[str] = Field(
        default_factory=list, description="More camera topics (or ['all']: every other image topic), each "
        "extracted to its own frames set raw/<run>/cameras/<name>/; the camera role's topic stays in raw/<run>/.")
    start: float | None = Field(
        None, description="Keep messages logged from this time on: seconds after the log's first message, or an "
        f"absolute UNIX time in seconds (values >= {ABSOLUTE_S:.0e}). None: from the start.")
    end: float | None = Field(None, description="Keep messages logged up to this time (same units as start).")

    @model_validator(mode="after")
    def _window(self) -> ExtractConfig:
        s, e = self.start, self.end
        if s is not None and e is not None and (s >= ABSOLUTE_S) == (e >= ABSOLUTE_S) and e <= s:
            raise ValueError(f"end {e} must be after start {s}")
        if any(v is not None and v < 0 for v in (s, e)):
            raise ValueError("start and end must not be negative")
        return self

    def window_ns(self, first_ns: int) -> tuple[int, int] | None:
        """The kept log-time range ``[lo, hi]`` in ns for a log whose first message is at ``first_ns``; None when
        no window is set."""
        if self.start is None and self.end is None:
            return None

        def ns(value: float | None, default: int) -> int:
            if value is None:
                return default
            return int(round(value * 1e9)) + (0 if value >= ABSOLUTE_S else first_ns)

        return ns(self.start, 0), ns(self.end, 2**63 - 1)


def topic_selected(topic: str, include: list[str], exclude: list[str]) -> bool:
    """Whether ``topic`` passes the include/exclude globs (``fnmatch``; empty ``include`` = everything)."""
    from fnmatch import fnmatchcase

    if include and not any(fnmatchcase(topic, p) for p in include):
        return False
    return not any(fnmatchcase(topic, p) for p in exclude)


def default_workers() -> int:
    """Worker processes when none is given: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def read_topic_map(path: Path) -> dict[str, str]:
    """Read a topic-map YAML file ``{role: topic}`` (roles: camera, camera_info, imu, gps, odom, chassis)."""
    import yaml

    if not path.is_file():
        raise ConfigError("topic-map file not found", path=path, hint="pass a YAML file such as 'imu: /imu/data'")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ConfigError(f"cannot parse topic-map YAML: {err}", path=path) from err
    data = {} if data is None else data
    roles = set(TopicRoles.model_fields)
    if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
        raise ConfigError("topic map must be a mapping of role to topic name", path=path)
    if unknown := sorted(set(data) - roles):
        raise ConfigError(
            f"unknown role(s) {', '.join(map(str, unknown))} in topic map", path=path,
            hint=f"roles are {', '.join(sorted(roles))}",
        )
    return {str(k): v for k, v in data.items()}
