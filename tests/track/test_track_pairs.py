"""The KD-tree-free searches of track/polyline.py against scipy's cKDTree and brute force."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from costmap_data.track import polyline as pl


def _pairs(i: np.ndarray, j: np.ndarray) -> set[tuple[int, int]]:
    return set(zip(i.tolist(), j.tolist(), strict=True))


@pytest.mark.parametrize("seed", range(5))
def test_close_pairs_equal_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-5, 5, (300, 2))
    b = np.vstack([rng.uniform(-5, 5, (200, 2)), a[:10] + 1e-12])  # near-duplicates of a included
    radius = float(rng.uniform(0.1, 1.5))
    d = np.hypot(*(a[:, None, :] - b[None, :, :]).transpose(2, 0, 1))
    want = _pairs(*np.nonzero(d <= radius))
    assert _pairs(*pl.close_pairs(a, b, radius)) == want
    d_aa = np.hypot(*(a[:, None, :] - a[None, :, :]).transpose(2, 0, 1))
    ii, jj = np.nonzero(d_aa <= radius)
    assert _pairs(*pl.close_pairs(a, None, radius)) == _pairs(ii[ii < jj], jj[ii < jj])
    assert _pairs(*pl.close_pairs(a, None, radius)) == cKDTree(a).query_pairs(radius)


def test_close_pairs_empty_inputs() -> None:
    none = np.zeros((0, 2))
    assert [len(x) for x in pl.close_pairs(none, np.ones((3, 2)), 1.0)] == [0, 0]
    assert [len(x) for x in pl.close_pairs(np.ones((3, 2)), none, 1.0)] == [0, 0]
    far = pl.close_pairs(np.zeros((1, 2)), np.array([[5.0, 0.0]]), 1.0)
    assert [len(x) for x in far] == [0, 0]


def test_nearest_helpers_equal_kdtree() -> None:
    rng = np.random.default_rng(3)
    pts, targets = rng.uniform(0, 10, (400, 2)), rng.uniform(0, 10, (300, 2))
    want_d, want_i = cKDTree(targets).query(pts)
    d, i = pl._nearest_all(pts, targets, block=5000)  # several blocks
    np.testing.assert_allclose(d, want_d, rtol=0, atol=1e-12)
    assert np.array_equal(i, want_i)
    d, i = pl._nearest_within(pts, targets, 0.3)
    found = i >= 0
    assert found.any() and (~found).any()
    assert np.array_equal(found, want_d <= 0.3)
    np.testing.assert_allclose(d[found], want_d[found], rtol=0, atol=1e-12)
    assert np.array_equal(i[found], want_i[found])
    assert np.isinf(d[~found]).all()


def _trim_kdtree(ring: np.ndarray) -> tuple[int, int]:
    """The former KD-tree search of trim_overlap (reference): vertices dropped at the head and the tail."""
    n = len(ring)
    cum = pl.cumulative_length(ring)[:-1]
    total = pl.perimeter(ring)
    head = np.nonzero(cum <= pl.OVERLAP_WINDOW_FRACTION * total)[0]
    tail = np.nonzero(cum >= (1.0 - pl.OVERLAP_WINDOW_FRACTION) * total)[0]
    if len(head) < 2 or len(tail) < 2:
        return 0, 0
    dist, idx = cKDTree(ring[tail]).query(ring[head])
    j_all = tail[np.asarray(idx)]
    score = dist + pl.OVERLAP_TRIM_PENALTY * (cum[head] + (cum[n - 1] - cum[j_all]))
    best = int(np.argmin(score))
    i, j = int(head[best]), int(j_all[best])
    if dist[best] > pl.OVERLAP_TOLERANCE_M or (i == 0 and j == n - 1) or j + 1 - i < pl.MIN_VERTICES:
        return 0, 0
    return i, n - 1 - j


@pytest.mark.parametrize("seed", range(40))
def test_trim_overlap_equals_kdtree_search(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(20, 2500))
    t = np.linspace(0, 2 * np.pi * rng.uniform(0.9, 1.3), n)  # short of, at, or past a full lap
    radius = 10 + np.cumsum(rng.normal(0, rng.uniform(0, 0.5), n)) * 0.01
    ring = np.c_[radius * np.cos(t) * rng.uniform(0.5, 2), radius * np.sin(t)]
    ring = np.ascontiguousarray(ring + rng.normal(0, rng.uniform(0, 0.3), (n, 2)))
    cut, head, tail = pl.trim_overlap(ring)
    assert (head, tail) == _trim_kdtree(ring)
    assert np.array_equal(cut, ring[head:len(ring) - tail])


def test_crossings_found_without_kdtree() -> None:
    square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    bow = np.array([[0.0, 0.0], [4.0, 4.0], [4.0, 0.0], [0.0, 4.0]])  # crosses itself at (2, 2)
    assert pl.find_self_intersection(square) is None
    hit_bow = pl.find_self_intersection(bow)
    assert hit_bow is not None
    np.testing.assert_allclose(hit_bow, np.array([2.0, 2.0]), atol=0.06)
    assert pl.find_crossing(square, square * 0.5 + 1.0) is None
    hit = pl.find_crossing(square, square + 2.0)
    assert hit is not None and np.isclose(hit[0], 4.0, atol=0.06) | np.isclose(hit[1], 4.0, atol=0.06)
