"""The paper's masks: the score mask (track pixels) and the loss mask (track plus a band around it)."""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

TRACK_BELOW = 1.0 - 1e-3
"""A target pixel is track when its cost is below this (1.0 is the paper's white, clipped boundary and beyond)."""


def score_mask(target: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
    """Track pixels of a target, (H, W) uint8: ground truth not white (and known, when given)."""
    mask = target < TRACK_BELOW
    if known is not None:
        mask &= known.astype(bool)
    return mask.astype(np.uint8)


@lru_cache(maxsize=8)
def _disk(band_px: int) -> np.ndarray:
    """(2b+1, 2b+1) uint8 structuring element: the pixel offsets within Euclidean distance ``band_px``."""
    yy, xx = np.mgrid[-band_px:band_px + 1, -band_px:band_px + 1]
    disk = ((xx * xx + yy * yy) <= band_px * band_px).astype(np.uint8)
    disk.setflags(write=False)
    return disk


def loss_mask(score: np.ndarray, band_px: int) -> np.ndarray:
    """Pixels within ``band_px`` pixels (Euclidean) of a track pixel, track included: (H, W) uint8."""
    if band_px <= 0 or not score.any():
        return score.astype(np.uint8)
    # Dilation by the Euclidean disk: exactly the pixels whose distance to the nearest track pixel is <= band_px
    # (the same set as thresholding cv2.distanceTransform(DIST_MASK_PRECISE), ~4x faster at 160x128).
    return cv2.dilate((score != 0).astype(np.uint8), _disk(int(band_px)), borderType=cv2.BORDER_CONSTANT,
                      borderValue=0)


def loss_masks(scores: np.ndarray, band_px: int) -> np.ndarray:
    """:func:`loss_mask` of a stack of score masks (N, H, W) in one dilation: the frames are laid one above the
    other with ``band_px`` empty rows between them, so no frame's band reaches the next (identical masks)."""
    n, h, w = scores.shape
    if band_px <= 0 or n == 0 or not scores.any():
        return (scores != 0).astype(np.uint8)
    pitch = h + band_px
    canvas = np.zeros((n * pitch, w), np.uint8)
    view = canvas.reshape(n, pitch, w)
    view[:, :h] = scores != 0
    out = cv2.dilate(canvas, _disk(int(band_px)), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return np.ascontiguousarray(out.reshape(n, pitch, w)[:, :h])
