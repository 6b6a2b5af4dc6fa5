"""The typed reader of labelled shards on the session's tiny labelled data."""

import json
from pathlib import Path

import numpy as np
import pytest

from costmap_data.errors import InputError
from costmap_data.geometry.rotations import pose_matrix
from costmap_data.label.dataset import (
    LabeledShard,
    known_column,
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
        packed = raw["topdown_score_mask"][i]  # (128, 20): 160 pixels a row, 8 to a byte, pixel c = bit c % 8
        assert packed.shape == (128, 20) and raw["topdown_score_mask"].attrs["width"] == 160
        bits = (packed[:, np.arange(160) // 8] >> (np.arange(160) % 8)) & 1
        assert np.array_equal(shard.score_mask_row("topdown", i), bits) and bits.any()
        assert shard.targets("imageplane", [i, i]).dtype == np.float32
        assert shard.score_masks("topdown", [i]).dtype == bool
        assert shard.image_bytes(i) == shard.encoded_image(i).tobytes()
        frame = shard.frame(i)
    again = read_frame(ref)
    assert again.run == ref.run and np.array_equal(again.topdown, frame.topdown)
    assert np.array_equal(frame.target("imageplane"), frame.imageplane)
    assert score_mask_column("topdown") == "topdown_score_mask" and known_column("imageplane") == \
        "imageplane_known"
    with pytest.raises(ValueError, match="unknown target"):
        score_mask_column("sideways")
    with LabeledShard.open(ref.path) as shard:
        shard.require("topdown", (128, 160))


def test_masks_and_images_read_back_as_labelled(tiny_labelled: Path) -> None:
    """The loss mask the reader derives is the score mask dilated by the config's band, computed again here from
    the builder's float32 targets at the frame's pose; the image is the raw shard's frame at ``frame_index``."""
    from costmap_data.geometry.camera import load_camera_info_yaml
    from costmap_data.geometry.rig import default_rig
    from costmap_data.label.config import LabelConfig
    from costmap_data.label.masks import loss_mask, score_mask
    from costmap_data.label.targets import TargetBuilder
    from costmap_data.shards.reader import list_shards, open_shard
    from costmap_data.track import load_survey

    ref = split_frames(read_manifest(tiny_labelled), "train")[5]
    rig = default_rig()
    rig = type(rig)(camera=load_camera_info_yaml(tiny_labelled.parent / "camera.yaml"),
                    base_T_camera=rig.base_T_camera)
    with open_labeled(ref.path) as shard:
        cfg = LabelConfig(**shard.shard.config)
        assert shard.loss_band_px == cfg.loss_band_px == 10
        t = TargetBuilder(rig, load_survey(None).costmap, cfg).build(shard.pose(ref.index))
        for name, values, known in (("topdown", t.topdown, t.topdown_known),
                                    ("imageplane", t.imageplane, t.imageplane_known)):
            score = score_mask(values, known)
            assert np.array_equal(shard.score_mask_row(name, ref.index), score)
            assert np.array_equal(shard.known_masks(name, [ref.index])[0], known.astype(bool))
            lm = shard.loss_mask_row(name, ref.index)
            assert np.array_equal(lm, loss_mask(score, 10)) and lm.sum() > score.sum() > 0
            pair = shard.masks_row(name, ref.index)
            assert np.array_equal(pair[0], lm) and np.array_equal(pair[1], score)
        assert "image" not in shard.shard and "topdown_loss_mask" not in shard.shard
        assert shard.shard.attrs["raw_frames"] == f"../../raw/{ref.run}"
        frame_index = int(shard.shard["frame_index"][ref.index])
        with open_shard(list_shards(tiny_labelled / "raw" / ref.run, "frames-{index:05d}.h5")[0]) as raw:
            assert shard.image_bytes(ref.index) == raw.read("image", frame_index)
            assert shard.shard.attrs["raw_set_id"] == raw.attrs["set_id"]


def test_referenced_images_of_another_extract_are_refused(tiny_labelled: Path, tmp_path: Path) -> None:
    import shutil

    import h5py

    from costmap_data.shards.validate import validate_shard

    ref = split_frames(read_manifest(tiny_labelled), "train")[0]
    data = tmp_path / "DATA"
    shutil.copytree(tiny_labelled, data)
    path = data / ref.path.relative_to(tiny_labelled)
    raw = sorted((data / "raw" / ref.run).glob("frames-*.h5"))[0]
    assert validate_shard(path) == []
    with h5py.File(raw, "r+") as h5:
        h5.attrs["set_id"] = "0" * 32  # as if the run was extracted again
    with open_labeled(path) as shard:
        with pytest.raises(InputError, match="not the raw set .* it was labelled from") as err:
            shard.image_bytes(0)
        assert "--images copy" in str(err.value.hint) and shard.target_row("topdown", 0).shape == (128, 160)
    (problem,) = [p for p in validate_shard(path) if "raw_set_id" in p]
    assert problem.startswith(f"{path}: raw_set_id: ") and f"not {'0' * 32}" not in problem and "0" * 32 in problem
    shutil.rmtree(data / "raw")
    with open_labeled(path) as shard, pytest.raises(InputError, match="no raw frames"):
        shard.require("topdown")
    assert any("raw_frames: no raw frames in" in p for p in validate_shard(path))


def test_images_copy_gives_the_same_frames(tiny_labelled: Path, tmp_path: Path) -> None:
    """``images: copy`` stores the same bytes the reference mode reads; the rest of the shard is the same."""
    import shutil

    from costmap_data.label.config import ImageStorage, LabelConfig
    from costmap_data.label.label import LabelInputs, label

    data = tmp_path / "DATA"
    shutil.copytree(tiny_labelled, data, ignore=shutil.ignore_patterns("labeled", "manifest.json"))
    root = tiny_labelled.parent
    label(LabelInputs(data, None, root / "camera.yaml", root / "extrinsics.yaml"),
          LabelConfig(workers=1, norm_max_frames=20, images=ImageStorage.copy))
    ref = split_frames(read_manifest(tiny_labelled), "val")[0]
    with open_labeled(ref.path) as a, open_labeled(data / ref.path.relative_to(tiny_labelled)) as b:
        assert "image" in b.shard and "image" not in a.shard
        assert b.images_bytes(range(b.frames)) == a.images_bytes(range(a.frames))
        assert np.array_equal(b.targets("topdown", range(b.frames)), a.targets("topdown", range(a.frames)))
    shutil.rmtree(data / "raw")
    with open_labeled(data / ref.path.relative_to(tiny_labelled)) as b:
        b.require("imageplane", (128, 160))  # a copy needs no raw shards
        assert len(b.image_bytes(1)) > 1000
