"""The paper's masks: the score mask (track pixels) and the loss mask (track plus a band around it)."""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

TRACK_BELOW = 1.0 - 1e-3
"""A target pixel is track when its cost is below this (1.0 is the paper's white, clipped boundary and beyond)."""


def score_mask(target: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
    """Track pixels of a target, (H, W) uint8: ground truth not white (and known, when given)."""
    return track_mask(target, known).astype(np.uint8)


def track_mask(target: np.ndarray, known: np.ndarray | None = None) -> np.ndarray:
    """:func:`score_mask` as bool (any shape): ``target < TRACK_BELOW`` and, when given, ``known != 0``."""
    mask = np.less(target, TRACK_BELOW)
    if known is not None:
        mask &= np.asarray(known) != 0
    return mask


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
    """:func:`loss_mask` of a stack of score masks (N, H, W), identical masks, ~2x faster than OpenCV's dilation
    by the disk: bit-parallel, 64 pixels of a row per machine word.

    The disk is the union over rows ``dy`` of horizontal segments ``|dx| <= w(dy) = floor(sqrt(b^2 - dy^2))``,
    so the dilation is the OR over ``dy`` of each row's horizontal dilation by ``w(dy)`` moved ``dy`` rows. The
    horizontal dilations by the few distinct ``w`` are built up by doubling (``[-a, a]`` then shifted by ``+-c``,
    ``c <= 2a + 1``, covers ``[-(a + c), a + c]``) on rows padded by ``b`` zero pixels on both sides, so no pixel
    a later shift needs has fallen off an edge; frames never reach one another (each is its own row block)."""
    n, h, w = scores.shape
    b = int(band_px)
    if b <= 0 or n == 0 or not scores.any():
        return (scores != 0).astype(np.uint8)
    words = -(-(w + 2 * b) // 64)
    wide = np.zeros((n, h, 64 * words), np.bool_)
    wide[..., b:b + w] = scores != 0
    x = np.packbits(wide, axis=-1, bitorder="little").view("<u8")  # pixel b + i = bit (b + i) % 64 of word //64
    width_of = [int(np.floor(np.sqrt(b * b - dy * dy))) for dy in range(b + 1)]
    rows: dict[int, np.ndarray] = {}
    cur, have = x, 0
    for target in sorted(set(width_of)):
        while have < target:
            step = min(target - have, 2 * have + 1, 63)
            cur = cur | _shifted(cur, step) | _shifted(cur, -step)
            have += step
        rows[target] = cur
    out = np.zeros_like(x)
    for dy in range(-min(b, h - 1), min(b, h - 1) + 1):
        src = rows[width_of[abs(dy)]]
        if dy >= 0:
            out[:, :h - dy] |= src[:, dy:]
        else:
            out[:, -dy:] |= src[:, :h + dy]
    bits = np.unpackbits(out.view(np.uint8), axis=-1, bitorder="little")
    return np.ascontiguousarray(bits[..., b:b + w])


def _shifted(x: np.ndarray, k: int) -> np.ndarray:
    """Rows of 64-bit words (last axis, little-endian bit order) moved ``k`` pixels to higher (``k > 0``) or lower
    indices, ``0 < |k| < 64``; bits moved past either end are dropped."""
    s, back = np.uint64(abs(k)), np.uint64(64 - abs(k))
    if k > 0:
        out = x << s
        out[..., 1:] |= x[..., :-1] >> back
    else:
        out = x >> s
        out[..., :-1] |= x[..., 1:] << back
    return out


def pack_masks(masks: np.ndarray) -> np.ndarray:
    """(N, H, W) {0, 1} masks as (N, H, ceil(W / 8)) uint8 bits, little bit order (pixel ``c`` of a row is bit
    ``c % 8`` of byte ``c // 8``; the last byte's unused bits are 0): how labelled shards store them."""
    masks = np.asarray(masks)
    return np.packbits(masks if masks.dtype == np.bool_ else masks != 0, axis=-1, bitorder="little")


def unpack_masks(bits: np.ndarray, width: int) -> np.ndarray:
    """Inverse of :func:`pack_masks`: (..., H, ceil(W / 8)) uint8 -> (..., H, W) uint8 {0, 1}."""
    return np.unpackbits(np.asarray(bits, np.uint8), axis=-1, count=int(width), bitorder="little")
