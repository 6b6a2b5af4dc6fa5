"""The builtin Marietta-like track: lap length, width, tightest radius, datum, its cost map."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.geometry.geodesy import MARIETTA_DATUM
from costmap_data.track import Track, builtin_track, rasterize_track
from costmap_data.track.builtin import LAP_M, oval_centerline


@pytest.fixture(scope="module")
def track() -> Track:
    return builtin_track()


def test_lap_width_radius_and_datum(track: Track) -> None:
    assert track.length == pytest.approx(70.0, abs=0.5)
    w = track.width_stats()
    assert 2.1 < w.min < w.median < w.max < 2.9 and w.mean == pytest.approx(2.5, abs=0.05)
    r_min = track.min_radius()
    assert 4.0 <= r_min <= 5.0
    # corner speed limit sqrt(mu g R) with mu = 0.7: just above 5.5 m/s
    assert 5.3 < np.sqrt(0.7 * 9.81 * r_min) < 5.8
    assert track.datum == MARIETTA_DATUM and track.name.startswith("builtin")
    # roughly elliptical: long axis about twice the short one, centred on the origin
    xmin, xmax, ymin, ymax = track.bounds()
    assert abs(xmin + xmax) < 0.5 and abs(ymin + ymax) < 0.5
    c = track.centerline(0.5)
    c = c - c.mean(axis=0)
    axes = np.linalg.svd(c, full_matrices=False)[2]
    extent = np.ptp(c @ axes.T, axis=0)
    assert 1.8 < extent[0] / extent[1] < 2.2  # Marietta's centreline: 24.4 m x 12.4 m
    assert abs(abs(axes[0, 0]) - abs(axes[0, 1])) < 0.05  # long axis along NW-SE


def test_equidistant_centerline_follows_the_analytic_one(track: Track) -> None:
    analytic, theta = oval_centerline()
    pos = track.nearest(analytic[::20])
    assert np.abs(pos.offset).max() < 0.01
    # s = 0 is mid-side, heading north-west (the long axis)
    assert np.hypot(*(track.point_at(0.0) - analytic[0])) < 0.1  # the width varies: s = 0 moves a few cm
    assert np.cos(track.heading_at(0.0) - theta[0]) > 0.999
    assert track.length == pytest.approx(LAP_M, abs=0.05)


def test_builtin_is_deterministic_and_rasterises(track: Track) -> None:
    again = builtin_track()
    assert again is not track and np.array_equal(again.inner, track.inner) and np.array_equal(again.outer, track.outer)
    again.inner[0] += 1.0  # copies are independent
    assert not np.array_equal(builtin_track().inner, again.inner)
    fresh = Track(track.inner, track.outer)  # built from scratch, same geometry
    assert fresh.length == pytest.approx(track.length, abs=1e-9)
    cm = rasterize_track(track, pixels_per_meter=10.0, margin=3.0)
    c = track.centerline(0.5)
    assert cm.sample(c[:, 0], c[:, 1]).max() < 0.06
    assert np.all(cm.sample(track.outer[::10, 0], track.outer[::10, 1]) > 0.9)
    assert cm.sample(0.0, 0.0) > 1.0  # the infield
