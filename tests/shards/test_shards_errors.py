"""The reader refuses files it cannot read with the documented texts, naming the file."""

from __future__ import annotations

import pickle
from pathlib import Path

import h5py
import numpy as np
import pytest

from costmap_data.errors import SchemaError, ShardError
from costmap_data.shards.layout import LABELED, RAW_FRAMES, SCHEMAS, SHARD
from costmap_data.shards.reader import list_shards, open_shard
from costmap_data.shards.writer import ShardSetWriter


def _shard(folder: Path) -> Path:
    with ShardSetWriter(folder, SHARD, LABELED, config={}, inputs=[]) as w:
        w.append_batch({"stamp_ns": np.arange(3), "image": [b"a", b"bb", b"ccc"]})
    return folder / "shard-00000.h5"


def _set_attr(path: Path, key: str, value: object) -> None:
    with h5py.File(path, "r+") as h5:
        if value is None:
            del h5.attrs[key]
        else:
            h5.attrs[key] = value


MAJOR = SCHEMAS[LABELED][0]
"""The labelled schema's major version this package writes (the fixture's kind)."""


def test_newer_major_version_says_upgrade(tmp_path: Path) -> None:
    p = _shard(tmp_path)
    _set_attr(p, "schema_version", f"{MAJOR + 1}.0")
    with pytest.raises(SchemaError) as info:
        open_shard(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}:")
    assert f"written by a newer costmap-data (schema {MAJOR + 1}.0); upgrade costmap-data" in msg
    assert info.value.exit_code == 3


def test_newer_minor_version_is_read(tmp_path: Path) -> None:
    p = _shard(tmp_path)
    _set_attr(p, "schema_version", f"{MAJOR}.7")
    assert open_shard(p).schema_version == (MAJOR, 7)
    _set_attr(p, "schema_version", np.array([MAJOR, 2]))
    assert open_shard(p).schema_version == (MAJOR, 2)


def test_older_major_version_says_rerun(tmp_path: Path) -> None:
    p = _shard(tmp_path)
    _set_attr(p, "schema_version", "0.3")
    with pytest.raises(SchemaError, match=r"written by an older costmap-data \(schema 0\.3\); re-run the stage"):
        open_shard(p)


@pytest.mark.parametrize("schema", [LABELED, RAW_FRAMES])
def test_schema_1_bytes_layout_is_refused_with_rerun(tmp_path: Path, schema: str) -> None:
    """A 1.x labeled or raw-frames file (bytes as HDF5 vlen) is refused by the major check: re-run the stage."""
    p = tmp_path / "shard-00000.h5"
    with h5py.File(p, "w") as h5:  # what costmap-data 1.x wrote: vlen uint8 image
        h5.attrs.update({"schema": schema, "schema_version": "1.2", "frames": 2, "complete": True})
        ds = h5.create_dataset("image", shape=(2,), dtype=h5py.vlen_dtype(np.uint8))
        ds[0], ds[1] = np.frombuffer(b"ab", np.uint8), np.frombuffer(b"c", np.uint8)
    with pytest.raises(SchemaError) as info:
        open_shard(p)
    assert str(info.value) == (
        f"{p}: schema '{schema} 1.2' is not supported; expected {schema} 2.x (written by an older costmap-data "
        "(schema 1.2); re-run the stage that wrote it with this version)"
    )
    from costmap_data.shards.validate import validate_shard

    assert validate_shard(p) == [str(info.value)]


def test_unknown_and_wrong_kind_of_schema(tmp_path: Path) -> None:
    p = _shard(tmp_path)
    with pytest.raises(SchemaError) as info:
        open_shard(p, RAW_FRAMES)
    assert "schema 'costmap-data/labeled' is not supported; expected 'costmap-data/raw-frames'" in str(info.value)
    _set_attr(p, "schema", "someone-else/points")
    with pytest.raises(SchemaError) as info:
        open_shard(p)
    assert str(p) in str(info.value)
    assert "schema 'someone-else/points' is not supported; expected one of costmap-data/labeled" in str(info.value)


