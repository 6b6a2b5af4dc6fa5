"""The track: two surveyed boundary rings in the ``map`` frame, and what follows from them.

Conventions: both boundaries are stored counter-clockwise (reversed on construction if needed), implicitly
closed (the last point is not a copy of the first). The centreline is the curve equidistant from the two
boundaries (where channel0 is 0), ordered counter-clockwise, with arc length ``s = 0`` at the centreline point
nearest the inner boundary's first vertex. Lateral offsets are positive to the left of the direction of travel
(counter-clockwise: towards the infield / inner boundary), negative towards the outer boundary.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from costmap_data.geometry.geodesy import Datum
from costmap_data.track import polyline
from costmap_data.track.errors import BoundaryError

MAX_CLOSING_GAP_FRACTION = 0.15
"""A boundary whose implicit closing segment is longer than this fraction of its length is "unclosed".

Real surveys are often not closed exactly (AutoRally's Marietta boundaries leave 6.4 m of 63 m and 5.5 m of
79 m open); the gap is bridged by a straight segment."""

CLOSING_GAP_SEGMENTS = 20.0
"""... and longer than this many typical (median) segments: a coarse polygon's closing edge is not a gap."""

CENTERLINE_GRID_M = 0.1
"""Cell size of the distance grid whose zero level (equal distance to both boundaries) gives the centreline
(linear interpolation of the smooth distance difference: well below 1 mm off the exact equidistant line)."""

CENTERLINE_MAX_CELLS = 4_000_000
"""Larger tracks get a coarser centreline grid so it stays below this many cells."""

CENTERLINE_SPACING_M = 0.02
"""Spacing of the stored fine centreline (resampled from the contour)."""


@dataclass(frozen=True)
class WidthStats:
    """Track width (inner-to-outer distance through the centreline) statistics in metres."""

    min: float
    mean: float
    median: float
    max: float


@dataclass(frozen=True)
class TrackPosition:
    """Where points are relative to the centreline; arrays have the query's leading shape."""

    s: np.ndarray
    """Arc length along the centreline (m, ``[0, length)``) of the nearest centreline point."""
    offset: np.ndarray
    """Signed lateral distance (m): > 0 left of the counter-clockwise direction (towards the inner boundary)."""
    heading: np.ndarray
    """Direction of the centreline there (rad, from +x towards +y)."""
    point: np.ndarray
    """``(..., 2)`` nearest centreline point."""


