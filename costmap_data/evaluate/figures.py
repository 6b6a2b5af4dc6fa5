"""PNG figures of the evaluation: frame grids, the reprojection comparison and ablation overlays."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from costmap_data.io import atomic_path


def cost_image(cost: np.ndarray, height: int, covered: np.ndarray | None = None) -> np.ndarray:
    """A cost map (H, W) in [0, 1] as a grey BGR image scaled to ``height`` rows; uncovered pixels blue-ish."""
    img = (np.clip(np.nan_to_num(cost, nan=1.0), 0, 1) * 255).astype(np.uint8)
    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if covered is not None:
        img[~covered.astype(bool)] = UNCOVERED
    scale = height / cost.shape[0]
    return cv2.resize(img, (int(round(cost.shape[1] * scale)), height), interpolation=cv2.INTER_NEAREST)


def error_image(pred: np.ndarray, truth: np.ndarray, mask: np.ndarray, height: int) -> np.ndarray:
    """|pred − truth| on track pixels as a heat map (black = 0, white/yellow = 1), off-track dark grey."""
    err = np.abs(np.clip(pred, 0, 1) - np.clip(truth, 0, 1))
    heat = cv2.applyColorMap((err * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    heat[~mask.astype(bool)] = (40, 40, 40)
    scale = height / err.shape[0]
    return cv2.resize(heat, (int(round(err.shape[1] * scale)), height), interpolation=cv2.INTER_NEAREST)


def label(img: np.ndarray, text: str) -> np.ndarray:
    """Caption ``img`` (in place, a solid bar on top; shrunk or wrapped to fit, never cut) and return it."""
    from costmap_data.drawing import caption

    return caption(img, text)


UNCOVERED = (90, 40, 40)
"""BGR of top-down pixels outside the camera's field of view in projected maps."""


def cost_bar(height: int) -> np.ndarray:
    """Colour bar of the grey cost panels (0 = track centre, black; 1 = off the track, white)."""
    from costmap_data.drawing import colorbar

    return colorbar(height, "grey", ["cost", "(0 to 1)"], ((1.0, "1 off"), (0.5, "0.5"), (0.0, "0 centre")))


def error_bar(height: int) -> np.ndarray:
    """Colour bar of the |error| panels (cost units, inferno)."""
    from costmap_data.drawing import colorbar

    return colorbar(height, "inferno", ["|error|", "(cost)"])


def sensitivity_bar(height: int) -> np.ndarray:
    """Colour bar of the ablation maps (error increase when the box covers a pixel, scaled to the largest)."""
    from costmap_data.drawing import colorbar

    return colorbar(height, "grey", ["error", "increase"], ((1.0, "max"), (0.5, "half"), (0.0, "none")))


def hstack_rows(rows: Sequence[Sequence[np.ndarray]]) -> np.ndarray:
    """Stack panels row by row, padding rows to a common width."""
    lines = [np.hstack(list(r)) for r in rows]
    width = max(line.shape[1] for line in lines)
    lines = [np.pad(line, ((0, 0), (0, width - line.shape[1]), (0, 0))) for line in lines]
    return np.vstack(lines)


def overlay_heatmap(image: np.ndarray, heat: np.ndarray, alpha: float = 0.6) -> np.ndarray:
    """Sensitivity map (H, W) in [0, 1] (black = no error increase, white = largest) blended over the image."""
    grey = cv2.cvtColor((np.clip(heat, 0, 1) * 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    grey = cv2.resize(grey, (image.shape[1], image.shape[0]), interpolation=cv2.INTER_LINEAR)
    return cv2.addWeighted(image, 1 - alpha, grey, alpha, 0)


def save_png(path: Path, img: np.ndarray) -> Path:
    """Write a PNG atomically."""
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise ValueError(f"cannot encode {path}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.tobytes())
    return path
