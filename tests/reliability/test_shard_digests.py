"""train (and evaluate, through the same check) refuse a shard whose content no longer matches its digest."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from costmap_data.errors import TrainError
from costmap_data.shards.verify import verify_shards


def _corrupt_one(shard: Path) -> str:
    """Change one value of the first numeric dataset in place (its recorded digest is left as it was); returns the
    dataset the checksum names: for a packed column's blob (``blobs/image``, one image byte) the column itself."""
    with h5py.File(shard, "r+") as h5:
        names: list[str] = []
        h5.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) and o.dtype.kind in "iuf"
                      and o.shape and o.shape[0] else None)
        ds = h5[names[0]]
        row = ds[0]
        ds[0] = np.asarray(row) + 1
        owners = {str(h5[n].attrs["blob"]): n for n in names if h5[n].attrs.get("layout") == "packed-bytes"}
        return owners.get(names[0], names[0])


def test_train_refuses_a_corrupt_shard_by_name(tiny_labelled: Path, tmp_path: Path, one_torch_thread: None) -> None:
    from costmap_data.train.config import TrainConfig
    from costmap_data.train.loop import train

    data = tmp_path / "DATA"
    shutil.copytree(tiny_labelled, data)
    shard = sorted((data / "labeled").rglob("shard-*.h5"))[0]
    assert verify_shards(sorted((data / "labeled").rglob("shard-*.h5"))) >= 3
    name = _corrupt_one(shard)
    with pytest.raises(TrainError) as err:
        train(data, tmp_path / "run", TrainConfig(target="topdown", preset="tiny", iterations=2, batch_size=2,
                                                  workers=0, warmup=0, tensorboard=False))
    text = str(err.value)
    assert text.startswith(f"{shard}: a shard fails its checksum: {name}: content ") and "\n" not in text
    assert not (tmp_path / "run" / "checkpoints").exists() or not list((tmp_path / "run" / "checkpoints").iterdir())
