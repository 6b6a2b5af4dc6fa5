"""CostMap: AutoRally's binary .npz format exactly, track_data.txt, bilinear sampling and the outside value."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from costmap_data.track import OUTSIDE_COST, CostMap, TrackFileError


def ramp_map() -> CostMap:
    """x in [-1, 1], y in [2, 3.5] at 10 px/m: 15 rows x 20 cols, value = col + 100 * row."""
    rows, cols = np.mgrid[0:15, 0:20]
    return CostMap((-1.0, 1.0), (2.0, 3.5), 10.0, (cols + 100.0 * rows).astype(np.float32))


def test_npz_is_autorally_binary_format(tmp_path: Path) -> None:
    cm = ramp_map()
    path = tmp_path / "map.npz"
    cm.save_npz(path)
    with np.load(path, allow_pickle=False) as data:
        assert sorted(data.files) == sorted(
            ["xBounds", "yBounds", "pixelsPerMeter", "channel0", "channel1", "channel2", "channel3"]
        )
        for key in data.files:
            assert data[key].dtype == np.float32 and data[key].ndim == 1
        xb, yb, ppm = data["xBounds"], data["yBounds"], data["pixelsPerMeter"]
        assert xb.shape == (2,) and yb.shape == (2,) and ppm.shape == (1,)
        # AutoRally's C++: width = int((x_max - x_min) * ppm) in float32; index = row * width + col
        width = int(np.float32(xb[1] - xb[0]) * ppm[0])
        height = int(np.float32(yb[1] - yb[0]) * ppm[0])
        assert (height, width) == (15, 20)
        ch0 = data["channel0"]
        assert ch0.size == 300 and ch0[3 * width + 7] == 307.0  # row 3 (y), column 7 (x)
        assert np.all(data["channel1"] == 0)
    back = CostMap.from_npz(path)
    assert back.shape == (15, 20) and np.array_equal(back.channel0, cm.channel0)
    assert back.x_bounds[0] == pytest.approx(-1.0) and back.y_bounds[1] == pytest.approx(3.5, abs=1e-5)
    assert back.pixels_per_meter == 10.0


def test_float32_bounds_truncate_to_the_right_size(tmp_path: Path) -> None:
    # (x_max - x_min) * ppm in float32 can fall a hair below the integer; the writer nudges x_max so it does not.
    cm = CostMap((-20.05, 14.95), (-0.35, 0.35), 20.0, np.zeros((14, 700), np.float32))
    arrays = cm.npz_arrays()
    xb, ppm = arrays["xBounds"], arrays["pixelsPerMeter"]
    assert int(np.float32(xb[1] - xb[0]) * ppm[0]) == 700


def test_sample_bilinear_edges_and_outside() -> None:
    cm = ramp_map()
    xs, ys = cm.pixel_centers()
    assert xs[0] == pytest.approx(-0.95) and ys[0] == pytest.approx(2.05)
    # pixel centres give the pixel values; half way between centres is the mean
    assert cm.sample(xs[7], ys[3]) == pytest.approx(307.0)
    assert cm.sample(0.5 * (xs[7] + xs[8]), 0.5 * (ys[3] + ys[4])) == pytest.approx(357.5)
    # half-pixel border inside the bounds: edge value; outside the bounds: the outside value
    assert cm.sample(-0.999, 2.001) == pytest.approx(0.0)
    out = cm.sample(np.array([[-1.01, 0.0], [0.0, np.nan]]), np.array([[2.5, 3.51], [2.5, 2.5]]))
    assert out.shape == (2, 2) and out.dtype == np.float32
    assert out[0, 0] == OUTSIDE_COST and out[0, 1] == OUTSIDE_COST and out[1, 1] == OUTSIDE_COST
    assert OUTSIDE_COST >= 1.0 and np.isfinite(out[1, 0])


def test_track_data_txt_round_trip_and_orientation(tmp_path: Path) -> None:
    cm = ramp_map()
    path = tmp_path / "track_data.txt"
    cm.save_track_data_txt(path)
    header = path.read_text().split()[:5]
    assert [float(v) for v in header] == [-1.0, 1.0, 2.0, 3.5, 10.0]
    back = CostMap.from_track_data_txt(path)
    assert np.array_equal(back.channel0, cm.channel0)
    assert back.sample(-0.95 + 0.1 * 7, 2.05 + 0.1 * 3) == pytest.approx(307.0)


def test_track_data_txt_errors(tmp_path: Path) -> None:
    bad = tmp_path / "short.txt"
    bad.write_text("-1 1 0 1 10 " + " ".join(["0.5"] * 199))
    with pytest.raises(TrackFileError, match="needs 10 x 20 = 200 values, found 199"):
        CostMap.from_track_data_txt(bad)
    words = tmp_path / "words.txt"
    words.write_text("hello world")
    with pytest.raises(TrackFileError, match="not an AutoRally track_data text file"):
        CostMap.from_track_data_txt(words)
    with pytest.raises(TrackFileError, match="not found"):
        CostMap.from_track_data_txt(tmp_path / "nope.txt")


def test_npz_errors(tmp_path: Path) -> None:
    missing = tmp_path / "missing.npz"
    np.savez(missing, xBounds=np.float32([0, 1]), yBounds=np.float32([0, 1]))
    with pytest.raises(TrackFileError, match=r"lacks key\(s\) \['pixelsPerMeter', 'channel0'\]"):
        CostMap.from_npz(missing)
    wrong = tmp_path / "wrong.npz"
    np.savez(
        wrong, xBounds=np.float32([0, 1]), yBounds=np.float32([0, 1]), pixelsPerMeter=np.float32([10]),
        channel0=np.zeros(99, np.float32),
    )
    with pytest.raises(TrackFileError, match="channel0 has 99 values; .* need 10 x 10 = 100"):
        CostMap.from_npz(wrong)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip")
    with pytest.raises(TrackFileError, match="not a readable .npz"):
        CostMap.from_npz(garbage)
    with pytest.raises(TrackFileError, match=r"shape \(3, 3\) but bounds"):
        CostMap((0.0, 1.0), (0.0, 1.0), 10.0, np.zeros((3, 3)))


def test_sample_matches_scipy_bilinear_reference() -> None:
    from scipy import ndimage

    rng = np.random.default_rng(3)
    img = rng.uniform(0.0, 2.5, size=(37, 53)).astype(np.float32)
    cm = CostMap((-3.0, 2.3), (10.0, 13.7), 10.0, img)
    x = rng.uniform(-3.0, 2.3, 5000)
    y = rng.uniform(10.0, 13.7, 5000)
    col, row = cm.to_pixel(x, y)
    ref = ndimage.map_coordinates(img.astype(np.float64), [row, col], order=1, mode="nearest", prefilter=False)
    assert np.abs(cm.sample(x, y) - ref).max() < 1e-5
