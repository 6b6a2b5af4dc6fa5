import numpy as np
import pytest

from costmap_data.evaluate.ablation import box_positions, occlusion_sensitivity


def _left_half_model(weights: np.ndarray):
    """A linear 'network' whose output depends only on the left half of the input."""

    def forward(x: np.ndarray) -> np.ndarray:
        feat = (x[:, :, :, : x.shape[3] // 2] * weights).sum(axis=(1, 2, 3))  # (N,)
        return np.broadcast_to(0.5 + 0.01 * feat[:, None, None], (x.shape[0], 4, 5)).copy()

    return forward


def test_ablation_of_zero_weight_region_changes_nothing() -> None:
    rng = np.random.default_rng(0)
    image = rng.normal(size=(3, 16, 20)).astype(np.float32)
    weights = rng.normal(size=(3, 16, 10)).astype(np.float32)
    truth = np.full((4, 5), 0.2, np.float32)
    mask = np.ones((4, 5), bool)
    sens = occlusion_sensitivity(_left_half_model(weights), image, truth, mask, box=4, stride=2, batch=7)
    for c, x0 in enumerate(sens.cols):
        col = sens.error_increase[:, c]
        if x0 >= 10:                      # box entirely in the right half: zero weight there
            assert np.abs(col).max() < 1e-6
    assert np.abs(sens.error_increase[:, [c for c, x0 in enumerate(sens.cols) if x0 + 4 <= 10]]).max() > 0
    heat = sens.heatmap((20, 16))
    assert heat.shape == (16, 20) and heat.max() == pytest.approx(1.0) and heat.min() >= 0
    assert heat[:, 12:].max() < 1e-4        # pixels only covered by right-half boxes stay black


def test_box_positions_cover_the_image() -> None:
    rows, cols = box_positions(17, 23, 6, 3)
    assert rows[0] == 0 and rows[-1] == 17 - 6
    assert cols[-1] == 23 - 6
    covered = np.zeros((17, 23), bool)
    for r in rows:
        for c in cols:
            covered[r:r + 6, c:c + 6] = True
    assert covered.all()


def test_bad_box_size() -> None:
    with pytest.raises(ValueError, match="box size"):
        occlusion_sensitivity(lambda x: x[:, 0], np.zeros((3, 4, 4)), np.zeros((4, 4)), np.ones((4, 4)), box=0)
