"""Track construction, validation errors, centreline, projection and widths on analytic shapes."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.errors import InputError
from costmap_data.track import BoundaryError, Track
from costmap_data.track import polyline as pl
from tests.track.track_fixtures import CENTER, R_INNER, R_OUTER, annulus_boundaries, circle

STAR = CENTER + 10.0 * np.column_stack([np.cos(np.arange(5) * 4 * np.pi / 5), np.sin(np.arange(5) * 4 * np.pi / 5)])


@pytest.fixture(scope="module")
def annulus() -> Track:
    inner, outer = annulus_boundaries()
    return Track(inner, outer, name="annulus")


def test_centerline_of_annulus_is_the_mid_circle(annulus: Track) -> None:
    mid = 0.5 * (R_INNER + R_OUTER)
    c = annulus.centerline(0.1)
    r = np.hypot(*(c - CENTER).T)
    assert np.abs(r - mid).max() < 2e-3
    # polygons of 600/900 vertices are slightly shorter than the circles; the mid-line is ~2 pi 6.5
    assert annulus.length == pytest.approx(2 * np.pi * mid, rel=1e-3)
    spacing = np.hypot(*np.diff(c, axis=0).T)
    assert spacing.max() <= 0.1 + 1e-9 and spacing.min() > 0.09
    assert pl.signed_area(c) > 0  # counter-clockwise
    # s = 0 is the centreline point nearest the inner boundary's first vertex (angle 0)
    assert np.hypot(*(c[0] - (CENTER + [mid, 0.0]))) < 0.05


def test_widths_curvature_and_radius(annulus: Track) -> None:
    w = annulus.width_stats()
    assert w.min == pytest.approx(3.0, abs=5e-3) and w.max == pytest.approx(3.0, abs=5e-3)
    assert annulus.min_radius() == pytest.approx(6.5, rel=5e-3)
    k = annulus.curvature(0.1)
    assert np.all(k > 0) and np.allclose(k, 1 / 6.5, rtol=1e-2)


def test_nearest_signed_offset_and_heading(annulus: Track) -> None:
    mid = 0.5 * (R_INNER + R_OUTER)
    ang = np.array([0.0, np.pi / 2, np.pi, 4.0])
    radii = np.array([mid - 1.0, mid + 0.5, mid, mid + 3.0])
    pts = CENTER + np.column_stack([radii * np.cos(ang), radii * np.sin(ang)])
    pos = annulus.nearest(pts)
    # left of counter-clockwise travel is towards the inner boundary: smaller radius -> positive offset
    assert np.allclose(pos.offset, mid - radii, atol=3e-3)
    ds = np.mod(pos.s - ang * mid + 0.5 * annulus.length, annulus.length) - 0.5 * annulus.length
    assert np.abs(ds).max() < 0.02 and np.all((pos.s >= 0) & (pos.s < annulus.length))
    assert np.allclose(np.cos(pos.heading), np.cos(ang + np.pi / 2), atol=1e-2)
    assert np.allclose(annulus.signed_offset(pts[None]), pos.offset[None])
    assert np.allclose(annulus.point_at(pos.s), pos.point, atol=1e-6)
    assert annulus.contains(pts).tolist() == [True, True, True, False]


def test_bounds_and_orientation_normalised() -> None:
    inner, outer = annulus_boundaries()
    t = Track(inner[::-1], np.vstack([outer, outer[:1]]))  # clockwise inner, explicitly closed outer
    assert pl.signed_area(t.inner) > 0 and len(t.outer) == len(outer)
    xmin, xmax, ymin, ymax = t.bounds(margin=1.0)
    assert xmin == pytest.approx(CENTER[0] - R_OUTER - 1.0) and ymax == pytest.approx(CENTER[1] + R_OUTER + 1.0)
    moved = t.transformed(np.array([[0.0, -1.0, 10.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    assert moved.length == pytest.approx(t.length, rel=1e-4)


def test_overlapping_survey_ends_are_trimmed() -> None:
    inner, _ = annulus_boundaries()
    # the outer survey starts with a lead-in from the middle of the track and drives 10 % past its start,
    # 2 cm off its first pass (as AutoRally's Marietta survey does)
    lead = np.linspace(CENTER + [6.5, -1.0], CENTER + [R_OUTER, 0.0], 20)[:-1]
    lap = circle(R_OUTER, 900)
    overshoot = circle(R_OUTER + 0.02, 900)[:90]
    raw = np.vstack([lead, lap, overshoot])
    ring, head, tail = pl.trim_overlap(raw)
    assert head >= 19 and head + tail >= 19 + 85  # lead-in gone, the overshoot (or the lap's copy of it) gone
    assert pl.closing_gap(ring) < 0.05
    t = Track(inner, raw)
    assert pl.perimeter(t.outer) == pytest.approx(2 * np.pi * R_OUTER, rel=5e-3)
    assert pl.find_self_intersection(t.outer) is None
    # a ring without overlap is left alone
    assert pl.trim_overlap(lap)[1:] == (0, 0)


@pytest.mark.parametrize(
    ("inner", "outer", "message"),
    [
        (np.zeros((5, 3)), circle(8.0), "inner boundary must be an \\(N, 2\\) array"),
        (circle(5.0)[:2], circle(8.0), "inner boundary has 2 distinct points"),
        (np.column_stack([np.arange(5.0), np.arange(5.0)]), circle(8.0), "degenerate"),
        (np.vstack([circle(5.0), [[np.nan, 0.0]]]), circle(8.0), "non-finite value at point 600"),
        (circle(5.0), STAR, "outer boundary crosses itself"),
        (circle(8.0), circle(5.0), "are inner and outer swapped"),
        (circle(5.0, center=np.array([8.0, -2.0])), circle(8.0), "inner and outer boundaries cross"),
        (circle(2.0, center=np.array([30.0, 0.0])), circle(8.0), "inner boundary lies outside"),
        (circle(5.0), circle(8.0, 900)[:600], "outer boundary is not closed"),
    ],
)
def test_bad_boundaries_raise_clear_errors(inner: np.ndarray, outer: np.ndarray, message: str) -> None:
    with pytest.raises(BoundaryError, match=message) as info:
        Track(inner, outer)
    assert isinstance(info.value, InputError)


def test_polyline_helpers() -> None:
    sq = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    assert pl.signed_area(sq) == pytest.approx(2.0) and pl.perimeter(sq) == pytest.approx(6.0)
    assert np.allclose(pl.interpolate(sq, [0.5, 2.5, 6.5]), [[0.5, 0], [2, 0.5], [0.5, 0]])
    r = pl.resample(sq, spacing=0.5)
    assert len(r) == 12 and np.allclose(r[3], [1.5, 0.0])
    assert pl.contains(sq, [[1.0, 0.5], [3.0, 0.5]]).tolist() == [True, False]
    proj = pl.RingProjector(sq).project(np.array([[1.0, -1.0], [2.5, 0.5]]))
    assert np.allclose(proj.foot, [[1.0, 0.0], [2.0, 0.5]]) and np.allclose(proj.distance, [1.0, 0.5])
    assert np.allclose(proj.s, [1.0, 2.5])
