"""Closed polylines ("rings") in the plane: validation, arc length, resampling, intersections, projection.

A ring is an ``(N, 2)`` float64 array of vertices in metres, implicitly closed: the segment from the last
vertex back to the first is part of it, and the last vertex is *not* a copy of the first.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.track.errors import BoundaryError

MIN_VERTICES = 3
MIN_AREA_M2 = 1e-2
"""A ring enclosing less than this is degenerate (all points on a line, or a speck)."""

INTERSECTION_CHECK_SPACING_M = 0.05
"""Rings with vertices closer than this on average are resampled at this spacing before the intersection tests,
so loops of survey noise smaller than a few centimetres are not reported as crossings."""


def as_ring(points: Any, what: str, path: Path | str | None = None) -> np.ndarray:
    """Validate and normalise ``points`` into a ring: ``(N, 2)`` float64, finite, no repeated vertices.

    A trailing copy of the first vertex (explicitly closed input) and consecutive duplicates are dropped.
    Raises :class:`BoundaryError` naming ``what`` for wrong shapes, non-finite values and degenerate rings.
    """
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise BoundaryError(f"{what} must be an (N, 2) array of x, y in metres; got shape {arr.shape}", path=path)
    if not np.all(np.isfinite(arr)):
        bad = int(np.argmax(~np.all(np.isfinite(arr), axis=1)))
        raise BoundaryError(f"{what} holds a non-finite value at point {bad}", path=path)
    if len(arr) > 1:
        step = np.hypot(*np.diff(arr, axis=0).T)
        arr = arr[np.concatenate([[True], step > 1e-9])]
    while len(arr) > 1 and np.hypot(*(arr[-1] - arr[0])) <= 1e-9:
        arr = arr[:-1]
    if len(arr) < MIN_VERTICES:
        raise BoundaryError(f"{what} has {len(arr)} distinct points; a closed boundary needs at least 3", path=path)
    if abs(signed_area(arr)) < MIN_AREA_M2:
        raise BoundaryError(
            f"{what} is degenerate: it encloses {abs(signed_area(arr)):.3g} m^2 (points on a line?)", path=path
        )
    return np.ascontiguousarray(arr)


def closed(ring: np.ndarray) -> np.ndarray:
    """``(N + 1, 2)``: the ring with its first vertex appended (explicitly closed)."""
    return np.vstack([ring, ring[:1]])


def signed_area(ring: np.ndarray) -> float:
    """Shoelace area in m^2: positive when the ring runs counter-clockwise."""
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def segment_lengths(ring: np.ndarray) -> np.ndarray:
    """``(N,)``: length of segment i (vertex i to vertex i+1, the last one closing the ring)."""
    return np.hypot(*(np.roll(ring, -1, axis=0) - ring).T)


def perimeter(ring: np.ndarray) -> float:
    """Length of the ring in metres, closing segment included."""
    return float(segment_lengths(ring).sum())


def closing_gap(ring: np.ndarray) -> float:
    """Length of the implicit closing segment (last vertex -> first vertex) in metres."""
    return float(np.hypot(*(ring[-1] - ring[0])))


def cumulative_length(ring: np.ndarray) -> np.ndarray:
    """``(N + 1,)``: arc length at each vertex, the last entry (back at vertex 0) is the perimeter."""
    return np.concatenate([[0.0], np.cumsum(segment_lengths(ring))])


def interpolate(ring: np.ndarray, s: Any) -> np.ndarray:
    """Points at arc lengths ``s`` (any shape, wrapped modulo the perimeter) -> ``s.shape + (2,)``."""
    cum = cumulative_length(ring)
    total = cum[-1]
    s_arr = np.mod(np.asarray(s, dtype=np.float64), total)
    pts = closed(ring)
    x = np.interp(s_arr, cum, pts[:, 0])
    y = np.interp(s_arr, cum, pts[:, 1])
    return np.stack([x, y], axis=-1)


def resample(ring: np.ndarray, spacing: float | None = None, count: int | None = None) -> np.ndarray:
    """Resample to equally spaced points by arc length, starting at vertex 0.

    Give ``spacing`` (m, the point count is rounded so the spacing is at most that) or ``count``.
    """
    total = perimeter(ring)
    if count is None:
        if spacing is None or not spacing > 0:
            raise ValueError("resample needs spacing > 0 or count")
        count = max(MIN_VERTICES, int(np.ceil(total / spacing)))
    s = np.arange(count) * (total / count)
    return interpolate(ring, s)


def densify(ring: np.ndarray, max_step: float) -> tuple[np.ndarray, np.ndarray]:
    """Insert points so no segment is longer than ``max_step`` (original vertices kept).

    Returns ``(points (M, 2), segment (M,))``: each point and the index of the original segment it lies on.
    """
    seg = np.roll(ring, -1, axis=0) - ring
    n = np.maximum(1, np.ceil(np.hypot(*seg.T) / max_step).astype(np.int64))
    owner = np.repeat(np.arange(len(ring)), n)
    start = np.cumsum(n) - n
    t = (np.arange(int(n.sum())) - np.repeat(start, n)) / np.repeat(n, n)
    return ring[owner] + seg[owner] * t[:, None], owner


OVERLAP_WINDOW_FRACTION = 0.2
"""Head and tail portions (fraction of the length) searched for a survey that ran past its start."""

OVERLAP_TOLERANCE_M = 0.5
"""The tail must come this close to the head for the ends to count as overlapping (and be trimmed)."""

OVERLAP_TRIM_PENALTY = 0.01
"""Metres of distance a cut may trade for each metre of boundary it removes (prefers the smallest trim)."""


def trim_overlap(ring: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Cut the overlapping ends of a survey that drove past its start (or began with a lead-in).

    Looks for the closest approach between the first and the last :data:`OVERLAP_WINDOW_FRACTION` of the
    ring; when it is within :data:`OVERLAP_TOLERANCE_M` and is not simply the two ends, the ring is cut there:
    ``ring[i : j + 1]``. Returns ``(ring, i, len(ring) - 1 - j)`` (vertices dropped at the head and the tail).

    The cut minimises, over head vertices, the distance to the nearest tail vertex plus
    :data:`OVERLAP_TRIM_PENALTY` times the length trimmed. Nearest tail vertices are found exactly among those
    within a search radius (:func:`close_pairs`, starting at the tolerance); a head vertex with none that close
    scores more than ``radius + penalty * (its arc length)``, and only while that bound does not already lose to
    the best vertex found is its search widened (x4), so the cut is the one an all-pairs search gives (no
    KD-tree, whose import alone cost more than the search).
    """
    n = len(ring)
    cum = cumulative_length(ring)[:-1]
    total = perimeter(ring)
    head = np.nonzero(cum <= OVERLAP_WINDOW_FRACTION * total)[0]
    tail = np.nonzero(cum >= (1.0 - OVERLAP_WINDOW_FRACTION) * total)[0]
    if len(head) < 2 or len(tail) < 2:
        return ring, 0, 0
    pts_h, pts_t = ring[head], ring[tail]
    reach = OVERLAP_TOLERANCE_M
    dist, idx = _nearest_within(pts_h, pts_t, reach)
    if (idx < 0).all():  # every head vertex is farther than the tolerance from the tail
        return ring, 0, 0
    span = float(np.hypot(*(np.maximum(pts_h.max(0), pts_t.max(0)) - np.minimum(pts_h.min(0), pts_t.min(0)))))

    def scores() -> np.ndarray:
        return dist + OVERLAP_TRIM_PENALTY * (cum[head] + (cum[n - 1] - cum[tail[np.maximum(idx, 0)]]))

    score = scores()
    while True:
        maybe = np.flatnonzero((idx < 0) & (reach + OVERLAP_TRIM_PENALTY * cum[head] <= score.min()))
        if not len(maybe):
            break
        reach *= 4.0
        if reach > span:
            dist[maybe], idx[maybe] = _nearest_all(pts_h[maybe], pts_t)
        else:
            dist[maybe], idx[maybe] = _nearest_within(pts_h[maybe], pts_t, reach)
        score = scores()
    best = int(np.argmin(score))
    i, j = int(head[best]), int(tail[idx[best]])
    if dist[best] > OVERLAP_TOLERANCE_M or (i == 0 and j == n - 1):
        return ring, 0, 0
    cut = ring[i : j + 1]
    if len(cut) < MIN_VERTICES:
        return ring, 0, 0
    return np.ascontiguousarray(cut), i, n - 1 - j


