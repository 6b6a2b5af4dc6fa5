"""rasterize: channel0 semantics on an analytic annulus (0 centreline, 1 boundary, > 1 outside, capped)."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.track import COST_CAP, Track, TrackError, rasterize, rasterize_track, snap_bounds
from tests.track.track_fixtures import CENTER, R_INNER, R_OUTER, annulus_boundaries


@pytest.fixture(scope="module")
def raster() -> tuple[Track, object]:
    track = Track(*annulus_boundaries(), name="annulus")
    return track, rasterize(track, (-9.0, 11.0), (-12.0, 8.0), 10.0)


def test_layout_and_pixel_centres(raster: tuple) -> None:
    _, cm = raster
    assert cm.shape == (200, 200) and cm.channel0.dtype == np.float32
    xs, ys = cm.pixel_centers()
    # the cost at a pixel follows the radius of that pixel's centre: rows go along y, columns along x
    r = np.hypot(xs[None, :] - CENTER[0], ys[:, None] - CENTER[1])
    mid = 0.5 * (R_INNER + R_OUTER)
    on = (r > R_INNER + 0.05) & (r < R_OUTER - 0.05)
    expected = np.abs(r - mid) / (0.5 * (R_OUTER - R_INNER))
    assert np.abs(cm.channel0[on] - expected[on]).max() < 5e-3


def test_centerline_boundary_outside_semantics(raster: tuple) -> None:
    track, cm = raster
    c = track.centerline(0.2)
    # the profile has a kink on the centreline: bilinear sampling reads up to slope * h / 2 = 0.033 there
    assert np.abs(cm.sample(c[:, 0], c[:, 1])).max() < 0.035
    for ring in (track.inner, track.outer):
        v = cm.sample(ring[::10, 0], ring[::10, 1])
        assert np.abs(v - 1.0).max() < 0.03
    ang = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    for out_r, lo, hi in ((R_OUTER + 0.5, 1.45, 1.55), (R_INNER - 0.5, 1.45, 1.55), (R_OUTER + 1.0, 1.95, 2.05)):
        v = cm.sample(CENTER[0] + out_r * np.cos(ang), CENTER[1] + out_r * np.sin(ang))
        assert lo < v.min() and v.max() < hi
    # monotonic away from the track, capped at COST_CAP
    far = cm.sample(CENTER[0] + np.linspace(R_OUTER, R_OUTER + 2.9, 30), np.full(30, CENTER[1]))
    assert np.all(np.diff(far) >= -1e-6) and far.max() == pytest.approx(COST_CAP)
    assert cm.channel0.min() >= 0.0 and cm.channel0.max() <= COST_CAP
    assert cm.sample(-50.0, 0.0) == cm.outside_value >= 1.0


def test_raster_smaller_than_track_is_exact_at_edges(raster: tuple) -> None:
    track, full = raster
    part = rasterize(track, (0.0, 5.0), (-4.0, 1.0), 10.0)
    xs, ys = part.pixel_centers()
    ref = full.sample(xs[None, :], ys[:, None])
    assert np.abs(part.channel0 - ref).max() < 1e-4


def test_bounds_must_be_whole_pixels_and_snap() -> None:
    track = Track(*annulus_boundaries())
    with pytest.raises(TrackError, match="whole number of pixels"):
        rasterize(track, (0.0, 1.03), (0.0, 1.0), 10.0)
    with pytest.raises(TrackError, match="pixels_per_meter"):
        rasterize(track, (0.0, 1.0), (0.0, 1.0), 0.0)
    assert snap_bounds((-1.01, 2.001, 0.0, 0.5), 10.0) == ((-1.1, 2.1), (0.0, 0.5))
    cm = rasterize_track(track, pixels_per_meter=5.0, margin=2.0)
    assert cm.x_bounds == pytest.approx((CENTER[0] - R_OUTER - 2.0, CENTER[0] + R_OUTER + 2.0), abs=0.2)
    assert cm.shape == (round((cm.y_bounds[1] - cm.y_bounds[0]) * 5), round((cm.x_bounds[1] - cm.x_bounds[0]) * 5))


def test_shifting_track_and_bounds_by_whole_pixels_shifts_the_raster(raster: tuple) -> None:
    track, cm = raster
    shift = np.array([0.3, -0.7])  # 3 and -7 pixels at 10 px/m
    moved = Track(track.inner + shift, track.outer + shift)
    cm2 = rasterize(moved, (-9.0 + 0.3, 11.0 + 0.3), (-12.0 - 0.7, 8.0 - 0.7), 10.0)
    assert np.abs(cm2.channel0 - cm.channel0).max() < 1e-4
    # and shifting only the bounds by whole pixels moves the content by as many rows / columns
    cm3 = rasterize(track, (-8.0, 12.0), (-12.0, 8.0), 10.0)
    assert np.abs(cm3.channel0[:, :-10] - cm.channel0[:, 10:]).max() < 1e-4
