"""Topic roles: which topic extract uses for the camera, camera_info, IMU, GPS, state estimate and chassis.

Auto-detection goes by message type; where several topics qualify, the choice is deterministic: preferred type
first (CompressedImage over Image, so logged JPEG bytes pass through), then name hints (``left`` cameras, GPS
``rover`` over ``base``, camera_info beside the chosen camera), then the most messages, then the name.
An override (``--camera-topic`` … or a topic map) must name a topic of the log with a type the role accepts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from costmap_data.bags.config import TopicRoles
from costmap_data.bags.reader import TopicMeta
from costmap_data.errors import BagError

ROLES = ("camera", "camera_info", "imu", "gps", "odom", "chassis")

ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "camera": ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image"),
    "camera_info": ("sensor_msgs/msg/CameraInfo",),
    "imu": ("sensor_msgs/msg/Imu",),
    "gps": ("sensor_msgs/msg/NavSatFix",),
    "odom": ("nav_msgs/msg/Odometry",),
    "chassis": ("autorally_msgs/msg/chassisState",),
}
"""Types each role auto-detects, most preferred first."""

OVERRIDE_TYPES: dict[str, tuple[str, ...]] = {**ROLE_TYPES, "chassis": ()}
"""Types an override may name; an empty tuple = any type (chassis: numeric fields are taken by name)."""

_HINTS: dict[str, tuple[tuple[str, int], ...]] = {
    "camera": (("left", -2), ("color", -1), ("right", 1), ("depth", 3), ("thumb", 2)),
    "gps": (("rover", -2), ("fix", -1), ("base", 3)),
    "odom": (("pose_estimate", -2), ("filtered", -1), ("ground_truth", 2)),
    "imu": (("imu/imu", -1), ("data", -1), ("raw", 1)),
}


class TopicRoleError(BagError):
    """A topic override names a topic the log lacks, or one whose type the role cannot use."""


@dataclass(frozen=True)
class RoleChoice:
    """The topic chosen for one role (``None`` when the log has none) and how it was chosen."""

    role: str
    topic: str | None
    msgtype: str | None
    how: str  # "auto" | "override" | "none"
    candidates: tuple[str, ...] = ()


def _hint_score(role: str, topic: str) -> int:
    low = topic.lower()
    return sum(weight for word, weight in _HINTS.get(role, ()) if word in low)


def _namespace(topic: str) -> str:
    return topic.rsplit("/", 1)[0] if "/" in topic.strip("/") else ""


def _auto(role: str, topics: Mapping[str, TopicMeta], camera: str | None) -> RoleChoice:
    types = ROLE_TYPES[role]
    cands = [t for t in topics.values() if t.msgtype in types]
    if not cands:
        return RoleChoice(role, None, None, "none")

    def key(t: TopicMeta) -> tuple[int, int, int, int, str]:
        near = 0
        if role == "camera_info" and camera:
            cam_ns, info_ns = _namespace(camera), _namespace(t.topic)
            near = 0 if info_ns and cam_ns.startswith(info_ns) else 1
        return (types.index(t.msgtype), near, _hint_score(role, t.topic), -t.count, t.topic)

    best = sorted(cands, key=key)
    return RoleChoice(role, best[0].topic, best[0].msgtype, "auto", tuple(t.topic for t in best))


def choose_roles(topics: Mapping[str, TopicMeta], overrides: TopicRoles, *, label: str = "",
                 include: Sequence[str] = (), exclude: Sequence[str] = ()) -> dict[str, RoleChoice]:
    """Role -> :class:`RoleChoice` for a log with ``topics``; raises :class:`TopicRoleError` for a bad override.

    Auto-detection only considers topics passing the ``include``/``exclude`` globs; an override is always used.
    """
    from costmap_data.bags.config import topic_selected

    pool = {k: v for k, v in topics.items() if topic_selected(k, list(include), list(exclude))}
    out: dict[str, RoleChoice] = {}
    for role in ROLES:
        wanted = getattr(overrides, role)
        if wanted is None:
            camera = out["camera"].topic if "camera" in out else None
            out[role] = _auto(role, pool, camera)
            continue
        meta = topics.get(wanted)
        if meta is None:
            raise TopicRoleError(
                f"{role} topic {wanted!r} (given as an override) is not in this log",
                path=label or None, hint=f"its topics are: {', '.join(sorted(topics)) or 'none'}",
            )
        allowed = OVERRIDE_TYPES[role]
        if allowed and meta.msgtype not in allowed:
            raise TopicRoleError(
                f"{role} topic {wanted!r} has type {meta.msgtype}, which the {role} role cannot use",
                path=label or None, hint=f"expected {' or '.join(allowed)}",
            )
        out[role] = RoleChoice(role, wanted, meta.msgtype, "override", (wanted,))
    return out


def merge_overrides(base: TopicRoles, topic_map: Mapping[str, str], flags: Mapping[str, str | None]) -> TopicRoles:
    """Overrides from (lowest to highest) ``base``, a topic-map file's ``{role: topic}`` and command-line flags."""
    data = base.model_dump()
    data.update({k: v for k, v in topic_map.items() if v})
    data.update({k: v for k, v in flags.items() if v})
    return TopicRoles.model_validate(data)


def camera_folder_names(topics: Sequence[str]) -> dict[str, str]:
    """``cameras/<name>`` per topic: the first component of the topic (``/right_camera/...`` -> right_camera), or
    the whole topic made a file name where two cameras share a first component."""
    import re

    def first(t: str) -> str:
        return next((p for p in t.split("/") if p), "camera")

    def whole(t: str) -> str:
        return re.sub(r"[^A-Za-z0-9_.-]+", "_", t.strip("/")) or "camera"

    firsts = [first(t) for t in topics]
    return {t: f"cameras/{first(t) if firsts.count(first(t)) == 1 else whole(t)}" for t in topics}


def extra_cameras(topics: Mapping[str, TopicMeta], config: object, primary: str | None,
                  label: str = "") -> dict[str, str]:
    """Topic -> output folder (relative to the run) of every camera beyond the camera role's ``primary``.

    ``config.cameras`` lists topics, or ``["all"]`` for every other image topic; each must be an image topic of the
    log (:class:`TopicRoleError` otherwise)."""
    wanted = list(getattr(config, "cameras", []) or [])
    if not wanted:
        return {}
    types = ROLE_TYPES["camera"]
    if wanted == ["all"]:
        wanted = sorted(t for t, m in topics.items() if m.msgtype in types)
    chosen: list[str] = []
    for topic in wanted:
        meta = topics.get(topic)
        if meta is None or meta.msgtype not in types:
            why = "is not in this log" if meta is None else f"has type {meta.msgtype}, not an image"
            images = ", ".join(sorted(t for t, m in topics.items() if m.msgtype in types)) or "none"
            raise TopicRoleError(f"camera topic {topic!r} {why}", path=label or None,
                                 hint=f"image topics here: {images}")
        if topic != primary and topic not in chosen:
            chosen.append(topic)
    return camera_folder_names(chosen)
