"""Labelling in chunks on several workers: the same shards for any worker count and chunking; exact statistics."""

from pathlib import Path

import numpy as np
import pytest

from costmap_data.label.config import LabelConfig
from costmap_data.label.label import LabelInputs, label
from costmap_data.label.manifest import channel_histograms, normalization_from_histograms, normalization_stats
from costmap_data.label.masks import loss_mask, loss_masks
from tests.executor.contents import shard_contents
from tests.label.fixtures import write_run
from tests.label.test_label_stage import centreline_poses, rig_files


def test_normalization_is_exact_against_brute_force_numpy() -> None:
    rng = np.random.default_rng(3)
    images = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for h, w in ((64, 80), (128, 160), (7, 5))]
    images.append(np.full((40, 50, 3), 255, np.uint8))  # saturated: large sums of squares
    got = normalization_stats(images)
    px = np.concatenate([im.reshape(-1, 3).astype(np.float64) for im in images])
    assert got["frames"] == 4
    np.testing.assert_allclose(got["mean"], px.mean(0), rtol=0, atol=1e-6)
    np.testing.assert_allclose(got["std"], px.std(0), rtol=0, atol=1e-6)
    hist = channel_histograms(images[1])
    assert hist.shape == (3, 256) and hist.dtype == np.int64 and (hist.sum(1) == 128 * 160).all()
    assert normalization_from_histograms(np.zeros((3, 256), np.int64), 0)["frames"] == 0


def test_batched_loss_masks_equal_the_per_frame_ones() -> None:
    rng = np.random.default_rng(0)
    scores = (rng.random((5, 32, 40)) > 0.97).astype(np.uint8)
    scores[2] = 0
    scores[3, -1, :] = 1  # track on the bottom row: its band must not reach the next frame
    scores[4, 0, :] = 1  # and on the top row of the last frame
    for band in (0, 1, 4, 10):
        want = np.stack([loss_mask(s, band) for s in scores])
        np.testing.assert_array_equal(loss_masks(scores, band), want)


def test_bit_parallel_loss_masks_equal_opencv_disk_dilation() -> None:
    """Random masks of many sizes (widths across 64-bit word edges, bands wider than the frame) and bands."""
    rng = np.random.default_rng(1)
    for _ in range(60):
        n, h, w = int(rng.integers(1, 9)), int(rng.integers(1, 90)), int(rng.integers(1, 200))
        band = int(rng.integers(1, 70))
        scores = (rng.random((n, h, w)) < rng.uniform(0.0, 0.05)).astype(np.uint8)
        scores[0, rng.integers(h), rng.integers(w)] = 1
        want = np.stack([loss_mask(s, band) for s in scores])
        got = loss_masks(scores, band)
        assert got.dtype == np.uint8 and got.flags.c_contiguous
        np.testing.assert_array_equal(got, want)


@pytest.fixture()
def two_runs(tmp_path: Path):
    cam, cam_yaml, ext_yaml = rig_files(tmp_path)
    data = tmp_path / "DATA"
    for k in range(2):
        write_run(data, f"run-{k}", centreline_poses(7, offset=300 * k), cam, usable=[i != 3 for i in range(7)])
    return data, cam_yaml, ext_yaml


def _label_copy(src: Path, dst: Path, cam: Path, ext: Path, **kw) -> dict:
    """Label a copy of ``src`` in ``dst``; the shards' contents with the inputs' paths (which name ``dst``) left out."""
    import json
    import shutil

    shutil.copytree(src, dst)
    cfg = LabelConfig(input_size=(160, 128), output_size=(80, 64), norm_max_frames=50, **kw)
    label(LabelInputs(dst, None, cam, ext), cfg)
    contents = shard_contents(dst / "labeled")
    for entry in contents.values():
        entry["attrs"]["inputs"] = [(r["blake3"], r["size"]) for r in json.loads(entry["attrs"]["inputs"])]
    return contents


def _concatenated(contents: dict) -> dict:
    """run -> dataset -> the bytes of all its shards in order (independent of how frames fall into shards)."""
    out: dict = {}
    for rel in sorted(contents):
        run = rel.split("/")[0]
        for name, (_, raw) in contents[rel]["datasets"].items():
            out.setdefault(run, {}).setdefault(name, b"")
            out[run][name] += raw
    return out


def test_any_worker_count_writes_the_same_shards(two_runs, tmp_path: Path) -> None:
    data, cam, ext = two_runs
    one = _label_copy(data, tmp_path / "w1", cam, ext, workers=1, chunk_frames=2)
    two = _label_copy(data, tmp_path / "w2", cam, ext, workers=2, chunk_frames=2)
    assert sorted(one) == [f"run-{k}/shard-{i:05d}.h5" for k in range(2) for i in range(3)]
    for rel in one:  # every attribute but the write time, every dataset with its digest
        assert one[rel] == two[rel], (rel, _diff(one[rel], two[rel]))
    assert one["run-0/shard-00001.h5"]["attrs"]["frame_offset"] == 2
    assert one["run-0/shard-00002.h5"]["attrs"]["set_frames"] == 6
    whole = _label_copy(data, tmp_path / "whole", cam, ext, workers=1, chunk_frames=512)
    assert sorted(whole) == ["run-0/shard-00000.h5", "run-1/shard-00000.h5"]
    assert _concatenated(whole) == _concatenated(one)  # chunking changes the files, not the frames


def _diff(a: dict, b: dict) -> list:
    return [k for k in a["attrs"] if a["attrs"][k] != b["attrs"].get(k)]