def test_missing_schema_attribute(tmp_path: Path) -> None:
    p = tmp_path / "plain.h5"
    with h5py.File(p, "w") as h5:
        h5["x"] = np.arange(3)
    with pytest.raises(ShardError) as info:
        open_shard(p)
    assert not isinstance(info.value, SchemaError)
    assert str(info.value).startswith(f"{p}: not a costmap-data shard (no 'schema' attribute)")


def test_malformed_version_and_missing_marker(tmp_path: Path) -> None:
    p = _shard(tmp_path)
    _set_attr(p, "schema_version", "one")
    with pytest.raises(ShardError, match="malformed or missing schema_version 'one'"):
        open_shard(p)
    _set_attr(p, "schema_version", f"{MAJOR}.0")
    _set_attr(p, "complete", None)
    with pytest.raises(ShardError, match="incomplete shard \\(no 'complete' marker\\)"):
        open_shard(p)
    assert list_shards(tmp_path, SHARD) == []
    with pytest.raises(ShardError, match="incomplete or unreadable"):
        list_shards(tmp_path, SHARD, strict=True)


@pytest.mark.parametrize("cut", [0, 100, 0.5])
def test_truncated_file_names_the_file(tmp_path: Path, cut: float) -> None:
    p = _shard(tmp_path)
    data = p.read_bytes()
    p.write_bytes(data[: int(cut * len(data)) if isinstance(cut, float) else cut])
    with pytest.raises(ShardError) as info:
        open_shard(p)
    assert str(info.value).startswith(f"{p}: truncated or not an HDF5 file: re-run the stage that wrote it")
    assert list_shards(tmp_path, SHARD) == []


def test_garbage_and_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "shard-00000.h5"
    p.write_bytes(b"\x89HDF not really" * 100)
    with pytest.raises(ShardError, match="truncated or not an HDF5 file"):
        open_shard(p)
    with pytest.raises(ShardError, match="shard not found"):
        open_shard(tmp_path / "nope.h5")


def test_shard_pickles_without_a_handle_and_reopens(tmp_path: Path) -> None:
    s = open_shard(_shard(tmp_path))
    assert s.read("image", 1) == b"bb"
    clone = pickle.loads(pickle.dumps(s))  # noqa: S301 - our own object, the DataLoader-worker path
    assert clone._file is None
    assert clone.read("image") == [b"a", b"bb", b"ccc"] and clone.frames == 3
    with pytest.raises(ShardError, match="no dataset 'nope'"):
        clone["nope"]


def test_forked_child_reopens_its_own_handle(tmp_path: Path) -> None:
    """A Shard opened before fork (DataLoader workers) reads through a fresh handle in the child."""
    import os

    s = open_shard(_shard(tmp_path))
    assert s.read("image", 0) == b"a"
    parent_handle = s.file
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: must not reuse the parent's HDF5 handle
        code = 1
        try:
            ok = s.read("image", 2) == b"ccc" and s.file is not parent_handle
            code = 0 if ok else 2
        finally:
            os.write(w, bytes([code]))
            os._exit(0)
    os.close(w)
    result = os.read(r, 1)
    os.waitpid(pid, 0)
    assert result == b"\x00"
    assert s.file is parent_handle and s.read("stamp_ns").tolist() == [0, 1, 2]


def test_strict_listing_refuses_a_set_that_is_not_whole(tmp_path: Path) -> None:
    with ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[], max_shard_frames=1) as w:
        w.append_batch({"stamp_ns": np.arange(3)})
    assert len(list_shards(tmp_path, SHARD, strict=True)) == 3
    (tmp_path / "shard-00001.h5").unlink()  # e.g. a writer killed between its renames
    assert [p.name for p in list_shards(tmp_path, SHARD)] == ["shard-00000.h5", "shard-00002.h5"]
    with pytest.raises(ShardError, match=r"shard set shard-\*.h5 is not whole: indices \[0, 2\]"):
        list_shards(tmp_path, SHARD, strict=True)
