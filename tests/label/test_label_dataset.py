"""The typed reader of labelled shards on the session's tiny labelled data."""

import json
from pathlib import Path

import numpy as np
import pytest

from costmap_data.geometry.rotations import pose_matrix
from costmap_data.label.dataset import (
    LabeledShard,
    loss_mask_column,
    open_labeled,
    read_frame,
    score_mask_column,
    split_frames,
)
from costmap_data.label.manifest import read_manifest


def test_split_frames_follow_the_manifest(tiny_labelled: Path) -> None:
    manifest = read_manifest(tiny_labelled)
    raw = json.loads((tiny_labelled / "manifest.json").read_text())
    for split, runs in raw["splits"].items():
        refs = split_frames(manifest, split)
        assert [r.run for r in refs] == [run for run in runs for _ in range(raw["runs"][run]["frames"])]
    assert split_frames(manifest, "nonexistent") == []


def test_shard_attrs_rows_and_frames(tiny_labelled: Path) -> None:
    ref = split_frames(read_manifest(tiny_labelled), "train")[3]
    with open_labeled(ref.path) as shard:
        a = shard.attrs
        assert a.run == ref.run and a.input_size == (640, 512) and a.output_size == (160, 128)
        assert a.td_size == (160, 128) and a.td_resolution == pytest.approx(0.1)
        assert a.camera_K is not None and a.camera_K.shape == (3, 3) and a.base_T_camera.shape == (4, 4)
        assert a.topdown_grid().height == 128 and a.input_camera().width == 640
        i = ref.index
        raw = shard.shard
        assert np.array_equal(shard.pose(i), pose_matrix(raw["position"][i], raw["quaternion"][i]))
        assert np.array_equal(shard.score_mask_row("topdown", i), raw["topdown_score_mask"][i])
        assert shard.targets("imageplane", [i, i]).dtype == np.float32
        assert shard.score_masks("topdown", [i]).dtype == bool
        assert shard.image_bytes(i) == shard.encoded_image(i).tobytes()
        frame = shard.frame(i)
    again = read_frame(ref)
    assert again.run == ref.run and np.array_equal(again.topdown, frame.topdown)
    assert np.array_equal(frame.target("imageplane"), frame.imageplane)
    assert score_mask_column("topdown") == "topdown_score_mask" and loss_mask_column("imageplane") == \
        "imageplane_loss_mask"
    with pytest.raises(ValueError, match="unknown target"):
        score_mask_column("sideways")
    with LabeledShard.open(ref.path) as shard:
        shard.require("topdown", (128, 160))
