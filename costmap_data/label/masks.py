"""The paper's masks: the score mask (track pixels) and the loss mask (track plus a band around it)."""

from __future__ import annotations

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


def loss_mask(score: np.ndarray, band_px: int) -> np.ndarray:
    """Pixels within ``band_px`` pixels (Euclidean) of a track pixel, track included: (H, W) uint8."""
    if band_px <= 0 or not score.any():
        return score.astype(np.uint8)
    # Distance of every pixel to the nearest track pixel (track pixels are the zeros of the input).
    dist = cv2.distanceTransform((score == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return (dist <= band_px).astype(np.uint8)
