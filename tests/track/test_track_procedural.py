"""Procedural tracks: closed, simple, curvature and width inside the limits, lap in range, deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.track import polyline
from costmap_data.track.procedural import TrackSpec, random_track, track_for_run

SEEDS = range(6)


@pytest.fixture(scope="module")
def drawn() -> list:
    return [track_for_run(3, i) for i in SEEDS]


def test_tracks_are_closed_and_simple(drawn: list) -> None:
    for p in drawn:
        c = p.centerline
        step = np.linalg.norm(np.diff(np.vstack([c, c[:1]]), axis=0), axis=1)
        assert step.max() < 2.0 * np.median(step)  # the closing step is an ordinary step: closed
        assert polyline.find_self_intersection(c) is None
        for ring in (p.track.inner, p.track.outer):
            assert polyline.find_self_intersection(ring) is None
        assert polyline.find_crossing(p.track.inner, p.track.outer) is None


def test_curvature_lap_and_width_inside_limits(drawn: list) -> None:
    spec = TrackSpec()
    for p in drawn:
        assert np.abs(p.curvature).max() <= 1.0 / 3.0 + 1e-9
        assert p.track.min_radius() >= 3.0  # measured on the boundaries' own centreline
        assert spec.lap_range[0] <= p.lap_m <= spec.lap_range[1]
        assert abs(p.track.length - p.lap_m) < 0.01 * p.lap_m
        assert 2.0 - 1e-9 <= p.width.min() and p.width.max() <= 6.0 + 1e-9
        assert p.width.max() - p.width.min() > 0.3  # varies along the lap
        ws = p.track.width_stats()
        assert 1.9 <= ws.min and ws.max <= 6.1


def test_feature_mix_over_draws(drawn: list) -> None:
    kinds = {k for p in drawn for k in p.features}
    assert {"straight", "corner"} <= kinds
    assert kinds & {"hairpin", "chicane", "s-bend"}


def test_deterministic_per_seed_and_run() -> None:
    a, b = track_for_run(5, 2), track_for_run(5, 2)
    np.testing.assert_array_equal(a.track.inner, b.track.inner)
    np.testing.assert_array_equal(a.track.outer, b.track.outer)
    c = track_for_run(5, 3)
    assert c.track.inner.shape != a.track.inner.shape or not np.allclose(c.track.inner, a.track.inner)


def test_short_narrow_spec_is_respected() -> None:
    spec = TrackSpec(lap_range=(50.0, 90.0), width_range=(2.0, 3.0))
    p = random_track(np.random.default_rng(11), spec)
    assert 50.0 <= p.lap_m <= 90.0
    assert p.width.max() <= 3.0 + 1e-9
