"""Mirror-image augmentation: the image reflected about the principal point, the targets mirrored with it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from costmap_data.errors import ConfigError, InputError
from costmap_data.train.config import TrainConfig
from costmap_data.train.data import LabeledDataset
from costmap_data.train.loop import train
from tests.train.conftest import make_labeled_data

INPUT = (160, 128)


def _data(root: Path, cx: float | None) -> Path:
    attrs = {} if cx is None else {"camera_K": np.array([[400.0, 0.0, cx], [0.0, 400.0, 250.0], [0.0, 0.0, 1.0]])}
    return make_labeled_data(root, {"a": ("train", 12), "v": ("val", 2), "t": ("test", 2)}, attrs=attrs)


def _pair(data: Path, target: str, key: tuple[int, int]) -> tuple[dict, dict]:
    kw = {"augment": True, "wb_sigma": 0.0}
    plain = LabeledDataset(data, "train", target, INPUT, **kw)[key]
    mirrored = LabeledDataset(data, "train", target, INPUT, flip=1.0, **kw)[key]
    return plain, mirrored


@pytest.mark.parametrize("target", ["topdown", "imageplane"])
def test_a_centred_principal_point_mirrors_image_and_targets_exactly(tmp_path: Path, target: str) -> None:
    data = _data(tmp_path, cx=319.5)  # 640-px pixel centres: the image's middle, 79.5 at the 160-px input
    plain, mirrored = _pair(data, target, (3, 7))
    for name in ("image", "target", "loss_mask", "score_mask"):
        np.testing.assert_allclose(mirrored[name].numpy(), plain[name].flip(-1).numpy(), atol=1e-5)
    assert not torch.equal(mirrored["target"], plain["target"])  # the fixture's band is off-centre


def test_an_off_centre_principal_point_is_the_mirror_axis(tmp_path: Path) -> None:
    data = _data(tmp_path, cx=323.5)  # (323.5 + 0.5) / 4 - 0.5 = 80.5 at the input: u -> 161 - u
    plain, mirrored = _pair(data, "topdown", (5, 1))
    img, ref = mirrored["image"].numpy(), plain["image"].numpy()
    for u in (2, 40, 80, 159):
        np.testing.assert_allclose(img[:, :, u], ref[:, :, 161 - u], atol=1e-5)
    np.testing.assert_allclose(img[:, :, 0], ref[:, :, 159], atol=1e-5)  # beyond the edge: the edge repeated
    # the top-down grid is mirrored about the vehicle's axis whatever the camera's principal point
    np.testing.assert_array_equal(mirrored["target"].numpy(), plain["target"].flip(-1).numpy())


def test_flip_is_drawn_per_key_and_reproducible(tmp_path: Path) -> None:
    data = _data(tmp_path, cx=319.5)
    ds = LabeledDataset(data, "train", "topdown", INPUT, augment=True, flip=0.5)
    plain = LabeledDataset(data, "train", "topdown", INPUT)
    flipped = []
    for seed in range(40):
        item = ds[(seed % 12, seed)]
        again = ds[(seed % 12, seed)]
        assert torch.equal(item["image"], again["image"])
        flipped.append(torch.equal(item["target"], plain[seed % 12]["target"].flip(-1)))
    assert 10 <= sum(flipped) <= 30
    val = LabeledDataset(data, "val", "topdown", INPUT, flip=1.0)  # never augmented: val and test stay as logged
    assert torch.equal(val[0]["target"], LabeledDataset(data, "val", "topdown", INPUT)[0]["target"])


def test_flip_without_a_calibration_is_refused_with_the_shard_named(tmp_path: Path) -> None:
    data = _data(tmp_path, cx=None)
    with pytest.raises(InputError, match="flip augmentation needs the camera calibration") as err:
        LabeledDataset(data, "train", "topdown", INPUT, augment=True, flip=0.5)
    assert "shard-00000.h5" in str(err.value)


def test_ground_warp_trains_on_a_labelled_run_and_refuses_the_image_plane(tiny_labelled: Path, tmp_path: Path,
                                                                          one_torch_thread: None) -> None:
    from costmap_data.inference import Predictor

    cfg = TrainConfig(target="topdown", preset="tiny", iterations=2, batch_size=2, workers=0, warmup=0, val_every=2,
                      tensorboard=False, ground_warp=True, flip=0.5)
    train(tiny_labelled, tmp_path / "td", cfg)
    predictor = Predictor.load(tmp_path / "td")
    assert predictor.model.cfg.ground is not None and predictor.model.cfg.ground.image_size == (640, 512)
    assert predictor.predict(np.zeros((1, 256, 320, 3), np.uint8)).shape == (1, 128, 160)
    with pytest.raises(ConfigError, match="top-down target only"):
        train(tiny_labelled, tmp_path / "ip", cfg.model_copy(update={"target": "imageplane"}))
