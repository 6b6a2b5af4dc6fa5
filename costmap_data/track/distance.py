"""Distances from every cell of a regular grid to a ring, and inside tests, for rasterising tracks.

The grid is given by the centre of cell (row 0, col 0) ``(x0, y0)``, the cell size ``h`` (m) and its shape
``(H, W)``: cell (r, c) has its centre at ``(x0 + c * h, y0 + r * h)`` (rows along y).

Method: the ring is resampled at spacing <= ``h`` (the chord error, ``h^2 / 8R``, is 0.1 mm at h = 5 cm and
R = 3 m); each sample marks its cell; an exact Euclidean distance transform (scipy) gives, for every cell, the
nearest marked cell and so a ring segment near its closest point; from there the search walks along the ring
(``+-WINDOW_SEGMENTS`` segments at a time) until the closest segment is inside the window, and the distance is
computed exactly to that segment. The result is the exact distance to the resampled ring wherever the distance
along the ring is unimodal near the closest point (everywhere but near the medial axis, where two parts of the
ring are almost equally close and either distance is correct to within the walk's local minimum).
"""

from __future__ import annotations

import numpy as np

from costmap_data.track import polyline

WINDOW_SEGMENTS = 2
"""Ring segments searched each way around the current one, per walking step."""

MAX_WALK_STEPS = 64
"""Walking steps at most (each moves up to WINDOW_SEGMENTS segments along the ring)."""


def grid_distance(
    ring: np.ndarray, x0: float, y0: float, h: float, shape: tuple[int, int]
) -> np.ndarray:
    """``(H, W)`` float64 distance (m) from each cell centre to the ring (resampled at spacing <= ``h``)."""
    from scipy import ndimage

    height, width = shape
    count = max(polyline.MIN_VERTICES, int(np.ceil(polyline.perimeter(ring) / h)))
    samples = polyline.resample(ring, count=count)
    col = np.rint((samples[:, 0] - x0) / h).astype(np.int64)
    row = np.rint((samples[:, 1] - y0) / h).astype(np.int64)
    keep = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    if not keep.any():
        # The ring lies entirely outside the grid: distances to its samples are good enough far away.
        return _brute_distance(samples, x0, y0, h, shape)
    owner = np.full(shape, -1, dtype=np.int64)
    owner[row[keep], col[keep]] = np.nonzero(keep)[0]
    _, (near_r, near_c) = ndimage.distance_transform_edt(owner < 0, return_indices=True)
    center = owner[near_r, near_c].ravel()  # index of a ring sample near each cell

    xx = np.broadcast_to(x0 + h * np.arange(width), shape).ravel()
    yy = np.broadcast_to((y0 + h * np.arange(height))[:, None], shape).ravel()
    a_all = samples
    ab_all = np.roll(samples, -1, axis=0) - samples
    len2 = np.maximum(np.einsum("ij,ij->i", ab_all, ab_all), 1e-300)
    best_d2 = np.empty(xx.size)
    todo = np.arange(xx.size)
    # Walk along the ring from the nearest marked sample until the closest segment is inside the window.
    for _ in range(MAX_WALK_STEPS):
        px, py, c = xx[todo], yy[todo], center[todo]
        d2 = np.full(todo.size, np.inf)
        arg = np.zeros(todo.size, dtype=np.int64)
        for off in range(-WINDOW_SEGMENTS, WINDOW_SEGMENTS + 1):
            seg = (c + off) % count
            ax, ay = px - a_all[seg, 0], py - a_all[seg, 1]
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
    return np.sqrt(best_d2).reshape(shape)


def _brute_distance(samples: np.ndarray, x0: float, y0: float, h: float, shape: tuple[int, int]) -> np.ndarray:
    from scipy.spatial import cKDTree

    height, width = shape
    xx, yy = np.meshgrid(x0 + h * np.arange(width), y0 + h * np.arange(height))
    dist, _ = cKDTree(samples).query(np.column_stack([xx.ravel(), yy.ravel()]))
    return np.asarray(dist).reshape(shape)


def grid_inside(
    ring: np.ndarray, x0: float, y0: float, h: float, shape: tuple[int, int], distance: np.ndarray | None = None
) -> np.ndarray:
    """``(H, W)`` bool: cell centre inside the ring.

    The bulk comes from a polygon fill (OpenCV, 1/256-cell precision), which also fills cells the outline
    merely touches; cells within 1.5 cells of the ring (by ``distance``, from :func:`grid_distance`, computed
    here when not given) are then decided exactly by a point-in-polygon test of their centres against the
    same resampled ring :func:`grid_distance` uses.
    """
    import cv2
    from matplotlib.path import Path as MplPath

    count = max(polyline.MIN_VERTICES, int(np.ceil(polyline.perimeter(ring) / h)))
    samples = polyline.resample(ring, count=count)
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
        distance = grid_distance(ring, x0, y0, h, shape)
    rows, cols = np.nonzero(distance < 1.5 * h)
    centres = np.column_stack([x0 + h * cols, y0 + h * rows])
    inside[rows, cols] = path.contains_points(centres)
    return inside
