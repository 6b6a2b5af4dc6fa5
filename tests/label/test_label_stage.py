"""The labelling stage end to end on tiny runs written with the project's own writers."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from costmap_data.cli.main import app
from costmap_data.errors import LabelError
from costmap_data.geometry.camera import save_camera_info_yaml
from costmap_data.geometry.rig import default_rig, save_extrinsics
from costmap_data.geometry.rotations import pose_matrix
from costmap_data.label.config import LabelConfig
from costmap_data.label.dataset import LabeledShard
from costmap_data.label.label import LabelInputs, label
from costmap_data.shards import layout
from costmap_data.shards.reader import list_shards, open_shard
from costmap_data.track import builtin_track
from tests.label.fixtures import write_run

SMALL = (320, 256)


CENTRE = builtin_track().centerline(0.1)


def centreline_poses(n: int, offset: int = 0, shift: tuple[float, float] = (0.0, 0.0)) -> list[np.ndarray]:
    c = CENTRE
    idx = (offset + np.arange(n) * 17) % (len(c) - 1)
    out = []
    for i in idx:
        d = c[i + 1] - c[i]
        out.append(pose_matrix(np.array([c[i, 0] + shift[0], c[i, 1] + shift[1], 0.0]),
                               np.array([0.0, 0.0, np.arctan2(d[1], d[0])])))
    return out


def rig_files(folder: Path):
    """(camera model at SMALL, camera YAML, extrinsics YAML) of the default rig, written into ``folder``."""
    rig = default_rig()
    cam = rig.camera.scaled(*SMALL)
    cam_yaml, ext_yaml = folder / "camera.yaml", folder / "extrinsics.yaml"
    save_camera_info_yaml(cam, cam_yaml)
    save_extrinsics(rig, ext_yaml)
    return cam, cam_yaml, ext_yaml


@pytest.fixture()
def world(tmp_path: Path):
    cam, cam_yaml, ext_yaml = rig_files(tmp_path)
    data = tmp_path / "DATA"
    for k in range(3):
        usable = [i != 2 for i in range(6)]  # one frame per run marked unusable by sync
        write_run(data, f"run-{k}", centreline_poses(6, offset=300 * k), cam, usable=usable)
    return data, cam_yaml, ext_yaml


def config(**kw) -> LabelConfig:
    return LabelConfig(input_size=(160, 128), output_size=(80, 64), workers=1, norm_max_frames=50, **kw)


def test_label_writes_shards_and_manifest(world) -> None:
    data, cam_yaml, ext_yaml = world
    result = label(LabelInputs(data, None, cam_yaml, ext_yaml), config())
    assert result.labelled == {"run-0": 5, "run-1": 5, "run-2": 5}
    assert result.skipped_frames == {"run-0": 1, "run-1": 1, "run-2": 1}
    manifest = json.loads((data / "manifest.json").read_text())
    assert set(manifest["runs"]) == {"run-0", "run-1", "run-2"}
    assert manifest["schema_version"] == "1.1"
    train, val, test = (set(manifest["splits"][k]) for k in ("train", "val", "test"))
    # Three runs, default fractions: one run in each split, no run in two.
    assert len(train) == len(val) == len(test) == 1 and train | val | test == set(manifest["runs"])
    assert all(manifest["runs"][r]["split"] == k for k in ("train", "val", "test") for r in manifest["splits"][k])
    norm = manifest["normalization"]
    assert norm["channel_order"] == "bgr" and len(norm["mean"]) == 3 and all(s > 1 for s in norm["std"])
    assert norm["frames"] == 5  # train split only: one run of 5 frames
    shards = list_shards(data / "labeled" / "run-0", layout.SHARD)
    with open_shard(shards[0], "costmap-data/labeled") as shard:
        assert shard.frames == 5
        assert shard["topdown"].shape == (5, 128, 160) and shard["imageplane"].shape == (5, 64, 80)
        assert shard["img_H_map"].shape == (5, 3, 3)
        # The vehicle stands on the centreline: the top-down bottom-row centre is low cost, and track.
        td = shard["topdown"][:].astype(np.float32)
        assert np.all(td[:, 127, 79:81] < 0.2)
        assert shard["topdown_score_mask"].shape == (5, 128, 20) and "topdown_loss_mask" not in shard
        assert shard["imageplane_known"].shape == (5, 64, 10) and shard["imageplane_known"].attrs["width"] == 80
        assert shard.config["input_size"] == [160, 128] and "image" not in shard
    with LabeledShard.open(shards[0]) as typed:
        score = typed.score_masks("topdown", range(5))
        loss = np.stack([typed.loss_mask_row("topdown", i) for i in range(5)]).astype(bool)
        assert score.sum() > 0 and np.all(loss >= score) and loss.sum() > score.sum()
        # The image is the raw JPEG bytes, unchanged, read from the raw shards.
        with open_shard(list_shards(data / "raw" / "run-0", layout.FRAMES)[0]) as raw:
            assert typed.image_bytes(0) == raw.read("image", int(typed.shard["frame_index"][0]))


def test_repeated_label_is_a_no_op_and_resumes(world) -> None:
    data, cam_yaml, ext_yaml = world
    inputs = LabelInputs(data, None, cam_yaml, ext_yaml)
    label(inputs, config())
    before = {p: p.stat().st_mtime_ns for p in (data / "labeled").rglob("*.h5")}
    again = label(inputs, config())
    assert again.no_op
    assert before == {p: p.stat().st_mtime_ns for p in (data / "labeled").rglob("*.h5")}
    # A changed config relabels.
    changed = label(inputs, config(loss_band_px=4))
    assert not changed.no_op and sum(changed.labelled.values()) == 15


def test_survey_far_from_poses_is_refused_before_any_work(tmp_path: Path) -> None:
    cam, cam_yaml, ext_yaml = rig_files(tmp_path)
    data = tmp_path / "DATA"
    write_run(data, "elsewhere", centreline_poses(4, shift=(500.0, -300.0)), cam)
    with pytest.raises(LabelError, match="lie on the surveyed track"):
        label(LabelInputs(data, None, cam_yaml, ext_yaml), config())
    assert not (data / "labeled" / "elsewhere").exists()


def test_camera_of_the_wrong_size_is_refused(world, tmp_path: Path) -> None:
    data, _, ext_yaml = world
    wrong = tmp_path / "wrong.yaml"
    save_camera_info_yaml(default_rig().camera, wrong)  # 1280x1024, images are 320x256
    with pytest.raises(LabelError, match="1280x1024 but run 'run-0' has 320x256"):
        label(LabelInputs(data, None, wrong, ext_yaml), config())


def test_cli_label_and_show(world, tmp_path: Path) -> None:
    data, cam_yaml, ext_yaml = world
    runner = CliRunner()
    res = runner.invoke(app, ["label", str(data), "--homography", "--camera", str(cam_yaml), "--extrinsics",
                              str(ext_yaml), "--input-size", "160x128", "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "15 frames in 3 run(s)" in res.output
    res = runner.invoke(app, ["label", str(data), "--camera", str(cam_yaml), "--extrinsics", str(ext_yaml),
                              "--input-size", "160x128", "--workers", "1", "--json"])
    assert res.exit_code == 0 and "nothing to do" in res.stderr
    doc = json.loads(res.stdout)  # one JSON document on stdout
    assert doc["no_op"] is True and sorted(doc["up_to_date"]) == ["run-0", "run-1", "run-2"]
    res = runner.invoke(app, ["show", str(data), "--out", str(tmp_path / "sheets"), "--frames", "2"])
    assert res.exit_code == 0, res.output
    assert len(list((tmp_path / "sheets").glob("*.png"))) == 6
    res = runner.invoke(app, ["label", str(data), "--camera", str(tmp_path / "nope.yaml"), "--extrinsics",
                              str(ext_yaml)])
    assert res.exit_code == 2 and "--camera file not found" in res.output
    res = runner.invoke(app, ["label", str(data), "--camera", str(cam_yaml), "--extrinsics", str(ext_yaml),
                              "--input-size", "640by512"])
    assert res.exit_code == 2 and "WIDTHxHEIGHT" in res.output
    res = runner.invoke(app, ["label", str(data), "--camera", str(cam_yaml), "--extrinsics", str(ext_yaml),
                              "--input-size", "160x128", "--workers", "1", "--images", "copy"])
    assert res.exit_code == 0 and "15 frames in 3 run(s)" in res.output  # a changed config relabels
    with open_shard(list_shards(data / "labeled" / "run-1", layout.SHARD)[0]) as shard:
        assert shard.config["images"] == "copy" and shard.read("image", 0)[:2] == b"\xff\xd8"
    res = runner.invoke(app, ["label", str(data), "--camera", str(cam_yaml), "--extrinsics", str(ext_yaml),
                              "--images", "link"])
    assert res.exit_code == 2 and "images" in res.output and "reference" in res.output
