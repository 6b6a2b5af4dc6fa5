"""The paper's occlusion study: slide a box filled with the dataset mean over the input and record the error.

After normalisation the dataset mean is 0, so the box is zeros in the network's input. For each box size the box
moves with a stride of half its size (full coverage, 4 boxes per pixel); every occluded image of one frame goes
through the network in batches. The sensitivity map holds, at each box position, the increase of the track-pixel
L1 error over the unoccluded prediction; it is normalised with zero error black and the largest white, and
drawn over the input image.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Forward = Callable[[np.ndarray], np.ndarray]
"""(N, 3, H, W) float32 normalised images -> (N, Ho, Wo) float32 cost maps."""


@dataclass
class Sensitivity:
    """One frame's sensitivity map for one box size."""

    box: int
    stride: int
    error_increase: np.ndarray
    """(rows, cols) increase of the mean track L1 error per box position (may be negative)."""
    base_error: float
    """Mean track L1 error of the unoccluded prediction."""
    rows: list[int]
    """Top row of the box at each grid row of ``error_increase``."""
    cols: list[int]
    """Left column of the box at each grid column of ``error_increase``."""

    def heatmap(self, size: tuple[int, int]) -> np.ndarray:
        """(H, W) float32 in [0, 1] at ``size`` = (width, height): each pixel averages the boxes covering it."""
        w, h = size
        acc = np.zeros((h, w), np.float64)
        cnt = np.zeros((h, w), np.float64)
        for r, y0 in enumerate(self.rows):
            for c, x0 in enumerate(self.cols):
                acc[y0:y0 + self.box, x0:x0 + self.box] += max(self.error_increase[r, c], 0.0)
                cnt[y0:y0 + self.box, x0:x0 + self.box] += 1
        heat = np.where(cnt > 0, acc / np.maximum(cnt, 1), 0.0)
        top = heat.max()
        return (heat / top if top > 0 else heat).astype(np.float32)


def box_positions(height: int, width: int, box: int, stride: int) -> tuple[list[int], list[int]]:
    """Top-left rows and columns of the boxes: stride steps, the last one flush with the border."""
    def axis(n: int) -> list[int]:
        if box >= n:
            return [0]
        pos = list(range(0, n - box + 1, stride))
        if pos[-1] != n - box:
            pos.append(n - box)
        return pos
    return axis(height), axis(width)


def occlusion_sensitivity(forward: Forward, image: np.ndarray, truth: np.ndarray, mask: np.ndarray,
                          box: int, stride: int | None = None, batch: int = 32) -> Sensitivity:
    """Sensitivity of one frame: ``image`` (3, H, W) normalised, ``truth``/``mask`` (Ho, Wo)."""
    if box <= 0:
        raise ValueError(f"box size must be positive, got {box}")
    stride = stride or max(box // 2, 1)
    m = mask.astype(bool)
    n_px = max(int(m.sum()), 1)
    t = np.clip(truth.astype(np.float32), 0, 1)

    def errors(preds: np.ndarray) -> np.ndarray:
        p = np.clip(preds, 0, 1)
        return (np.abs(p - t)[:, m]).sum(axis=1) / n_px

    base = float(errors(forward(image[None].astype(np.float32)))[0])
    _, h, w = image.shape
    rows, cols = box_positions(h, w, box, stride)
    positions = [(r, c) for r in rows for c in cols]
    out = np.zeros(len(positions), np.float64)
    for start in range(0, len(positions), batch):
        chunk = positions[start:start + batch]
        imgs = np.repeat(image[None].astype(np.float32), len(chunk), axis=0)
        for k, (r, c) in enumerate(chunk):
            imgs[k, :, r:r + box, c:c + box] = 0.0  # the dataset mean after normalisation
        out[start:start + len(chunk)] = errors(forward(imgs)) - base
    grid = out.reshape(len(rows), len(cols))
    return Sensitivity(box=box, stride=stride, error_increase=grid, base_error=base, rows=rows, cols=cols)