@dataclass(eq=False)
class Track:
    """Track boundaries in the survey's ``map`` (ENU) frame, metres.

    ``inner`` ``(N, 2)`` and ``outer`` ``(M, 2)``: closed rings (last point != first point), stored
    counter-clockwise. ``datum`` is the WGS84 origin of the frame when known (GeoJSON surveys, the builtin
    track), ``None`` for boundaries given only in local metres. Construction validates: shapes, finite values,
    at least 3 distinct points, non-degenerate area; survey ends that overlap (the surveyor drove past the
    start, or began with a lead-in) are trimmed (:func:`polyline.trim_overlap`); then the closing gap, no
    self-intersection, the two boundaries do not cross and the inner one lies inside the outer one. Failures
    raise :class:`BoundaryError`.
    """

    inner: np.ndarray
    outer: np.ndarray
    name: str = "track"
    datum: Datum | None = None
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.inner = _validated(self.inner, "inner boundary")
        self.outer = _validated(self.outer, "outer boundary")
        if abs(polyline.signed_area(self.inner)) >= abs(polyline.signed_area(self.outer)):
            raise BoundaryError(
                f"inner boundary encloses {polyline.signed_area(self.inner):.1f} m^2, not less than the outer "
                f"boundary's {polyline.signed_area(self.outer):.1f} m^2",
                hint="are inner and outer swapped?",
            )
        cross = polyline.find_crossing(self.inner, self.outer)
        if cross is not None:
            raise BoundaryError(f"inner and outer boundaries cross near x={cross[0]:.2f}, y={cross[1]:.2f} m")
        if not bool(polyline.contains(self.outer, self.inner[:1])[0]):
            raise BoundaryError("inner boundary lies outside the outer boundary", hint="are inner and outer swapped?")

    def copy(self) -> Track:
        """An independent copy (arrays copied, already validated, derived geometry such as the centreline kept)."""
        new = object.__new__(Track)
        new.inner = self.inner.copy()
        new.outer = self.outer.copy()
        new.name = self.name
        new.datum = self.datum
        new._cache = dict(self._cache)
        return new

    # -- centreline -----------------------------------------------------------------------------------------
    def _fine_centerline(self) -> np.ndarray:
        if "centerline" not in self._cache:
            self._cache["centerline"] = _equidistant_line(self.inner, self.outer)
        return self._cache["centerline"]

    def centerline(self, spacing: float = 0.1) -> np.ndarray:
        """``(K, 2)`` centreline points every ~``spacing`` m, closed ring, counter-clockwise, from ``s = 0``."""
        if not spacing > 0:
            raise ValueError(f"spacing must be > 0, got {spacing}")
        return polyline.resample(self._fine_centerline(), spacing=spacing)

    @property
    def length(self) -> float:
        """Centreline lap length in metres."""
        return polyline.perimeter(self._fine_centerline())

    def _projector(self, which: str) -> polyline.RingProjector:
        key = f"proj_{which}"
        if key not in self._cache:
            ring = {"centerline": self._fine_centerline(), "inner": self.inner, "outer": self.outer}[which]
            self._cache[key] = polyline.RingProjector(ring)
        return self._cache[key]

    def widths(self, spacing: float = 0.1) -> np.ndarray:
        """``(K,)`` track width (m) at each point of ``centerline(spacing)``: distance to inner + to outer."""
        pts = self.centerline(spacing)
        return self._projector("inner").project(pts).distance + self._projector("outer").project(pts).distance

    def half_widths(self, s: Any) -> tuple[np.ndarray, np.ndarray]:
        """Distances (m) from the centreline point at arc length ``s`` to the inner and to the outer boundary."""
        pts = self.point_at(s)
        return self._projector("inner").project(pts).distance, self._projector("outer").project(pts).distance

    def width_stats(self) -> WidthStats:
        """Min / mean / median / max width along the centreline."""
        w = self.widths(0.1)
        return WidthStats(float(w.min()), float(w.mean()), float(np.median(w)), float(w.max()))

    def nearest(self, points: Any) -> TrackPosition:
        """Project ``points (..., 2)`` (m, ``map``) onto the centreline: arc length, signed offset, heading."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.shape[-1:] != (2,):
            raise ValueError(f"points must have shape (..., 2), got {pts.shape}")
        proj = self._projector("centerline").project(pts)
        rel = pts - proj.foot
        side = proj.tangent[..., 0] * rel[..., 1] - proj.tangent[..., 1] * rel[..., 0]
        offset = np.where(side >= 0, proj.distance, -proj.distance)
        heading = np.arctan2(proj.tangent[..., 1], proj.tangent[..., 0])
        return TrackPosition(s=proj.s, offset=offset, heading=heading, point=proj.foot)

    def signed_offset(self, points: Any) -> np.ndarray:
        """Signed lateral offset (m) of ``points (..., 2)`` from the centreline (> 0 towards the inner side)."""
        return self.nearest(points).offset

    def point_at(self, s: Any) -> np.ndarray:
        """Centreline points at arc lengths ``s`` (m, wrapped modulo the lap) -> ``s.shape + (2,)``."""
        return polyline.interpolate(self._fine_centerline(), s)

    def heading_at(self, s: Any) -> np.ndarray:
        """Centreline direction (rad) at arc lengths ``s`` (central difference over 0.5 m)."""
        s_arr = np.asarray(s, dtype=np.float64)
        d = self.point_at(s_arr + 0.25) - self.point_at(s_arr - 0.25)
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature(self, spacing: float = 0.1, smooth_m: float = 3.0) -> np.ndarray:
        """``(K,)`` signed curvature (1/m, > 0 turning left) at ``centerline(spacing)``.

        Computed spectrally on the closed curve, keeping only wavelengths longer than ``smooth_m`` (removes the
        millimetre ripple a surveyed or contoured line carries).
        """
        pts = self.centerline(spacing)
        return _spectral_curvature(pts, smooth_m)

    def min_radius(self, smooth_m: float = 3.0) -> float:
        """Tightest centreline turn radius in metres."""
        return float(1.0 / np.max(np.abs(self.curvature(0.05, smooth_m))))

    def contains(self, points: Any) -> np.ndarray:
        """bool ``(...)``: ``points (..., 2)`` lie on the track surface (inside outer, outside inner)."""
        from matplotlib.path import Path as MplPath

        pts = np.asarray(points, dtype=np.float64)
        flat = pts.reshape(-1, 2)
        out = MplPath(polyline.closed(self.outer)).contains_points(flat)
        inn = MplPath(polyline.closed(self.inner)).contains_points(flat)
        return np.asarray(out & ~inn).reshape(pts.shape[:-1])

    # -- extent ---------------------------------------------------------------------------------------------
    def bounds(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the outer boundary grown by ``margin`` metres."""
        lo = self.outer.min(axis=0) - margin
        hi = self.outer.max(axis=0) + margin
        return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])

    def transformed(self, map_T_track: np.ndarray, name: str | None = None) -> Track:
        """This track moved by a 2-D rigid transform (3x3 homogeneous ``map_T_track``)."""
        m = np.asarray(map_T_track, dtype=np.float64)
        if m.shape != (3, 3):
            raise ValueError(f"map_T_track must be 3x3, got {m.shape}")

        def apply(p: np.ndarray) -> np.ndarray:
            return p @ m[:2, :2].T + m[:2, 2]

        return Track(apply(self.inner), apply(self.outer), name=name or self.name, datum=self.datum)


