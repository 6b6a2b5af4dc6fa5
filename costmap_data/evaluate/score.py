"""The paper's score and its breakdowns.

score = 1 − mean |prediction − truth| over the score mask (track pixels: ground truth not white), costs clipped
to [0, 1]. The overall score pools every track pixel of every frame (pixel-weighted, as the paper's "mean L1
pixel distance"); per-frame scores rank frames for the figures.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def frame_errors(pred: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame sum of |clip(pred) − truth| and count over the mask. Inputs (N, H, W); outputs (N,), (N,)."""
    from costmap_data.paper_score import masked_abs_error

    pred, truth, m = np.asarray(pred, np.float32), np.asarray(truth, np.float32), np.asarray(mask)
    if pred.shape != truth.shape or truth.shape != m.shape:
        raise ValueError(f"shapes differ: prediction {pred.shape}, truth {truth.shape}, mask {m.shape}")
    err, m = masked_abs_error(pred, truth, m)
    axes = tuple(range(1, err.ndim))
    return err.sum(axis=axes, dtype=np.float64), m.sum(axis=axes)


def paper_score(pred: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> float:
    """1 − mean |clip(pred, 0, 1) − truth| over all masked pixels; NaN when the mask is empty."""
    s, n = frame_errors(pred, truth, mask)
    total = n.sum()
    return float(1.0 - s.sum() / total) if total else float("nan")


SPEED_BINS_MPS = (0.0, 3.0, 5.0, 7.0, np.inf)
"""Edges of the speed breakdown (body forward speed, m/s)."""
CORNER_CURVATURE = 0.08
"""|yaw rate / speed| above this (1/m, i.e. a radius below 12.5 m) counts as a corner."""
DISTANCE_BINS_M = (0.0, 4.0, 8.0, 12.8)
"""Edges of the distance-ahead breakdown of top-down maps (m ahead of the vehicle)."""


def speed_bin(vx: float) -> str:
    """Label of the speed bin of a forward speed in m/s, e.g. '3-5 m/s'."""
    edges = SPEED_BINS_MPS
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        if lo <= vx < hi:
            return f">{lo:g} m/s" if np.isinf(hi) else f"{lo:g}-{hi:g} m/s"
    return f"<{edges[0]:g} m/s"


def curvature_bin(vx: float, yaw_rate: float) -> str:
    """'corner' or 'straight' from the path curvature yaw_rate / vx."""
    kappa = abs(yaw_rate) / max(abs(vx), 0.5)
    return "corner" if kappa > CORNER_CURVATURE else "straight"


def distance_rows(height: int, resolution: float) -> Mapping[str, slice]:
    """Row slices of a top-down grid (bottom row = vehicle) per distance-ahead bin."""
    out: dict[str, slice] = {}
    edges = DISTANCE_BINS_M
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        # Row r is x = (height-1-r)*resolution ahead: x in [lo, hi) <=> r in (height-1-hi/res, height-1-lo/res].
        r_hi = height - 1 - int(np.ceil(lo / resolution - 1e-9)) + 1
        r_lo = max(height - 1 - int(np.ceil(hi / resolution - 1e-9)) + 1, 0)
        if r_hi > r_lo:
            out[f"{lo:g}-{hi:g} m"] = slice(r_lo, r_hi)
    return out
