import numpy as np
import pytest

from costmap_data.evaluate.score import (
    curvature_bin,
    distance_rows,
    frame_errors,
    paper_score,
    speed_bin,
)
from costmap_data.evaluate.scoring import Breakdown


def _truth(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    truth = np.ones((3, 128, 160), np.float32)
    truth[:, 40:90, 50:110] = rng.uniform(0, 0.99, (3, 50, 60))
    return truth, truth < 0.999


def test_perfect_prediction_scores_one() -> None:
    truth, mask = _truth(np.random.default_rng(0))
    assert paper_score(truth, truth, mask) == pytest.approx(1.0)


@pytest.mark.parametrize("e", [0.01, 0.05, 0.3])
def test_constant_error_scores_one_minus_e(e: float) -> None:
    truth, mask = _truth(np.random.default_rng(1))
    truth = np.clip(truth, 0, 0.6)  # keep truth + e inside [0, 1] so clipping does not shrink the error
    truth[~mask] = 1.0
    assert paper_score(truth + e, truth, mask) == pytest.approx(1 - e, abs=1e-5)


def test_pixels_outside_the_track_never_count() -> None:
    truth, mask = _truth(np.random.default_rng(2))
    pred = truth.copy()
    pred[~mask] = np.random.default_rng(3).uniform(-5, 5, (~mask).sum())
    assert paper_score(pred, truth, mask) == pytest.approx(1.0)


def test_predictions_are_clipped_to_cost_range() -> None:
    truth = np.zeros((1, 4, 4), np.float32)
    mask = np.ones_like(truth, bool)
    assert paper_score(truth - 3.0, truth, mask) == pytest.approx(1.0)
    assert paper_score(truth + 3.0, truth, mask) == pytest.approx(0.0)


def test_pooled_over_pixels_not_frames() -> None:
    truth = np.zeros((2, 2, 2), np.float32)
    mask = np.zeros_like(truth, bool)
    mask[0] = True            # 4 pixels with error 0.5
    mask[1, 0, 0] = True      # 1 pixel with error 0
    pred = truth.copy()
    pred[0] = 0.5
    assert paper_score(pred, truth, mask) == pytest.approx(1 - 2.0 / 5)
    s, n = frame_errors(pred, truth, mask)
    assert n.tolist() == [4, 1] and s.tolist() == pytest.approx([2.0, 0.0])


def test_shape_mismatch_is_an_error() -> None:
    with pytest.raises(ValueError, match="shapes differ"):
        paper_score(np.zeros((1, 2, 2)), np.zeros((1, 2, 3)), np.ones((1, 2, 3)))


def test_pools_and_bins() -> None:
    by_speed = Breakdown()
    by_speed.add("3-5 m/s", 10.0, 100)
    by_speed.add("3-5 m/s", 0.0, 100)
    by_speed.add("0-3 m/s", 0.0, 0)
    assert by_speed.pools["3-5 m/s"].score == pytest.approx(0.95)
    assert by_speed.scores() == {"0-3 m/s": None, "3-5 m/s": pytest.approx(0.95)}  # sorted; no pixels: None
    assert speed_bin(4.0) == "3-5 m/s" and speed_bin(9.0) == ">7 m/s"
    assert curvature_bin(6.0, 0.1) == "straight" and curvature_bin(5.0, 1.5) == "corner"
    rows = distance_rows(128, 0.1)
    # Row 127 is 0 m ahead, row 0 is 12.7 m ahead; bins partition all rows.
    covered = sorted(r for sl in rows.values() for r in range(128)[sl])
    assert covered == list(range(128))
    assert 127 in range(128)[rows["0-4 m"]] and 0 in range(128)[rows["8-12.8 m"]]
    assert len(range(128)[rows["0-4 m"]]) == 40