def _validated(points: Any, what: str) -> np.ndarray:
    ring = polyline.as_ring(points, what)
    ring, _, _ = polyline.trim_overlap(ring)
    if polyline.signed_area(ring) < 0:
        ring = ring[::-1].copy()
    gap = polyline.closing_gap(ring)
    total = polyline.perimeter(ring)
    typical = float(np.median(polyline.segment_lengths(ring)))
    if gap > MAX_CLOSING_GAP_FRACTION * total and gap > CLOSING_GAP_SEGMENTS * typical:
        raise BoundaryError(
            f"{what} is not closed: its ends are {gap:.2f} m apart, {100 * gap / total:.0f}% of its "
            f"{total:.1f} m length (more than {100 * MAX_CLOSING_GAP_FRACTION:.0f}%)",
            hint="survey the full loop; a boundary must go all the way round",
        )
    hit = polyline.find_self_intersection(ring)
    if hit is not None:
        raise BoundaryError(f"{what} crosses itself near x={hit[0]:.2f}, y={hit[1]:.2f} m")
    return ring


def _equidistant_line(inner: np.ndarray, outer: np.ndarray) -> np.ndarray:
    """The zero level of ``d_inner - d_outer`` on a fine grid: a closed CCW ring starting near ``inner[0]``."""
    from contourpy import LineType, contour_generator

    from costmap_data.track.distance import exact_distance, seed_field

    lo = outer.min(axis=0)
    hi = outer.max(axis=0)
    h = max(CENTERLINE_GRID_M, float(np.sqrt((hi - lo).prod() / CENTERLINE_MAX_CELLS)))
    lo, hi = lo - 2 * h, hi + 2 * h
    shape = (int(np.ceil((hi[1] - lo[1]) / h)) + 1, int(np.ceil((hi[0] - lo[0]) / h)) + 1)
    field_in = seed_field(inner, lo[0], lo[1], h, shape)
    field_out = seed_field(outer, lo[0], lo[1], h, shape)
    # Exact distances only near the zero level; elsewhere the approximate ones (within ~1.5 h) keep the sign.
    near = np.abs(field_in.approx - field_out.approx) < 6.0 * h
    f = exact_distance(field_in, near) - exact_distance(field_out, near)
    xs = lo[0] + h * np.arange(shape[1])
    ys = lo[1] + h * np.arange(shape[0])
    lines = contour_generator(xs, ys, f, line_type=LineType.Separate).lines(0.0)
    if not lines:
        raise BoundaryError("no centreline found between the boundaries (is the track wider than its grid?)")
    line = np.asarray(max(lines, key=lambda ln: polyline.perimeter(np.asarray(ln))), dtype=np.float64)
    ring = polyline.as_ring(line, "centreline")
    if polyline.signed_area(ring) < 0:
        ring = ring[::-1]
    start = int(np.argmin(np.hypot(*(ring - inner[0]).T)))
    ring = np.roll(ring, -start, axis=0)
    return polyline.resample(ring, spacing=CENTERLINE_SPACING_M)


def _spectral_curvature(pts: np.ndarray, smooth_m: float) -> np.ndarray:
    """Curvature of a closed, uniformly resampled curve from its low-passed Fourier series."""
    n = len(pts)
    total = polyline.perimeter(pts)
    z = pts[:, 0] + 1j * pts[:, 1]
    spec = np.fft.fft(z)
    k = np.fft.fftfreq(n, d=1.0 / n)
    keep = np.abs(k) <= total / max(smooth_m, 1e-9)
    spec = np.where(keep, spec, 0)
    omega = 2j * np.pi * k / total
    d1 = np.fft.ifft(omega * spec)
    d2 = np.fft.ifft(omega * omega * spec)
    return np.asarray(np.imag(np.conj(d1) * d2) / np.maximum(np.abs(d1) ** 3, 1e-300))
