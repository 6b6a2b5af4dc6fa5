"""The evaluation's figures, built from labelled frames and a :class:`~costmap_data.inference.Predictor`.

- ``frames.png``: one row each for the best, median and worst frame: input | truth | prediction | error.
- ``reprojection.png``: the paper's comparison: input | image-plane map (prediction, or truth for a top-down
  run) | that map projected onto the ground into the top-down frame (the camera's field of view is all it
  covers) | the top-down map (prediction for a top-down run, truth otherwise).
- ``ablation_<n>.png``: per box size, the sensitivity map over the input image (black = no error increase,
  white = the largest).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from costmap_data.drawing import legend, scale_bar
from costmap_data.evaluate.figures import (
    UNCOVERED,
    cost_bar,
    cost_image,
    error_bar,
    error_image,
    hstack_rows,
    label,
    overlay_heatmap,
    save_png,
    sensitivity_bar,
)

if TYPE_CHECKING:
    from costmap_data.evaluate.ablation import Sensitivity
    from costmap_data.evaluate.scoring import ScoredFrame
    from costmap_data.geometry.reproject import Reprojector
    from costmap_data.inference import Predictor
    from costmap_data.label.dataset import LabeledFrame

ROW_HEIGHT = 256


def _frame(ref: ScoredFrame) -> LabeledFrame:
    from costmap_data.label.dataset import open_labeled

    with open_labeled(ref.path) as shard:
        return shard.frame(ref.index)


def _input_panel(predictor: Predictor, d: LabeledFrame) -> np.ndarray:
    import cv2

    img = predictor.decode([d.image])[0]
    scale = ROW_HEIGHT / img.shape[0]
    return cv2.resize(img, (int(round(img.shape[1] * scale)), ROW_HEIGHT), interpolation=cv2.INTER_AREA)


def frame_grid(path: Path, predictor: Predictor, picks: Mapping[str, ScoredFrame], reprojector: Reprojector) -> Path:
    """Input | truth | prediction | error rows for the picked frames (e.g. best, median, worst)."""
    rows = []
    t = predictor.target
    for name, ref in picks.items():
        d = _frame(ref)
        pred = predictor.predict_encoded([d.image])[0]
        truth, predicted = cost_image(d.target(t), ROW_HEIGHT), cost_image(pred, ROW_HEIGHT)
        error = error_image(pred, d.target(t), d.score_mask(t), ROW_HEIGHT)
        legend(error, [(NOT_SCORED, "not scored (off track)")], corner="bottom-left", swatch="box")
        if t == "topdown":  # metric panels: a metre scale
            for panel in (truth, predicted, error):
                scale_bar(panel, _metres_per_px(reprojector, panel))
        rows.append([
            label(_input_panel(predictor, d), f"{name}: {ref.run} #{ref.index}, score {ref.score:.3f}"),
            label(truth, f"truth ({TARGET_NAMES.get(t, t)})"),
            label(predicted, "prediction"),
            label(error, "|error| on track pixels"),
        ])
    grid = hstack_rows(rows)
    return save_png(path, np.hstack([grid, cost_bar(grid.shape[0]), error_bar(grid.shape[0])]))


TARGET_NAMES = {"topdown": "top-down", "imageplane": "image-plane"}
NOT_SCORED = (40, 40, 40)
"""BGR of the pixels outside the score mask in |error| panels (figures.error_image)."""


def _metres_per_px(reprojector: Reprojector, panel: np.ndarray) -> float:
    """Metres per pixel of a top-down panel drawn from the reprojector's grid at the panel's size."""
    grid = reprojector.grid
    return float(grid.resolution) * grid.height / panel.shape[0]


def reprojection_figure(path: Path, predictor: Predictor, ref: ScoredFrame, reprojector: Reprojector) -> Path:
    """The paper's reprojection comparison for one frame."""
    d = _frame(ref)
    pred = predictor.predict_encoded([d.image])[0]
    if predictor.target == "imageplane":
        ip, ip_name, td, td_name = pred, "image-plane prediction", d.topdown, "top-down truth"
    else:
        ip, ip_name, td, td_name = d.imageplane, "image-plane truth", pred, "top-down prediction"
    projected, covered = reprojector.project(ip, d.img_H_map, d.map_T_base)
    ground, top = cost_image(projected, ROW_HEIGHT, covered), cost_image(td, ROW_HEIGHT)
    for panel in (ground, top):
        scale_bar(panel, _metres_per_px(reprojector, panel))
    legend(ground, [(UNCOVERED, "outside the camera's view")], swatch="box")
    row = [
        label(_input_panel(predictor, d), f"{ref.run} #{ref.index}"),
        label(cost_image(ip, ROW_HEIGHT), ip_name),
        label(ground, "projected to the ground"),
        label(top, td_name),
    ]
    strip = hstack_rows([row])
    return save_png(path, np.hstack([strip, cost_bar(strip.shape[0])]))


def ablation_figure(path: Path, predictor: Predictor, encoded: np.ndarray,
                    sensitivities: Sequence[Sensitivity]) -> Path:
    """Sensitivity maps of one frame, one panel per box size, over the network's input image."""
    import cv2

    img = predictor.decode([encoded])[0]
    h, w = img.shape[:2]
    scale = max(1.0, ROW_HEIGHT / h)  # small inputs (demo: 160x128) drawn at least ROW_HEIGHT high, readable
    size = (int(round(w * scale)), int(round(h * scale)))
    big = cv2.resize(img, size, interpolation=cv2.INTER_LINEAR)
    panels = [label(big.copy(), "input")]
    for s in sensitivities:
        heat = cv2.resize(s.heatmap((w, h)), size, interpolation=cv2.INTER_LINEAR)
        panels.append(label(overlay_heatmap(big, heat), f"box {s.box} px (of {w}x{h} input)"))
    strip = hstack_rows([panels])
    return save_png(path, np.hstack([strip, sensitivity_bar(strip.shape[0])]))
