"""Small analytic tracks for the track tests (not a test module)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"
MARIETTA = REAL / "autorally" / "marietta"
GAZEBO = REAL / "autorally" / "gazebo"

R_INNER = 5.0
R_OUTER = 8.0
CENTER = np.array([1.0, -2.0])


def circle(radius: float, n: int = 600, center: np.ndarray = CENTER, start: float = 0.0) -> np.ndarray:
    """``(n, 2)`` counter-clockwise circle, not explicitly closed."""
    t = start + np.arange(n) * (2 * np.pi / n)
    return np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)])


def annulus_boundaries() -> tuple[np.ndarray, np.ndarray]:
    """Inner r = 5 m and outer r = 8 m circles around CENTER: centreline r = 6.5 m, width 3 m."""
    return circle(R_INNER), circle(R_OUTER, 900)
