"""The direction of travel around a closed track (the package's one ``Direction``)."""

from __future__ import annotations

from enum import Enum


class Direction(str, Enum):
    """Counter-clockwise (``ccw``, the centreline's own order) or clockwise (``cw``) seen from above."""

    ccw = "ccw"
    cw = "cw"

    @property
    def sign(self) -> float:
        """+1 along the counter-clockwise centreline, -1 against it."""
        return 1.0 if self is Direction.ccw else -1.0
