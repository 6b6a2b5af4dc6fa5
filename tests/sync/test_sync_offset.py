"""Camera offset: a 25 ms injection is recovered within 5 ms from rendered image motion vs the pose yaw."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from costmap_data.sync.offset import OffsetError, decode_gray, estimate_offset, horizontal_shifts

FX = 100.0  # pixels per radian of the downscaled camera


def _yaw(t: np.ndarray) -> np.ndarray:
    return 0.4 * np.sin(0.8 * t) + 0.2 * np.sin(2.1 * t + 1.0) + 0.1 * np.sin(3.7 * t)


def _panorama(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pano = rng.uniform(0, 255, size=(64, 900)).astype(np.float32)
    return cv2.GaussianBlur(pano, (0, 0), 2.0)


def _render(pano: np.ndarray, yaw: float, rng: np.random.Generator) -> np.ndarray:
    """A 160x64 view; turning left (yaw up) moves the scenery right (+u)."""
    start = 370.0 - FX * yaw
    m = np.array([[1.0, 0.0, start], [0.0, 1.0, 0.0]], dtype=np.float64)
    img = cv2.warpAffine(pano, m, (160, 64), flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP)
    return img + rng.normal(0, 2.0, img.shape).astype(np.float32)


def _data(offset_ns: int, seconds: float = 30.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    pano = _panorama(seed)
    true_ns = np.arange(0, int(seconds * 1e9), 33_333_333, dtype=np.int64) + 500_000_000
    frames = [_render(pano, float(_yaw(np.array(t * 1e-9))), rng) for t in true_ns]
    stamp_ns = true_ns + offset_ns  # the camera clock runs ahead by the offset
    pose_ns = np.arange(0, int((seconds + 1) * 1e9), 10_000_000, dtype=np.int64)
    return stamp_ns, frames, pose_ns, _yaw(pose_ns * 1e-9)


def test_phase_correlation_measures_the_rendered_rotation_without_bias() -> None:
    rng = np.random.default_rng(1)
    pano = _panorama(1)
    for px in (0.4, 2.0, 3.0):
        imgs = []
        for _ in range(12):
            imgs += [_render(pano, 0.0, rng), _render(pano, px / FX, rng)]
        shift, resp = horizontal_shifts(imgs)
        pairs = shift[::2]  # image 2k -> 2k+1 moved by px; fresh pixel noise in every image
        # no pull to whole pixels (OpenCV's centroid reads 0.68x); the fixed window costs ~2 % of scale
        assert abs(pairs.mean() - px) < 0.03 * px + 0.03, (px, pairs.mean())
        assert pairs.std() < 0.2 and (resp[::2] > 0.1).all()
    shift3, _ = horizontal_shifts([_render(pano, y, rng) for y in (0.0, 0.02, 0.05)], step=2)
    np.testing.assert_allclose(shift3, [FX * 0.05], atol=0.3)


@pytest.mark.parametrize(("offset_ms", "step"), [(25.0, 3), (-40.0, 1)])
def test_injected_offset_is_recovered_within_5ms(offset_ms: float, step: int) -> None:
    stamp_ns, frames, pose_ns, pose_yaw = _data(int(offset_ms * 1e6), seconds=20.0)
    shift, _ = horizontal_shifts(frames, step)
    est = estimate_offset(stamp_ns, shift, pose_ns, pose_yaw, step=step)
    assert abs(est.offset_ns / 1e6 - offset_ms) < 5.0
    assert 0 < est.sigma_ns / 1e6 < 2.0  # the quoted uncertainty is honest and informative
    assert abs(est.offset_ns / 1e6 - offset_ms) < 5 * est.sigma_ns / 1e6 + 0.5
    assert est.r2 > 0.95 and np.isclose(est.scale, FX, rtol=0.05)


def test_jpeg_roundtrip_and_no_motion_is_refused() -> None:
    rng = np.random.default_rng(2)
    img = _render(_panorama(2), 0.0, rng)
    ok, buf = cv2.imencode(".jpg", np.clip(img, 0, 255).astype(np.uint8))
    assert ok
    gray = decode_gray(buf.tobytes(), reduce=1)
    assert gray.shape == (64, 160) and np.abs(gray - img).mean() < 8
    stamp = np.arange(100, dtype=np.int64) * 33_333_333 + 300_000_000
    pose_ns = np.arange(0, 4_000_000_000, 10_000_000, dtype=np.int64)
    with pytest.raises(OffsetError, match="does not follow the pose yaw"):
        estimate_offset(stamp, rng.normal(0, 0.1, 99), pose_ns, _yaw(pose_ns * 1e-9))
