"""Errors of the geometry package."""

from __future__ import annotations

from costmap_data.errors import CostmapDataError, InputFileError


class GeometryError(CostmapDataError):
    """An array given to a geometry function has the wrong shape or holds impossible values."""


class CameraFileError(InputFileError):
    """A camera calibration (ROS camera_info YAML) is missing a field, has wrong sizes or impossible values."""

    exit_code = 5  # as before the neutral base: these were label errors


class RigError(InputFileError):
    """Extrinsics are malformed or physically impossible (camera under the ground, looking away from it)."""

    exit_code = 5  # as before the neutral base: these were label errors
