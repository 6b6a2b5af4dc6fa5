"""Dataset over labelled shards: shapes, decode sizes, normalisation, augmentation, fork safety."""

from __future__ import annotations

import json
import os
import pickle
import shutil
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, Dataset

from costmap_data.errors import InputError
from costmap_data.imaging import decode_image, image_size
from costmap_data.label.manifest import read_manifest
from costmap_data.train.data import LabeledDataset, white_balance_gains


def _open_hdf5() -> int:
    return int(h5py.h5f.get_obj_count(h5py.h5f.OBJ_ALL, h5py.h5f.OBJ_FILE))


def _raw_bgr(ds: LabeledDataset, index: int) -> np.ndarray:
    return decode_image(ds.read_raw(index)["image"], ds.input_size).astype(np.float32)


def _denorm(ds: LabeledDataset, image: torch.Tensor) -> np.ndarray:
    return image.numpy().transpose(1, 2, 0) * np.asarray(ds.norm.std, np.float32) + np.asarray(ds.norm.mean)


@pytest.mark.parametrize("target", ["topdown", "imageplane"])
def test_items_have_the_contract_shapes(labeled_data: Path, target: str) -> None:
    ds = LabeledDataset(labeled_data, "train", target, (160, 128))
    test = LabeledDataset(labeled_data, "test", target, (160, 128))
    val = LabeledDataset(labeled_data, "val", target, (160, 128))
    assert (len(ds), len(val), len(test)) == (40, 6, 12)
    item = ds[17]
    assert item["image"].shape == (3, 128, 160) and item["image"].dtype == torch.float32
    for key in ("target", "loss_mask", "score_mask"):
        assert item[key].shape == (1, 128, 160) and item[key].dtype == torch.float32
    assert set(item["loss_mask"].unique().tolist()) <= {0.0, 1.0}
    assert float(item["target"].min()) >= 0 and float(item["target"].max()) <= 1
    # score pixels (track) lie inside the loss mask (track + 10-px band)
    assert bool((item["loss_mask"] >= item["score_mask"]).all())
    path, row = ds.locate(17)
    assert (path.parent.name, row) == ("run_a", 7)  # run_a holds shards of 10, 10, 4 frames
    ds.close()
    test.close()


def test_reduced_decode_where_it_fits_else_area_resize(labeled_data: Path) -> None:
    ds = LabeledDataset(labeled_data, "train", "topdown", (160, 128))
    data = ds.read_raw(0)["image"]
    ds.close()
    assert image_size(data) == (320, 256)
    buf = np.frombuffer(data, np.uint8)
    full = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    assert np.array_equal(decode_image(data, (160, 128)), cv2.imdecode(buf, cv2.IMREAD_REDUCED_COLOR_2))
    assert np.array_equal(decode_image(data, (80, 64)), cv2.imdecode(buf, cv2.IMREAD_REDUCED_COLOR_4))
    assert np.array_equal(decode_image(data, (320, 256)), full)
    odd = cv2.resize(full, (100, 80), interpolation=cv2.INTER_AREA)
    assert np.array_equal(decode_image(data, (100, 80)), odd)
    ok, png = cv2.imencode(".png", full[:50, :70])
    assert ok and image_size(png.tobytes()) == (70, 50)
    with pytest.raises(ValueError, match="could not be decoded"):
        decode_image(b"not an image", (80, 64))


def test_normalisation_uses_the_manifest_statistics(labeled_data: Path) -> None:
    ds = LabeledDataset(labeled_data, "train", "topdown", (160, 128))
    norm = json.loads((labeled_data / "manifest.json").read_text())["normalization"]
    assert ds.norm.mean == pytest.approx(norm["mean"]) and ds.norm.std == pytest.approx(norm["std"])
    item = ds[3]
    assert np.allclose(_denorm(ds, item["image"]), _raw_bgr(ds, 3), atol=1e-3)  # no augmentation
    stack = torch.stack([ds[i]["image"] for i in range(0, 40, 4)])
    # the manifest's statistics are of the full-size images; the reduced decode keeps them within a few %
    assert stack.mean(dim=(0, 2, 3)).abs().max() < 0.1
    assert (stack.std(dim=(0, 2, 3)) - 1).abs().max() < 0.15
    ds.close()