def close_pairs(a: np.ndarray, b: np.ndarray | None, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Every pair ``(i, j)`` with ``|a[i] - b[j]| <= radius`` (``b=None``: pairs within ``a``, ``i < j``), exact.

    Points are binned on a grid of ``radius`` cells; only the 3 x 3 cells around each point are compared, so the
    work is that of the pairs found (what a KD-tree's ball query returns), in numpy. Order is unspecified.
    """
    same = b is None
    pts_b = a if b is None else b
    empty = np.zeros(0, np.int64)
    if len(a) == 0 or len(pts_b) == 0:
        return empty, empty
    cell = float(radius) if radius > 0 else 1.0
    origin = np.minimum(a.min(axis=0), pts_b.min(axis=0))
    cell_a = np.floor((a - origin) / cell).astype(np.int64)
    cell_b = np.floor((pts_b - origin) / cell).astype(np.int64)
    stride = int(max(cell_a[:, 1].max(), cell_b[:, 1].max())) + 3
    key_b = (cell_b[:, 0] + 1) * stride + (cell_b[:, 1] + 1)
    order = np.argsort(key_b, kind="stable")
    sorted_keys = key_b[order]
    key_a = (cell_a[:, 0] + 1) * stride + (cell_a[:, 1] + 1)
    rows, cols = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            want = key_a + dx * stride + dy
            lo = np.searchsorted(sorted_keys, want, side="left")
            count = np.searchsorted(sorted_keys, want, side="right") - lo
            total = int(count.sum())
            if total == 0:
                continue
            i = np.repeat(np.arange(len(a)), count)
            first = np.repeat(lo - (np.cumsum(count) - count), count)
            rows.append(i)
            cols.append(order[first + np.arange(total)])
    if not rows:
        return empty, empty
    i, j = np.concatenate(rows), np.concatenate(cols)
    d = a[i] - pts_b[j]
    keep = np.einsum("ij,ij->i", d, d) <= float(radius) ** 2
    if same:
        keep &= i < j
    return i[keep], j[keep]


def _nearest_within(points: np.ndarray, targets: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Distance to and index of each point's nearest target when one lies within ``radius``; else inf and -1."""
    dist = np.full(len(points), np.inf)
    idx = np.full(len(points), -1, dtype=np.int64)
    i, j = close_pairs(points, targets, radius)
    if len(i):
        d = np.hypot(*(points[i] - targets[j]).T)
        np.minimum.at(dist, i, d)
        nearest = d == dist[i]
        idx[:] = len(targets)
        np.minimum.at(idx, i[nearest], j[nearest])  # the lowest index of a tie
        idx[~np.isfinite(dist)] = -1
    return dist, idx


def _nearest_all(points: np.ndarray, targets: np.ndarray, block: int = 1 << 22) -> tuple[np.ndarray, np.ndarray]:
    """Exhaustive nearest target of each point, in blocks of at most ``block`` distances."""
    dist = np.empty(len(points))
    idx = np.empty(len(points), dtype=np.int64)
    step = max(1, block // max(1, len(targets)))
    for a in range(0, len(points), step):
        d = np.hypot(*(points[a:a + step, None, :] - targets[None, :, :]).transpose(2, 0, 1))
        idx[a:a + step] = np.argmin(d, axis=1)
        dist[a:a + step] = d[np.arange(len(d)), idx[a:a + step]]
    return dist, idx


def _segments(ring: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return ring, np.roll(ring, -1, axis=0)


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def _crossing_pairs(
    a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray, same: bool
) -> tuple[int, int] | None:
    """First pair (i, j) of properly crossing segments a_i, b_j (adjacent segments skipped when ``same``).

    Candidate pairs are those whose midpoints are closer than the two longest segments' half lengths summed
    (:func:`close_pairs`; every crossing pair is one); only those are tested exactly.
    """
    mid_a, mid_b = 0.5 * (a0 + a1), 0.5 * (b0 + b1)
    len_a, len_b = np.hypot(*(a1 - a0).T), np.hypot(*(b1 - b0).T)
    radius = 0.5 * (len_a.max() + len_b.max()) * (1.0 + 1e-9)
    i, j = close_pairs(mid_a, None if same else mid_b, radius)
    if len(i) == 0:
        return None
    if same:
        m = len(a0)
        gap = np.abs(i - j)
        ok = (gap > 1) & (gap < m - 1)
        i, j = i[ok], j[ok]
    p0, p1, q0, q1 = a0[i], a1[i], b0[j], b1[j]
    hit = (_cross(p0, p1, q0) * _cross(p0, p1, q1) < 0) & (_cross(q0, q1, p0) * _cross(q0, q1, p1) < 0)
    if not hit.any():
        return None
    order = np.lexsort((j[hit], i[hit]))[0]
    return int(i[hit][order]), int(j[hit][order])


def _check_ring(ring: np.ndarray) -> np.ndarray:
    count = int(np.ceil(perimeter(ring) / INTERSECTION_CHECK_SPACING_M))
    return ring if len(ring) <= count else resample(ring, count=count)


def find_self_intersection(ring: np.ndarray) -> np.ndarray | None:
    """A point where the ring crosses itself, or ``None``.

    Densely sampled rings are resampled at :data:`INTERSECTION_CHECK_SPACING_M` first, so loops of survey noise
    smaller than that are not reported.
    """
    r = _check_ring(ring)
    a0, a1 = _segments(r)
    pair = _crossing_pairs(a0, a1, a0, a1, same=True)
    return None if pair is None else 0.5 * (r[pair[0]] + r[(pair[0] + 1) % len(r)])


def find_crossing(ring_a: np.ndarray, ring_b: np.ndarray) -> np.ndarray | None:
    """A point where two rings cross each other, or ``None`` (same resampling as the self test)."""
    ra, rb = _check_ring(ring_a), _check_ring(ring_b)
    a0, a1 = _segments(ra)
    b0, b1 = _segments(rb)
    pair = _crossing_pairs(a0, a1, b0, b1, same=False)
    return None if pair is None else 0.5 * (ra[pair[0]] + ra[(pair[0] + 1) % len(ra)])


def contains(ring: np.ndarray, points: Any) -> np.ndarray:
    """Even-odd point-in-polygon test for a few points: ``points (..., 2)`` -> bool ``(...)``. O(P x N)."""
    pts = np.asarray(points, dtype=np.float64)
    flat = pts.reshape(-1, 2)
    x0, y0 = ring[:, 0], ring[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    inside = np.zeros(len(flat), dtype=bool)
    for k, (px, py) in enumerate(flat):
        straddle = (y0 > py) != (y1 > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
        inside[k] = bool(np.count_nonzero(straddle & (px < xc)) % 2)
    return inside.reshape(pts.shape[:-1])


@dataclass(frozen=True)
class Projection:
    """Nearest points of query points on a ring. Arrays have the query's leading shape."""

    foot: np.ndarray
    """``(..., 2)`` nearest point on the ring."""
    distance: np.ndarray
    """Distance from the query point to ``foot`` in metres."""
    s: np.ndarray
    """Arc length of ``foot`` along the ring from vertex 0, in ``[0, perimeter)``."""
    segment: np.ndarray
    """Index of the segment holding ``foot``."""
    tangent: np.ndarray
    """``(..., 2)`` unit direction of that segment (the ring's direction of travel)."""


class RingProjector:
    """Exact nearest-point queries on one ring (KD-tree over a densified copy, then exact segment distances)."""

    def __init__(self, ring: np.ndarray, max_step: float = 0.05) -> None:
        from scipy.spatial import cKDTree

        self.ring = ring
        self.cum = cumulative_length(ring)
        self._dense, self._owner = densify(ring, max_step)
        self._tree = cKDTree(self._dense)
        self._a = ring
        self._b = np.roll(ring, -1, axis=0)

    def project(self, points: Any, k: int = 4) -> Projection:
        """Nearest point on the ring of each of ``points (..., 2)``."""
        pts = np.asarray(points, dtype=np.float64)
        flat = pts.reshape(-1, 2)
        n_seg = len(self.ring)
        k = min(k, len(self._dense))
        _, idx = self._tree.query(flat, k=k)
        idx = np.asarray(idx).reshape(len(flat), k)
        owner = self._owner[idx]
        cand = np.concatenate([owner, (owner - 1) % n_seg, (owner + 1) % n_seg], axis=1)
        a = self._a[cand]
        ab = self._b[cand] - a
        ap = flat[:, None, :] - a
        denom = np.maximum(np.einsum("pkj,pkj->pk", ab, ab), 1e-300)
        t = np.clip(np.einsum("pkj,pkj->pk", ap, ab) / denom, 0.0, 1.0)
        foot = a + ab * t[..., None]
        dist = np.hypot(*(flat[:, None, :] - foot).transpose(2, 0, 1))
        best = np.argmin(dist, axis=1)
        rows = np.arange(len(flat))
        seg = cand[rows, best]
        tb = t[rows, best]
        seg_len = self.cum[seg + 1] - self.cum[seg]
        s = np.mod(self.cum[seg] + tb * seg_len, self.cum[-1])
        tangent = ab[rows, best] / np.maximum(seg_len, 1e-300)[:, None]
        lead = pts.shape[:-1]
        return Projection(
            foot=foot[rows, best].reshape(lead + (2,)),
            distance=dist[rows, best].reshape(lead),
            s=s.reshape(lead),
            segment=seg.reshape(lead),
            tangent=tangent.reshape(lead + (2,)),
        )
