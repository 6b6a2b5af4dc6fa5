"""Baselines, skill, ceilings, false track and block-bootstrap intervals against closed-form answers."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.evaluate.metrics import (
    EvidenceAccumulator,
    TargetHistogram,
    bootstrap_mean_interval,
    default_crash_threshold,
    drivable_counts,
    iou_and_false_rate,
    l1_sum,
    native_roundtrip,
    skill,
)

SHAPE = (16, 20)


def _maps(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    truth = rng.uniform(0, 1, (n, *SHAPE)).astype(np.float16).astype(np.float32)
    truth[:, :, :4] = 1.0  # off track (white), never scored
    return truth, truth < 1


def _fit(truth: np.ndarray, mask: np.ndarray) -> TargetHistogram:
    hist = TargetHistogram(SHAPE)
    hist.add(truth, mask)
    return hist


def test_the_best_constant_is_the_median_of_the_scored_train_targets() -> None:
    rng = np.random.default_rng(0)
    truth, mask = _maps(rng, 7)
    truth[mask] = rng.beta(5, 2, int(mask.sum())).astype(np.float16)  # skewed: median != mean
    c = _fit(truth, mask).constant()
    values = truth[mask].astype(np.float64)
    assert c == pytest.approx(np.sort(values)[(len(values) - 1) // 2], abs=0)  # exact lower median

    def l1(x: float) -> float:
        return float(np.abs(values - x).sum())

    grid = np.linspace(0, 1, 2001)
    assert l1(c) <= min(l1(x) for x in grid) + 1e-9
    assert l1(c) < l1(float(values.mean())) - 1.0


def test_per_pixel_median_within_half_a_bin() -> None:
    rng = np.random.default_rng(1)
    truth, mask = _maps(rng, 31)
    med = _fit(truth, mask).per_pixel_median()
    ref = np.median(truth[:, :, 4:], axis=0)
    assert np.abs(med[:, 4:] - ref).max() <= 1 / 256 + 1e-6
    assert np.all(med[:, :4] == _fit(truth, mask).constant())  # never scored: the constant


def _accumulate(truth: np.ndarray, mask: np.ndarray, preds: dict[str, np.ndarray], thr: float = 0.65,
                block: int = 2) -> EvidenceAccumulator:
    acc = EvidenceAccumulator(block=block, reps=200, seed=0)
    for i in range(len(truth)):
        errors, track = {}, {}
        count = 0
        for name, p in preds.items():
            errors[name], count = l1_sum(p[i], truth[i], mask[i])
            track[name] = drivable_counts(p[i], truth[i], np.ones(SHAPE, bool), thr)
        acc.add(["all", f"run:{i // 6}"], f"run-{i // 6}", count, errors, track)
    return acc


def test_truth_scores_one_with_skill_one_and_iou_one() -> None:
    rng = np.random.default_rng(2)
    train_t, train_m = _maps(rng, 10)
    hist = _fit(train_t, train_m)
    truth, mask = _maps(rng, 12)
    preds = {"network": truth, "constant": np.full_like(truth, hist.constant()),
             "per_pixel": np.broadcast_to(hist.per_pixel_median(), truth.shape), "ceiling": truth}
    s = _accumulate(truth, mask, preds).summary("all")
    assert s is not None
    assert s["score"] == 1.0 and s["skill"] == 1.0 and s["ceiling"] == 1.0 and s["share_of_ceiling"] == 1.0
    assert s["interval"] == [1.0, 1.0] and s["skill_interval"] == [1.0, 1.0]
    assert s["gap_to_ceiling"] == 0.0 and s["gap_to_ceiling_interval"] == [0.0, 0.0]
    assert s["false_track"]["iou"] == 1.0 and s["false_track"]["false_drivable"] == 0.0
    # Uniform targets: the constant scores 1 − E|U − 1/2| = 0.75.
    assert s["constant"] == pytest.approx(0.75, abs=0.02) and s["frames"] == 12 and s["blocks"] == 6
    few = _accumulate(truth, mask, preds, block=4).summary("all")  # 2 runs x 2 blocks: too few for an interval
    assert few is not None and few["blocks"] == 4 and few["interval"] is None and few["skill_interval"] is None


def test_the_constant_prediction_has_skill_zero() -> None:
    rng = np.random.default_rng(3)
    truth, mask = _maps(rng, 10)
    c = _fit(truth, mask).constant()
    const = np.full_like(truth, c)
    s = _accumulate(truth, mask, {"network": const, "constant": const}).summary("all")
    assert s is not None and s["skill"] == 0.0 and s["baseline"] == "constant"
    assert s["skill_interval"] == [0.0, 0.0]
    assert skill(0.9, 0.75) == pytest.approx(0.6) and skill(0.9, 1.0) is None


@pytest.mark.parametrize("k", [1, 3])
def test_a_map_shifted_by_k_pixels_gives_the_hand_computed_iou(k: int) -> None:
    h, w, band = SHAPE[0], SHAPE[1], 6
    truth = np.ones(SHAPE, np.float32)
    truth[:, 5:5 + band] = 0.2  # drivable band, 6 columns wide
    shifted = np.roll(truth, k, axis=1)
    tp, fp, fn, neg = drivable_counts(shifted, truth, np.ones(SHAPE, bool), 0.65)
    assert (tp, fp, fn, neg) == ((band - k) * h, k * h, k * h, (w - band) * h)
    iou, rate = iou_and_false_rate(tp, fp, fn, neg)
    assert iou == pytest.approx((band - k) / (band + k))
    assert rate == pytest.approx(k / (w - band))
    # Unknown pixels do not count: hide the columns the shift moved onto.
    known = np.ones(SHAPE, bool)
    known[:, 5 + band:5 + band + k] = False
    assert drivable_counts(shifted, truth, known, 0.65)[1] == 0


def test_bootstrap_interval_covers_the_mean_at_about_the_nominal_rate() -> None:
    rng = np.random.default_rng(4)
    hits, trials = 0, 120
    for t in range(trials):
        x = rng.normal(0.5, 0.1, 150)
        lo, hi = bootstrap_mean_interval(x, block=5, reps=300, seed=t) or (np.nan, np.nan)
        hits += lo <= 0.5 <= hi
    assert 0.88 <= hits / trials <= 0.995


def test_bootstrap_is_seeded_and_blocks_stay_inside_a_run() -> None:
    x = np.random.default_rng(5).uniform(0, 1, 40)
    units = ["a"] * 25 + ["b"] * 15
    assert bootstrap_mean_interval(x, units, block=10, seed=1) == bootstrap_mean_interval(x, units, block=10, seed=1)
    acc = EvidenceAccumulator(block=10)
    for u in units:
        acc.add(["g"], u, 1, {"network": 0.0})
    assert acc._block_ids(acc.series["g"]).tolist() == [0] * 10 + [1] * 10 + [2] * 5 + [3] * 10 + [4] * 5


def test_native_roundtrip_is_the_models_area_down_bilinear_up(one_torch_thread: None) -> None:
    import torch

    rng = np.random.default_rng(6)
    t = rng.uniform(0, 1, (32, 40)).astype(np.float32)
    ours = native_roundtrip(t, (10, 8))
    small = torch.nn.functional.avg_pool2d(torch.from_numpy(t)[None, None], 4)
    ref = torch.nn.functional.interpolate(small, scale_factor=4, mode="bilinear", align_corners=False)[0, 0]
    assert np.abs(ours - ref.numpy()).max() < 1e-5
    assert np.array_equal(native_roundtrip(t, (40, 32)), t)
    with pytest.raises(ValueError, match="integer factor"):
        native_roundtrip(t, (12, 8))


def test_the_crash_threshold_is_the_controllers() -> None:
    from costmap_data.control.config import MPPIConfig

    assert default_crash_threshold() == MPPIConfig().crash_threshold


def test_imageplane_pixels_get_the_forward_distance_of_the_ground_they_see() -> None:
    from costmap_data.evaluate.metrics_pass import ImageplaneGround

    fx = fy = 100.0
    cx, cy, h = 40.0, 32.0, 1.0  # camera 1 m above the ground, looking along base x
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    # (X, Y, 1) -> (fx (-Y) + cx X, fy h + cy X, X): the pixel of a ground point X ahead, Y left.
    H = np.array([[cx, -fx, 0.0], [cy, 0.0, fy * h], [1.0, 0.0, 0.0]])
    ground = ImageplaneGround(K, np.zeros(5), (80, 64), (80, 64))
    x = ground.forward_m(H)
    for v in (40, 52, 63):
        assert x[v, 40] == pytest.approx(fy * h / (v - cy), rel=1e-6)
    assert np.isnan(x[:32]).all() and np.isfinite(x[33:]).all()  # the horizon is row 32: sky above it
    # Half the resolution: output pixel centres map back onto the input pixel grid (centre of a 2x2 block).
    half = ImageplaneGround(K, np.zeros(5), (80, 64), (40, 32)).forward_m(H)
    assert half[26, 20] == pytest.approx(fy * h / (2 * 26 + 0.5 - cy), rel=1e-6)
