"""The paper's per-pixel error, defined once for numpy arrays (evaluate) and torch tensors (training's val score).

score = 1 − (sum over score-mask pixels of |clip(prediction, 0, 1) − clip(truth, 0, 1)|) / (number of those
pixels). :func:`masked_abs_error` is that sum's summand; ``evaluate/score.py`` pools it per frame in float64,
``train/loop.py`` per validation batch on the training device. Both are tested equal on the same inputs.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def masked_abs_error(pred: Any, truth: Any, mask: Any) -> tuple[Any, Any]:
    """(|clip(pred, 0, 1) − clip(truth, 0, 1)| where ``mask`` > 0 and 0 elsewhere, the boolean mask).

    ``pred``, ``truth``, ``mask``: numpy arrays or torch tensors of one shape (any), float predictions and truth.
    The result has the type of the inputs (a NaN prediction outside the mask contributes 0).
    """
    on = mask > 0
    diff = abs(pred.clip(0.0, 1.0) - truth.clip(0.0, 1.0))
    if type(diff).__module__.startswith("torch"):
        import torch

        return torch.where(on, diff, torch.zeros_like(diff)), on
    return np.where(on, diff, 0.0), on
