"""The built-in default track: a Marietta-like oval generated analytically (nothing copied from a survey).

Shape: a closed curve defined by its curvature along the arc length -- two gently bending sides (radius 25 m)
joined by two tight corners, each entered and left through raised-cosine curvature ramps up to a short
constant-radius apex (no jump in curvature, as on a real dirt oval). The profile repeats every half lap and each
half turns by exactly pi, so the curve closes by symmetry. The width varies smoothly around the lap, like a
surveyed track's. The long axis runs north-west to south-east, as on AutoRally's Marietta track, with about the
same 2:1 aspect (28.7 m x 14.5 m centreline extent here, 24.4 m x 12.4 m on Marietta's 63 m centreline); the
origin is the oval's centre.

Defaults: centreline lap 70 m, tightest radius 4.5 m (with tyre friction mu = 0.7 the corner speed limit is
sqrt(mu g R) = 5.6 m/s), width 2.5 m +- 0.3 m.
"""

from __future__ import annotations

import functools

import numpy as np

from costmap_data.geometry.geodesy import MARIETTA_DATUM
from costmap_data.track.track import Track

BUILTIN_NAME = "builtin-marietta-like"
LAP_M = 70.0
"""Centreline length of one lap (m)."""
CORNER_RADIUS_M = 4.5
"""Radius of the constant-curvature part of each corner (the tightest radius on the track)."""
TRANSITION_M = 7.0
"""Length of each curvature ramp into and out of a corner (m)."""
SIDE_RADIUS_M = 25.0
"""The long sides are not straight but bend gently at this radius (m), like Marietta's."""
WIDTH_M = 2.5
"""Mean track width (m)."""
WIDTH_WAVES = ((0.22, 2, 0.7), (0.08, 5, 1.9))
"""Width variation: (amplitude m, waves per lap, phase rad) terms added to :data:`WIDTH_M`."""
HEADING_RAD = 3.0 * np.pi / 4.0
"""Direction of travel at s = 0, the middle of the first side (along the long axis), from +x (east) towards +y."""
SAMPLE_SPACING_M = 0.05
"""Spacing of the boundary points."""


def _curvature_profile(
    s: np.ndarray, lap: float, radius: float, transition: float, side_radius: float
) -> np.ndarray:
    """Curvature (1/m) at arc length ``s`` of a half-turn-symmetric oval starting mid-side.

    Sides bend gently at ``1 / side_radius``; each corner rises from there to ``1 / radius`` through a
    raised-cosine ramp of length ``transition``, holds it, and ramps back down. The corner plateau is what makes
    each half turn by exactly pi.
    """
    k_max = 1.0 / radius
    k_side = 1.0 / side_radius
    plateau = (np.pi - k_side * 0.5 * lap) / (k_max - k_side) - transition
    side = 0.5 * lap - plateau - 2.0 * transition
    if plateau <= 0 or side <= 0:
        raise ValueError(
            f"lap {lap} m, radius {radius} m, transition {transition} m, side radius {side_radius} m "
            "do not make an oval"
        )
    u = np.mod(s, 0.5 * lap) - 0.5 * side  # 0 at the corner's entry
    w = np.zeros_like(u)
    ramp_in = (u >= 0) & (u < transition)
    w[ramp_in] = 0.5 * (1.0 - np.cos(np.pi * u[ramp_in] / transition))
    w[(u >= transition) & (u < transition + plateau)] = 1.0
    ramp_out = (u >= transition + plateau) & (u < plateau + 2.0 * transition)
    w[ramp_out] = 0.5 * (1.0 + np.cos(np.pi * (u[ramp_out] - transition - plateau) / transition))
    return k_side + (k_max - k_side) * w


def oval_centerline(
    lap: float = LAP_M,
    radius: float = CORNER_RADIUS_M,
    transition: float = TRANSITION_M,
    side_radius: float = SIDE_RADIUS_M,
    spacing: float = SAMPLE_SPACING_M,
    heading: float = HEADING_RAD,
) -> tuple[np.ndarray, np.ndarray]:
    """``(points (K, 2), theta (K,))``: the analytic centreline, counter-clockwise, from the middle of a side,
    centred on the origin, and its heading (rad)."""
    fine = 10
    n = int(round(lap / spacing)) * fine
    ds = lap / n
    s = np.arange(n + 1) * ds
    kappa = _curvature_profile(s, lap, radius, transition, side_radius)
    theta = heading + np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds)])
    dx = 0.5 * (np.cos(theta[1:]) + np.cos(theta[:-1])) * ds
    dy = 0.5 * (np.sin(theta[1:]) + np.sin(theta[:-1])) * ds
    xy = np.column_stack([np.concatenate([[0.0], np.cumsum(dx)]), np.concatenate([[0.0], np.cumsum(dy)])])
    xy -= np.outer(s / lap, xy[-1] - xy[0])  # remove the (tiny) numerical closure error
    xy = xy[:-1:fine]
    theta = theta[:-1:fine]
    xy -= 0.5 * (xy.max(axis=0) + xy.min(axis=0))
    return xy, theta


def width_profile(s: np.ndarray, lap: float = LAP_M, width: float = WIDTH_M) -> np.ndarray:
    """Track width (m) at centreline arc length ``s``."""
    w = np.full_like(np.asarray(s, dtype=np.float64), width)
    for amp, waves, phase in WIDTH_WAVES:
        w += amp * np.sin(2.0 * np.pi * waves * np.asarray(s) / lap + phase)
    return w


def builtin_track() -> Track:
    """The default track: Marietta-like oval (70 m lap, 2.2-2.8 m wide, tightest radius 4.5 m), datum Marietta.

    Each call returns an independent copy of one cached, validated track.
    """
    return _builtin_prototype().copy()


@functools.lru_cache(maxsize=1)
def _builtin_prototype() -> Track:
    center, theta = oval_centerline()
    s = np.arange(len(center)) * (LAP_M / len(center))
    half = 0.5 * width_profile(s)
    left = np.column_stack([-np.sin(theta), np.cos(theta)])
    inner = center + left * half[:, None]
    outer = center - left * half[:, None]
    return Track(inner, outer, name=BUILTIN_NAME, datum=MARIETTA_DATUM)
