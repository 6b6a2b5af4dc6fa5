"""The ``full`` image check: garbage blocks at full resolution (:mod:`costmap_data.bags.jpegblocks`) drop damage
that decodes without a complaint and that the ``decode`` check keeps, while clean textured frames are kept."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import simplejpeg
from typer.testing import CliRunner

from costmap_data.bags.images import FrameError, inspect_compressed
from costmap_data.bags.jpegblocks import RANK, RATIO, THRESHOLD, block_activity, garbage_block
from costmap_data.cli.main import app
from tests.bags.bagfixtures import CAMERA, make_log
from tests.bags.test_jpegcheck import scene, verdicts
from tests.reliability.damage import clean_decoding_damage

SEEDS = {25: (12, 22, 259.4), 31: (13, 22, 138.3)}  # seed -> the garbage block (row, column) and its activity


def test_block_activity_counts_pairs_inside_each_block_only() -> None:
    y = np.zeros((16, 24), np.uint8)
    y[:8, 8:16] = 255  # a block of one value beside blocks of another: only pairs across boundaries differ
    y[8:, :8] = np.where(np.arange(8) % 2, 200, 0).astype(np.uint8)[None, :]  # columns alternate 0 / 200
    y[8:, 16:] = np.where(np.arange(8) % 2, 100, 0).astype(np.uint8)[:, None]  # rows alternate 0 / 100
    act = block_activity(np.vstack([y, np.zeros((5, 24), np.uint8)]))  # a partial block row is left out
    assert act.shape == (2, 3)
    np.testing.assert_allclose(act, [[0, 0, 0], [200, 0, 100]], atol=0.6)


def _damaged(seed: int) -> bytes:
    return clean_decoding_damage(scene(5), seed, min_offset=0)


@pytest.mark.parametrize("seed", sorted(SEEDS))
def test_garbage_that_decodes_cleanly_is_dropped_by_full_and_kept_by_decode(seed: int) -> None:
    bad = _damaged(seed)
    assert inspect_compressed(bad).dc is not None  # the strict 1/8-scale decode and the header checks pass
    frames = [scene(t) for t in range(10)]
    frames[5] = bad
    assert verdicts(frames) == [None] * 10  # and the neighbour test keeps it: decode keeps the frame
    with pytest.raises(FrameError) as err:
        inspect_compressed(bad, full=True)
    row, col, value = SEEDS[seed]
    assert err.value.reason == "corrupt_image" and err.value.warn
    assert f"block (row {row}, column {col})" in err.value.detail and f"activity {value:.0f}" in err.value.detail
    clean = simplejpeg.decode_jpeg(scene(5), "GRAY")[..., 0]
    assert block_activity(clean).max() < 30 and garbage_block(clean) is None  # the undamaged frame is smooth


def test_a_clean_textured_frame_over_the_threshold_is_kept() -> None:
    rng = np.random.default_rng(0)
    tex = np.clip(128 + rng.normal(0, 80, (64, 96, 3)), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", tex, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    act = block_activity(simplejpeg.decode_jpeg(buf.tobytes(), "GRAY")[..., 0])
    top = np.sort(act.ravel())[::-1]
    assert top[0] > THRESHOLD and top[0] < RATIO * top[RANK - 1]  # busy everywhere, not one garbage patch
    info = inspect_compressed(buf.tobytes(), full=True)
    assert (info.width, info.height) == (96, 64) and info.dc is not None


def test_extract_image_check_full_through_the_cli(tmp_path: Path) -> None:
    frames = [scene(t) for t in range(6)]
    frames[3] = _damaged(25)
    make_log(tmp_path / "bags", "ros1", n_frames=6, corrupt_index=9, images=frames)
    runner = CliRunner()
    reports = {}
    for check in ("decode", "full"):
        out = tmp_path / check
        res = runner.invoke(app, ["extract", str(tmp_path / "bags"), "--out", str(out), "--image-check", check])
        assert res.exit_code == 0, res.output
        run_dir = out / "raw" / "run1"
        assert json.loads((run_dir / "stage.json").read_text())["config"]["image_check"] == check
        reports[check] = json.loads((run_dir / "extract_report.json").read_text())
    assert reports["decode"]["topics"][CAMERA]["extracted"] == 6  # decode keeps the garbage frame
    cam = reports["full"]["topics"][CAMERA]
    assert (cam["extracted"], cam["dropped"], cam["reasons"]) == (5, 1, {"corrupt_image": 1})
    notes = [w for w in reports["full"]["warnings"] if w.startswith(f"{CAMERA}: frame ")]  # one per frame
    assert len(notes) == 1 and notes[0].startswith(f"{CAMERA}: frame 3 (stamp 1700000000150000000 ns) dropped")
    assert "block (row 12, column 22) at full resolution holds garbage" in notes[0]
    res = runner.invoke(app, ["extract", str(tmp_path / "bags"), "--out", str(tmp_path / "x"), "--image-check",
                              "fast"])
    assert res.exit_code == 2 and "Input should be 'decode', 'full' or 'header'" in res.output
