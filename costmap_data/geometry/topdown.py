"""The vehicle-centric, heading-aligned top-down grid of the targets (docs/ARCHITECTURE.md).

Pixel (row r, col c) centre is at base_link ``x = (height - 1 - r) * resolution`` (forward) and
``y = ((width - 1) / 2 - c) * resolution`` (left): the bottom row is x = 0 (the vehicle), the top row is
``(height - 1) * resolution`` ahead, and the columns span ``±(width - 1) / 2 * resolution``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from costmap_data.geometry.errors import GeometryError
from costmap_data.types import F64


@dataclass(frozen=True)
class TopdownGrid:
    """Grid size in pixels (``width`` columns x ``height`` rows) and ``resolution`` in metres per pixel."""

    width: int = 160
    height: int = 128
    resolution: float = 0.1

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or not self.resolution > 0:
            raise GeometryError(
                f"top-down grid needs positive size and resolution, got {self.width}x{self.height} "
                f"at {self.resolution} m/px"
            )

    def base_points(self) -> F64:
        """base_link ground points ``(H, W, 2)`` (x forward, y left; m) of every pixel centre."""
        r, c = np.meshgrid(np.arange(self.height, dtype=np.float64), np.arange(self.width, dtype=np.float64),
                           indexing="ij")
        return np.stack([(self.height - 1 - r) * self.resolution, ((self.width - 1) / 2 - c) * self.resolution],
                        axis=-1)

    def to_pixel(self, x_fwd: ArrayLike, y_left: ArrayLike) -> tuple[F64, F64]:
        """Fractional ``(row, col)`` of base_link points (m); inverse of :meth:`base_points`."""
        x = np.asarray(x_fwd, dtype=np.float64)
        y = np.asarray(y_left, dtype=np.float64)
        return self.height - 1 - x / self.resolution, (self.width - 1) / 2 - y / self.resolution

    def base_A_pixel(self) -> F64:
        """Affine (2, 3) mapping pixel ``(col, row, 1)`` to base_link ``(x, y)`` (m)."""
        s = self.resolution
        return np.array([[0.0, -s, (self.height - 1) * s], [-s, 0.0, (self.width - 1) / 2 * s]])

    def map_A_pixel(self, map_T_base: ArrayLike) -> F64:
        """Affine (2, 3) mapping pixel ``(col, row, 1)`` to map ground ``(X, Y)`` for the pose ``map_T_base``.

        Only the pose's yaw and position matter when the ground is flat (the grid lies on z = 0 of base_link);
        the full rotation is used, so roll and pitch tilt the grid exactly as they tilt base_link.
        """
        T = np.asarray(map_T_base, dtype=np.float64)
        if T.shape != (4, 4):
            raise GeometryError(f"map_T_base must be 4x4, got shape {T.shape}")
        A = np.vstack([self.base_A_pixel(), [0.0, 0.0, 1.0]])  # (x, y, 1) of (col, row, 1)
        M = np.hstack([T[:2, :2], T[:2, 3:4]])  # map (X, Y) of base (x, y, 1) with z = 0
        return M @ A

    def map_points(self, map_T_base: ArrayLike) -> F64:
        """Map ground points ``(H, W, 2)`` of every pixel centre for the pose ``map_T_base`` (4, 4)."""
        T = np.asarray(map_T_base, dtype=np.float64)
        if T.shape != (4, 4):
            raise GeometryError(f"map_T_base must be 4x4, got shape {T.shape}")
        return self.base_points() @ T[:2, :2].T + T[:2, 3]
