"""The paper score has one definition: training's torch path and evaluate's numpy path agree on the same inputs."""

import numpy as np
import torch

from costmap_data.evaluate.score import frame_errors, paper_score
from costmap_data.paper_score import masked_abs_error
from costmap_data.train.loop import score_sums


def _inputs(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pred = rng.normal(0.5, 0.6, size=(3, 16, 20)).astype(np.float32)  # well outside [0, 1] too: clipped
    truth = rng.uniform(0, 1, size=(3, 16, 20)).astype(np.float16).astype(np.float32)
    mask = (rng.uniform(size=(3, 16, 20)) < 0.4).astype(np.uint8)
    return pred, truth, mask


def test_torch_and_numpy_paper_scores_are_equal() -> None:
    pred, truth, mask = _inputs()
    err, n = score_sums(torch.from_numpy(pred)[:, None], torch.from_numpy(truth)[:, None],
                        torch.from_numpy(mask.astype(np.float32))[:, None])
    sums, counts = frame_errors(pred, truth, mask)
    assert n == counts.sum() == mask.sum()
    assert abs(err - sums.sum()) < 1e-4 * n  # float32 (torch) vs float64 (numpy) accumulation
    assert abs((1 - err / n) - paper_score(pred, truth, mask)) < 1e-6
    # the same summand, element for element
    t_err, _ = masked_abs_error(torch.from_numpy(pred), torch.from_numpy(truth), torch.from_numpy(mask))
    n_err, _ = masked_abs_error(pred, truth, mask)
    assert np.array_equal(t_err.numpy(), n_err)


def test_score_by_hand() -> None:
    pred = np.array([[[-1.0, 0.25, 2.0, 0.5]]], np.float32)
    truth = np.array([[[0.0, 0.5, 1.0, 0.0]]], np.float32)
    mask = np.array([[[1, 1, 1, 0]]], np.uint8)  # the last pixel (error 0.5) is not track
    assert paper_score(pred, truth, mask) == 1.0 - 0.25 / 3
    err, n = score_sums(torch.from_numpy(pred), torch.from_numpy(truth), torch.from_numpy(mask))
    assert (err, n) == (0.25, 3.0)
