"""Track boundaries -> AutoRally channel0 cost raster.

Cost profile (chosen against AutoRally's own Marietta map, see ``tests/track``): with ``d_in`` and ``d_out`` the
exact distances (m) from a pixel centre to the inner and the outer boundary,

- on the track surface (inside the outer ring, outside the inner one):
  ``cost = |d_in - d_out| / (d_in + d_out)`` -- 0 on the equidistant centreline, 1.0 on either boundary, linear
  in the distance from the centreline relative to the local half-width;
- off the track: ``cost = 1 + d_boundary / outside_ramp_m`` (distance to the nearest boundary), so it grows
  with the distance off the track;
- everything is clipped at ``cap`` (AutoRally's maps clip at 2.5).

Against ``marietta/track_data.txt`` (rasterised from ``marietta/track_boundaries.npz`` at that file's bounds and
20 px/m) this profile agrees on the on-track set (cost < 1) for 99.5 % of the pixels (IoU of the two surfaces
96.4 %), with a mean absolute difference of 0.059 where both are on the track. A 1 m outside ramp fitted
AutoRally's off-track values best of 0.6 / 0.8 / 1.0 / 1.2 m (mean |difference| off the track 0.055).
"""

from __future__ import annotations

import math

import numpy as np

from costmap_data.track.costmap import COST_CAP, CostMap
from costmap_data.track.distance import exact_distance, grid_inside, seed_field
from costmap_data.track.errors import TrackError
from costmap_data.track.track import Track

OUTSIDE_RAMP_M = 1.0
"""Off the track the cost rises by 1 per this many metres from the boundary (2.5 is reached 1.5 m out)."""

PAD_M = 10.0
"""The distance grid extends this far beyond the raster (where the boundaries do) so edge pixels are exact."""


def snap_bounds(
    bounds: tuple[float, float, float, float], pixels_per_meter: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Grow ``(xmin, xmax, ymin, ymax)`` outwards to whole pixels on the ``1 / ppm`` lattice."""
    ppm = float(pixels_per_meter)
    xmin, xmax, ymin, ymax = bounds
    x0, x1 = math.floor(xmin * ppm + 1e-9) / ppm, math.ceil(xmax * ppm - 1e-9) / ppm
    y0, y1 = math.floor(ymin * ppm + 1e-9) / ppm, math.ceil(ymax * ppm - 1e-9) / ppm
    return (x0, x1), (y0, y1)


def rasterize(
    track: Track,
    x_bounds: tuple[float, float],
    y_bounds: tuple[float, float],
    pixels_per_meter: float,
    *,
    outside_ramp_m: float = OUTSIDE_RAMP_M,
    cap: float = COST_CAP,
) -> CostMap:
    """The channel0 cost map of ``track`` over ``x_bounds`` x ``y_bounds`` (m, ``map``) at ``pixels_per_meter``.

    The raster has ``round((xmax - xmin) * ppm)`` columns and ``round((ymax - ymin) * ppm)`` rows (bounds must
    be whole pixels apart, see :func:`snap_bounds`); pixel centres are at ``xmin + (c + 0.5) / ppm``.
    """
    ppm = float(pixels_per_meter)
    if not (math.isfinite(ppm) and ppm > 0):
        raise TrackError(f"pixels_per_meter must be > 0, got {pixels_per_meter}")
    if not outside_ramp_m > 0 or not cap >= 1.0:
        raise TrackError(f"outside_ramp_m must be > 0 and cap >= 1; got {outside_ramp_m}, {cap}")
    (x_lo, x_hi), (y_lo, y_hi) = (float(x_bounds[0]), float(x_bounds[1])), (float(y_bounds[0]), float(y_bounds[1]))
    width_f, height_f = (x_hi - x_lo) * ppm, (y_hi - y_lo) * ppm
    width, height = round(width_f), round(height_f)
    if width <= 0 or height <= 0 or abs(width - width_f) > 1e-6 * max(1.0, width_f) or abs(
        height - height_f
    ) > 1e-6 * max(1.0, height_f):
        raise TrackError(
            f"bounds x {x_bounds}, y {y_bounds} at {ppm} px/m are not a positive whole number of pixels",
            hint="use snap_bounds() to grow them to the pixel lattice",
        )
    if height * width > 100_000_000:
        raise TrackError(f"a {height} x {width} raster is too large; lower pixels_per_meter or the bounds")
    h = 1.0 / ppm

    # Working grid: the raster, padded (on the pixel lattice) towards wherever the boundaries extend.
    lo = np.minimum(track.outer.min(axis=0), [x_lo, y_lo])
    hi = np.maximum(track.outer.max(axis=0), [x_hi, y_hi])
    pad_lo = np.ceil(np.minimum([x_lo, y_lo] - lo, PAD_M) * ppm).astype(int)
    pad_hi = np.ceil(np.minimum(hi - [x_hi, y_hi], PAD_M) * ppm).astype(int)
    shape = (height + pad_lo[1] + pad_hi[1], width + pad_lo[0] + pad_hi[0])
    gx0 = x_lo + (0.5 - pad_lo[0]) * h
    gy0 = y_lo + (0.5 - pad_lo[1]) * h

    field_in = seed_field(track.inner, gx0, gy0, h, shape)
    field_out = seed_field(track.outer, gx0, gy0, h, shape)
    crop = np.s_[pad_lo[1] : pad_lo[1] + height, pad_lo[0] : pad_lo[0] + width]
    in_outer = grid_inside(track.outer, gx0, gy0, h, shape, field_out.approx)[crop]
    in_inner = grid_inside(track.inner, gx0, gy0, h, shape, field_in.approx)[crop]
    on_surface = in_outer & ~in_inner
    # Exact distances where the cost is not simply the cap: the surface and a band around it.
    band = (cap - 1.0) * outside_ramp_m + 3.0 * h
    need = np.zeros(shape, dtype=bool)
    need[crop] = on_surface | (np.minimum(field_in.approx, field_out.approx)[crop] < band)
    d_in = exact_distance(field_in, need)[crop]
    d_out = exact_distance(field_out, need)[crop]

    total = np.maximum(d_in + d_out, 1e-12)
    on_cost = np.abs(d_in - d_out) / total
    off_cost = 1.0 + np.minimum(d_in, d_out) / outside_ramp_m
    cost = np.where(on_surface, on_cost, off_cost)
    cost = np.minimum(cost, cap).astype(np.float32)
    return CostMap((x_lo, x_hi), (y_lo, y_hi), ppm, cost, outside_value=max(float(cap), 1.0))


def rasterize_track(
    track: Track, pixels_per_meter: float = 20.0, margin: float = 5.0, **kwargs: float
) -> CostMap:
    """:func:`rasterize` over the track's bounds grown by ``margin`` m and snapped to whole pixels."""
    xb, yb = snap_bounds(track.bounds(margin), pixels_per_meter)
    return rasterize(track, xb, yb, pixels_per_meter, **kwargs)
