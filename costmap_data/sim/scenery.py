"""Scenery pieces shared by the world generator (:mod:`render_world`) and its variations (:mod:`variety`):
band-limited noise, tyre marks and landmarks."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from costmap_data.types import F32, F64


def periodic_noise(rng: np.random.Generator, size: int, beta: float, channels: int = 1) -> F32:
    """Periodic ``(size, size, channels)`` noise with a 1/f^beta spectrum, zero mean, unit std per channel."""
    white = rng.standard_normal((channels, size, size))
    f = np.fft.fftfreq(size)
    fr = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    fr[0, 0] = 1.0
    amp = fr ** (-beta / 2.0)
    amp[0, 0] = 0.0
    out = np.real(np.fft.ifft2(np.fft.fft2(white) * amp))
    out -= out.mean(axis=(1, 2), keepdims=True)
    out /= out.std(axis=(1, 2), keepdims=True) + 1e-12
    return np.ascontiguousarray(np.moveaxis(out, 0, -1).astype(np.float32))


@dataclass
class TyreMark:
    """A dark streak on the dirt: a closed polyline ``points`` (K, 2) in map, ``width`` m, ``strength`` 0..1."""

    points: F64
    width: float
    strength: float


@dataclass
class Landmark:
    """A distant structure standing on the ground at ``(x, y)`` in map.

    ``kind`` "building": a box ``width`` x ``depth`` x ``height`` m rotated by ``yaw``, wall and roof colours.
    ``kind`` "tree": a trunk of ``trunk_height`` and a crown of radius ``width`` / 2 centred at ``height`` -
    ``width`` / 2; ``shape`` holds the crown outline's radius multipliers (irregular silhouette).
    """

    kind: str
    x: float
    y: float
    width: float
    depth: float
    height: float
    yaw: float
    color: tuple[float, float, float]
    roof_color: tuple[float, float, float]
    trunk_height: float = 0.0
    shape: F64 = field(default_factory=lambda: np.ones(16))
    windows: bool = False
    """Buildings: rows of windows on the walls (1.2 x 1.4 m, every 3 m, one row per 3.2 m storey)."""
