"""A shard opened by the project's reader can also be opened with plain h5py in the same process (no "file locking
flag values don't match"), and its compressed targets read with plain h5py once hdf5plugin is imported."""

from __future__ import annotations

from pathlib import Path

import h5py
import hdf5plugin  # noqa: F401  (registers LZ4/Zstd for plain h5py)
import numpy as np
import pytest

from costmap_data.shards.reader import open_shard


@pytest.mark.parametrize("env", [None, "FALSE"])
def test_plain_h5py_after_the_reader(tiny_labelled: Path, monkeypatch: pytest.MonkeyPatch, env: str | None) -> None:
    if env is not None:
        monkeypatch.setenv("HDF5_USE_FILE_LOCKING", env)
    path = sorted((tiny_labelled / "labeled").rglob("*.h5"))[0]
    with open_shard(path, "costmap-data/labeled") as shard:
        ours = np.asarray(shard["topdown"][0])
        with h5py.File(path, "r") as plain:  # while the reader still holds it open
            theirs = plain["topdown"][0]
            assert plain.attrs["schema"] == "costmap-data/labeled"
    np.testing.assert_array_equal(ours, theirs)
    assert theirs.shape == (128, 160)
