"""Options shared by the commands that read logs (``info``, ``extract``): the type store and topic-role overrides."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

ROLE_HELP = "Topic for the {role} role (default: auto-detected from the message types)."

TYPESTORE_HELP = "Type store for logs without definitions (e.g. ros2_humble, ros1_noetic)."
Typestore = Annotated[str, typer.Option("--typestore", help=TYPESTORE_HELP)]
OptionalTypestore = Annotated[str | None, typer.Option("--typestore", help=TYPESTORE_HELP + " Default: the config's.")]
CameraTopic = Annotated[str | None, typer.Option("--camera-topic", help=ROLE_HELP.format(role="camera"))]
CameraInfoTopic = Annotated[str | None, typer.Option(
    "--camera-info-topic", help=ROLE_HELP.format(role="camera_info"))]
ImuTopic = Annotated[str | None, typer.Option("--imu-topic", help=ROLE_HELP.format(role="IMU"))]
GpsTopic = Annotated[str | None, typer.Option("--gps-topic", help=ROLE_HELP.format(role="GPS"))]
OdomTopic = Annotated[str | None, typer.Option("--odom-topic", help=ROLE_HELP.format(role="state estimate"))]
ChassisTopic = Annotated[str | None, typer.Option("--chassis-topic", help=ROLE_HELP.format(role="chassis"))]
TopicMap = Annotated[Path | None, typer.Option("--topic-map", help="YAML file {role: topic} of overrides.")]
