"""The project's exception hierarchy.

Every failure a user can cause raises a subclass of :class:`CostmapDataError`. Each subclass carries the fields
its message is built from (the file, the place, what was found, what to do), so callers can inspect them and the
CLI can print one clear paragraph. Subpackages raise these (or their own subclasses of them); the CLI maps each
class to an exit code via :attr:`CostmapDataError.exit_code`.
"""

from __future__ import annotations

from pathlib import Path


class CostmapDataError(Exception):
    """Base class of every error the project raises on purpose."""

    exit_code: int = 1

    def __init__(self, message: str, *, path: Path | str | None = None, hint: str | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.hint = hint
        parts = []
        if self.path is not None:
            parts.append(f"{self.path}:")
        parts.append(message)
        if hint:
            parts.append(f"({hint})")
        self.message = " ".join(parts)
        super().__init__(self.message)


class ConfigError(CostmapDataError):
    """A configuration value or file is invalid (checked before any heavy work)."""

    exit_code = 2


class InputError(CostmapDataError):
    """An input file or folder is missing, unreadable or malformed."""

    exit_code = 3


class InputFileError(InputError):
    """A geometry, track, camera calibration or rig extrinsics file is missing, malformed or impossible.

    The neutral base of the lower layers' file errors (``geometry`` and ``track`` raise its subclasses, not a
    stage's error). Exit codes: 3 like every input error, except the camera and rig files, which keep the 5 they
    always had (``CameraFileError`` and ``RigError`` set ``exit_code = 5``).
    """


class ShardError(InputError):
    """A shard file is unreadable, truncated or fails validation."""


class SchemaError(ShardError):
    """A shard's schema name or major version is unknown to this version of the package."""

    def __init__(
        self, path: Path | str, *, found: str, expected: str, hint: str | None = None
    ) -> None:
        self.found = found
        self.expected = expected
        super().__init__(f"schema {found!r} is not supported; expected {expected}", path=path, hint=hint)


class BagError(InputError):
    """A log (ROS1 bag, rosbag2, MCAP) cannot be read or holds nothing usable."""


class SyncError(CostmapDataError):
    """Poses cannot be synchronised to the camera frames (e.g. survey and log from different places)."""

    exit_code = 4


class LabelError(CostmapDataError):
    """Targets cannot be built (bad camera file, extrinsics, survey without overlap)."""

    exit_code = 5


class TrainError(CostmapDataError):
    """Training cannot start or continue (no data, non-finite loss, bad checkpoint)."""

    exit_code = 6


class EvaluateError(CostmapDataError):
    """A run cannot be evaluated (missing checkpoint, data without the test split)."""

    exit_code = 7


class ControlError(CostmapDataError):
    """The controller or closed-loop driving cannot run (bad dynamics file, bad config)."""

    exit_code = 8


class StageFailed(CostmapDataError):
    """A stage finished but some of its items (bags, runs) failed; the others were written."""

    exit_code = 9

    def __init__(self, stage: str, failed: dict[str, str]) -> None:
        self.stage = stage
        self.failed = dict(failed)
        lines = "; ".join(f"{k}: {v}" for k, v in self.failed.items())
        super().__init__(f"{stage}: {len(self.failed)} item(s) failed, the rest were written: {lines}")