def test_white_balance_augmentation_stays_within_the_paper_range(labeled_data: Path) -> None:
    gains = np.stack([white_balance_gains(np.random.default_rng(s), 0.05, 0.1) for s in range(2000)])
    assert gains.min() >= 0.9 and gains.max() <= 1.1
    assert abs(gains.mean() - 1) < 0.01 and 0.035 < gains.std() < 0.05  # N(1, 0.05), lightly clipped
    aug = LabeledDataset(labeled_data, "train", "topdown", (160, 128), augment=True)
    raw = _raw_bgr(aug, 5)
    a = _denorm(aug, aug[(5, 123)]["image"])
    assert np.allclose(a, _denorm(aug, aug[(5, 123)]["image"]))  # same key -> same augmentation
    unclipped = raw.max(-1) < 220
    ratio = a[unclipped] / np.maximum(raw[unclipped], 1.0)
    per_channel = np.median(ratio, axis=0)
    assert np.allclose(per_channel, white_balance_gains(np.random.default_rng(123), 0.05, 0.1), atol=1e-3)
    assert not np.allclose(a, _denorm(aug, aug[(5, 124)]["image"]))  # another seed -> other gains
    assert a.min() >= -1e-3 and a.max() <= 255 + 1e-3
    assert np.array_equal(aug[(5, 1)]["target"], aug[5]["target"])  # targets are never augmented
    aug.close()


class _Probe(Dataset[dict[str, object]]):
    """Reports, per item, which process read it and how many shard handles it held before reading."""

    def __init__(self, ds: LabeledDataset) -> None:
        self.ds = ds

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, i: int) -> dict[str, object]:
        before = self.ds.open_handles()
        item = self.ds[i]
        return {"pid": os.getpid(), "before": before, "image": item["image"]}


def test_no_hdf5_handle_crosses_a_fork(labeled_data: Path) -> None:
    assert _open_hdf5() == 0
    ds = LabeledDataset(labeled_data, "train", "topdown", (80, 64))
    assert ds.open_handles() == 0 and _open_hdf5() == 0  # construction opened and closed every shard
    clone = pickle.loads(pickle.dumps(ds))  # noqa: S301 - our own object, as a spawn worker receives it
    assert clone.open_handles() == 0
    first = ds[0]["image"]  # the parent now holds one open shard
    assert ds.open_handles() == 1 and _open_hdf5() == 1
    assert pickle.loads(pickle.dumps(ds)).open_handles() == 0  # noqa: S301 - our own object
    loader = DataLoader(_Probe(ds), batch_size=None, sampler=[0, 1, 12, 30, 31, 39], num_workers=2,
                        multiprocessing_context="fork")
    items = list(loader)
    workers = {int(it["pid"]) for it in items}  # type: ignore[call-overload]
    assert os.getpid() not in workers and len(workers) == 2
    firsts = {}
    for it in items:
        firsts.setdefault(it["pid"], it)
    # the first read in each worker found no inherited handle: it opened its own
    assert all(it["before"] == 0 for it in firsts.values())
    assert torch.equal(items[0]["image"], first)  # type: ignore[arg-type]
    assert torch.equal(items[3]["image"], ds[30]["image"])  # type: ignore[arg-type]
    assert ds.open_handles() == 2  # the parent's own handles are untouched by the workers
    ds.close()
    assert _open_hdf5() == 0


def test_manifest_and_shard_problems_are_clear(labeled_data: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="data folder not found"):
        read_manifest(tmp_path / "nope")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "manifest.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        read_manifest(bad)
    (bad / "manifest.json").write_text(json.dumps({"schema": "something/else"}))
    with pytest.raises(InputError, match="not a costmap-data manifest"):
        read_manifest(bad)
    copy = tmp_path / "copy"
    shutil.copytree(labeled_data, copy)
    (copy / "labeled" / "run_b" / "shard-00001.h5").unlink()
    with pytest.raises(InputError, match="shard not found"):
        LabeledDataset(copy, "train", "topdown", (80, 64))


def test_decoded_frame_cache_is_bounded_and_gives_identical_items(labeled_data: Path) -> None:
    plain = LabeledDataset(labeled_data, "train", "topdown", (160, 128), augment=True)
    per_frame = 160 * 128 * 3 + 128 * 160 * (2 + 1 + 1)  # uint8 image, float16 target, two bool masks
    cached = LabeledDataset(labeled_data, "train", "topdown", (160, 128), augment=True,
                            cache_mb=5.5 * per_frame / 2**20)
    for key in [(0, 7), (1, 8), (0, 9), (2, 3), (3, 3), (5, 1), (6, 2), (0, 7)]:
        a, b = plain[key], cached[key]
        assert all(torch.equal(a[k], b[k]) for k in a)
    assert sorted(cached._cache) == [0, 1, 2, 3, 5]  # the budget holds 5 frames; frame 6 was not kept
    assert pickle.loads(pickle.dumps(cached))._cache == {}  # noqa: S301 - our own object
    plain.close()
    cached.close()
