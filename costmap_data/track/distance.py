"""Distances from every cell of a regular grid to a ring, and inside tests, for rasterising tracks.

The grid is given by the centre of cell (row 0, col 0) ``(x0, y0)``, the cell size ``h`` (m) and its shape
``(H, W)``: cell (r, c) has its centre at ``(x0 + c * h, y0 + r * h)`` (rows along y).

Method: the ring is resampled at spacing <= ``h`` (the chord error, ``h^2 / 8R``, is 0.1 mm at h = 5 cm and
R = 3 m); each sample marks its cell; an exact Euclidean distance transform (scipy) gives, for every cell, the
nearest marked cell (:class:`SeedField`: an approximate distance, within ~``h`` of the true one, and a ring
segment near the closest point). Where exact values are wanted, the search walks along the ring from that
segment (``+-WINDOW_SEGMENTS`` segments at a time) until the closest segment is inside the window, and the
distance is computed exactly to it. The result is the exact distance to the resampled ring wherever the
distance along the ring is unimodal near the closest point (everywhere but near the medial axis, where two
parts of the ring are almost equally close and the walk's local minimum is within ~``h`` of the true one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from costmap_data.track import polyline

WINDOW_SEGMENTS = 2
"""Ring segments searched each way around the current one, per walking step."""

MAX_WALK_STEPS = 64
"""Walking steps at most (each moves up to WINDOW_SEGMENTS segments along the ring)."""


@dataclass(frozen=True)
class SeedField:
    """The ring resampled on a grid and, per cell, the nearest marked cell's sample (see the module docstring)."""

    samples: np.ndarray
    """``(n, 2)`` the resampled ring."""
    approx: np.ndarray
    """``(H, W)`` distance (m) from each cell centre to the nearest marked cell centre (within ~h of exact)."""
    seed: np.ndarray
    """``(H, W)`` int64 index of a ring sample near each cell's closest point."""
    x0: float
    y0: float
    h: float


def resampled(ring: np.ndarray, h: float) -> np.ndarray:
    """The ring resampled at spacing <= ``h`` (what every function here measures against)."""
    count = max(polyline.MIN_VERTICES, int(np.ceil(polyline.perimeter(ring) / h)))
    return polyline.resample(ring, count=count)


def seed_field(ring: np.ndarray, x0: float, y0: float, h: float, shape: tuple[int, int]) -> SeedField:
    """Mark the ring's cells and run the distance transform (nearest marked cell for every cell)."""
    from scipy import ndimage

    samples = resampled(ring, h)
    height, width = shape
    col = np.rint((samples[:, 0] - x0) / h).astype(np.int64)
    row = np.rint((samples[:, 1] - y0) / h).astype(np.int64)
    keep = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    if not keep.any():
        # The ring lies entirely outside the grid: seed every cell with its nearest sample (KD-tree).
        from scipy.spatial import cKDTree

        xx, yy = np.meshgrid(x0 + h * np.arange(width), y0 + h * np.arange(height))
        dist, idx = cKDTree(samples).query(np.column_stack([xx.ravel(), yy.ravel()]))
        return SeedField(samples, np.asarray(dist).reshape(shape), np.asarray(idx).reshape(shape), x0, y0, h)
    owner = np.full(shape, -1, dtype=np.int64)
    owner[row[keep], col[keep]] = np.nonzero(keep)[0]
    dist, (near_r, near_c) = ndimage.distance_transform_edt(owner < 0, return_indices=True)
    return SeedField(samples, dist * h, owner[near_r, near_c], x0, y0, h)


def exact_distance(field: SeedField, where: np.ndarray | None = None) -> np.ndarray:
    """``(H, W)`` float64 distance (m) to the resampled ring: exact in cells ``where`` (all when ``None``),
    :attr:`SeedField.approx` elsewhere."""
    shape = field.approx.shape
    out = field.approx.astype(np.float64, copy=True)
    flat_idx = np.arange(out.size) if where is None else np.flatnonzero(where)
    if flat_idx.size == 0:
        return out
    rows, cols = np.divmod(flat_idx, shape[1])
    xx = field.x0 + field.h * cols
    yy = field.y0 + field.h * rows
    center = field.seed.ravel()[flat_idx].copy()
    samples = field.samples
    count = len(samples)
    ab_all = np.roll(samples, -1, axis=0) - samples
    len2 = np.maximum(np.einsum("ij,ij->i", ab_all, ab_all), 1e-300)
    best_d2 = np.empty(flat_idx.size)
    todo = np.arange(flat_idx.size)
    # Walk along the ring from the seed sample until the closest segment is inside the window.
    for _ in range(MAX_WALK_STEPS):
        px, py, c = xx[todo], yy[todo], center[todo]
        d2 = np.full(todo.size, np.inf)
        arg = np.zeros(todo.size, dtype=np.int64)
        for off in range(-WINDOW_SEGMENTS, WINDOW_SEGMENTS + 1):
            seg = (c + off) % count
            ax, ay = px - samples[seg, 0], py - samples[seg, 1]
            bx, by = ab_all[seg, 0], ab_all[seg, 1]
            t = np.clip((ax * bx + ay * by) / len2[seg], 0.0, 1.0)
            dx, dy = ax - t * bx, ay - t * by
            dd = dx * dx + dy * dy
            better = dd < d2
            d2 = np.where(better, dd, d2)
            arg = np.where(better, off, arg)
        best_d2[todo] = d2
        edge = np.abs(arg) == WINDOW_SEGMENTS
        if not edge.any():
            break
        center[todo[edge]] = (c[edge] + arg[edge]) % count
        todo = todo[edge]
    out.ravel()[flat_idx] = np.sqrt(best_d2)
    return out


def grid_inside(
    ring: np.ndarray, x0: float, y0: float, h: float, shape: tuple[int, int], distance: np.ndarray | None = None
) -> np.ndarray:
    """``(H, W)`` bool: cell centre inside the ring.

    The bulk comes from a polygon fill (OpenCV, 1/256-cell precision), which also fills cells the outline
    merely touches; cells within 2 cells of the ring (by ``distance``, exact or :attr:`SeedField.approx`;
    computed here when not given) are then decided exactly by a point-in-polygon test of their centres against
    the resampled ring the distances use.
    """
    import cv2
    from matplotlib.path import Path as MplPath

    samples = resampled(ring, h)
    shift = 8
    uv = np.column_stack([(samples[:, 0] - x0) / h, (samples[:, 1] - y0) / h])
    limit = float(2**31 - 1) / (1 << shift) / 2
    height, width = shape
    path = MplPath(polyline.closed(samples))
    if np.abs(uv).max() >= limit:
        xx, yy = np.meshgrid(x0 + h * np.arange(width), y0 + h * np.arange(height))
        return np.asarray(path.contains_points(np.column_stack([xx.ravel(), yy.ravel()]))).reshape(shape)
    pts = np.rint(uv * (1 << shift)).astype(np.int32)
    mask = np.zeros(shape, dtype=np.uint8)
    cv2.fillPoly(mask, [pts.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=shift)
    inside = mask.astype(bool)
    if distance is None:
        distance = seed_field(ring, x0, y0, h, shape).approx
    rows, cols = np.nonzero(distance < 2.0 * h)
    centres = np.column_stack([x0 + h * cols, y0 + h * rows])
    inside[rows, cols] = path.contains_points(centres)
    return inside
