"""Options shared by the commands that read logs (``info``, ``extract``): the type store and topic-role overrides."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

ROLE_HELP = "Topic for the {role} role (default: auto-detected from the message types)."

TYPESTORE_HELP = "Type store for logs without definitions (e.g. ros2_humble, ros1_noetic)."
Typestore = Annotated[str, typer.Option("--typestore", help=TYPESTORE_HELP)]
OptionalTypestore = Annotated[str | None, typer.Option("--typestore", help=TYPESTORE_HELP + " Default: the config's.")]
CameraTopic = Annotated[str | None, typer.Option("--camera-topic", help=ROLE_HELP.format(role="camera")
                                                 + " extract: several, comma-separated (e.g. /left/image,/right/image"
                                                 "): the first is the camera role, each gets its own frames set.")]
CameraInfoTopic = Annotated[str | None, typer.Option(
    "--camera-info-topic", help=ROLE_HELP.format(role="camera_info"))]
ImuTopic = Annotated[str | None, typer.Option("--imu-topic", help=ROLE_HELP.format(role="IMU"))]
GpsTopic = Annotated[str | None, typer.Option("--gps-topic", help=ROLE_HELP.format(role="GPS"))]
OdomTopic = Annotated[str | None, typer.Option("--odom-topic", help=ROLE_HELP.format(role="state estimate"))]
ChassisTopic = Annotated[str | None, typer.Option("--chassis-topic", help=ROLE_HELP.format(role="chassis"))]
TopicMap = Annotated[Path | None, typer.Option("--topic-map", help="YAML file {role: topic} of overrides.")]
IncludeTopics = Annotated[str | None, typer.Option(
    "--topics", help="Comma-separated topic globs: only these are auto-detected for a role, e.g. "
    "'/left_camera/*,/imu/*' (like rosbag filter). [dim]\\[default: every topic][/dim]")]
ExcludeTopics = Annotated[str | None, typer.Option(
    "--exclude-topics", help="Comma-separated topic globs never auto-detected for a role, e.g. '*/thumbnail*'.")]


def globs(text: str | None) -> list[str] | None:
    """``--topics a,b`` -> ``["a", "b"]``; None when not given (the config's value stays)."""
    return None if text is None else [g.strip() for g in text.split(",") if g.strip()]


def topic_roles(config_topics: Any, topic_map: Path | None, **flags: str | None) -> Any:
    """The resolved ``TopicRoles``: a config file's ``topics:`` < ``--topic-map FILE`` < the ``--<role>-topic`` flags.

    A ``topics:`` entry that is not a ``{role: topic}`` mapping, or names an unknown role, is a ``ConfigError``.
    """
    from costmap_data.bags.config import TopicRoles, read_topic_map
    from costmap_data.bags.detect import merge_overrides
    from costmap_data.config import build_config
    from costmap_data.errors import ConfigError

    if config_topics is None:
        config_topics = {}
    if not isinstance(config_topics, dict):
        raise ConfigError(f"'topics' must map roles to topic names, got {type(config_topics).__name__}",
                          hint="e.g. topics: {camera: /left_camera/image_color/compressed, imu: /imu/imu}")
    base = build_config(TopicRoles, None, **config_topics)
    return merge_overrides(base, read_topic_map(topic_map) if topic_map else {}, flags)
