"""Packed bytes columns (schema major 2): extents + one blob per column, read back exactly, digested logically,
and damaged extents or blobs reported by validate with the file, the dataset and the row."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from costmap_data.errors import ShardError
from costmap_data.shards import packed
from costmap_data.shards.layout import FRAMES, RAW_FRAMES, RAW_SERIES, StoragePolicy
from costmap_data.shards.reader import list_shards, open_shard
from costmap_data.shards.validate import validate_shard
from costmap_data.shards.verify import verify_shards
from costmap_data.shards.writer import ShardSetWriter, write_file


def _elements(n: int, seed: int = 0, most: int = 300) -> list[bytes]:
    """Random byte strings of 0..most bytes, with empty ones at the start, the middle and the end."""
    rng = np.random.default_rng(seed)
    out = [rng.bytes(int(k)) for k in rng.integers(0, most, n)]
    for i in (0, n // 2, n - 1):
        out[i] = b""
    return out


def _write(folder: Path, values: list[bytes], **kw: object) -> list[Path]:
    """Raw-frames shards (every column the schema asks for) whose images are ``values``."""
    attrs = {"topic": "/cam/compressed", "msgtype": "sensor_msgs/msg/CompressedImage", "frame_id": "cam"}
    with ShardSetWriter(folder, FRAMES, RAW_FRAMES, config={}, inputs=[], attrs=attrs, **kw) as w:  # type: ignore[arg-type]
        for i, v in enumerate(values):
            stamp = np.int64(i)
            w.append({"stamp_ns": stamp, "header_stamp_ns": stamp, "log_time_ns": stamp, "image": v,
                      "image_format": "jpeg", "width": np.int32(8), "height": np.int32(8)})  # fmt: skip
    return list_shards(folder, FRAMES)


def _logical_blake3(values: list[bytes]) -> str:
    """digest.py's definition, written out: each element's 8-byte little-endian length, then its bytes."""
    import blake3

    return blake3.blake3(b"".join(len(v).to_bytes(8, "little") + v for v in values)).hexdigest()


def test_round_trip_over_several_shards_and_flushes(tmp_path: Path) -> None:
    values = _elements(200)
    paths = _write(tmp_path, values, max_shard_bytes=8_000, buffer_bytes=1_000)  # shards of ~8 KB, ~8 flushes each
    assert len(paths) >= 4
    got, offset = [], 0
    for p in paths:
        with open_shard(p) as s:
            n = len(s)
            mine = values[offset : offset + n]
            assert s.read("image") == mine
            assert s.read("stamp_ns").tolist() == list(range(offset, offset + n))
            assert s.read("image", 1) == mine[1] and s.read("image", -1) == mine[-1]
            assert s.read("image", np.int64(2)) == mine[2]
            assert s.read("image", slice(3, 9)) == mine[3:9]
            assert s.read("image", slice(-4, None)) == mine[-4:]
            assert s.read("image", slice(None, None, 3)) == mine[::3]
            assert s.read("image", slice(None, None, -2)) == mine[::-2]
            assert s.read("image", slice(5, 2)) == [] and s.read("image", []) == []
            rows = np.random.default_rng(1).permutation(np.r_[np.arange(n), [0, 3, 3, n - 1]])
            assert s.read("image", rows) == [mine[r] for r in rows]
            assert s.read("image", [4, -1, 4, -n]) == [mine[4], mine[-1], mine[4], mine[0]]
            mask = np.arange(n) % 4 == 1
            assert s.read("image", mask) == [v for v, m in zip(mine, mask, strict=True) if m]
            for bad in ([n], [-n - 1], n, -n - 1):
                with pytest.raises(ShardError, match=f"image: index out of range for {n} frames"):
                    s.read("image", bad)
            got += s.read("image")
            offset += n
    assert got == values


def test_one_frame_and_all_empty_frames(tmp_path: Path) -> None:
    (one,) = _write(tmp_path / "one", [b"\x00jpeg"])
    (empty,) = _write(tmp_path / "empty", [b"", b"", b""])
    with open_shard(one) as s:
        assert s.read("image") == [b"\x00jpeg"] and s.read("image", 0) == b"\x00jpeg"
    with open_shard(empty) as s:
        assert s.read("image") == [b"", b"", b""] and s.read("image", [2, 0]) == [b"", b""]
        assert s["image"][...].tolist() == [[0, 0], [0, 0], [0, 0]] and s.file["blobs/image"].shape == (0,)
    assert validate_shard(one) == [] and validate_shard(empty) == []


def test_layout_extents_blob_and_logical_digest(tmp_path: Path) -> None:
    values = _elements(64, seed=3, most=70_000)  # ~2 MB: the blob gets the full policy chunk
    policy = StoragePolicy(blob_chunk_bytes=256 << 10)
    (path,) = _write(tmp_path, values, policy=policy, buffer_bytes=300_000)
    with h5py.File(path, "r") as h5:
        ext, blob = h5["image"], h5["blobs/image"]
        assert ext.dtype == np.int64 and ext.shape == (64, 2) and ext.maxshape == (None, 2)
        assert ext.attrs["layout"] == "packed-bytes" and ext.attrs["blob"] == "blobs/image"
        assert blob.dtype == np.uint8 and blob.ndim == 1 and blob.maxshape == (None,)
        assert blob.chunks == (256 << 10,) and blob.id.get_create_plist().get_nfilters() == 0  # no filter
        lengths = [len(v) for v in values]
        np.testing.assert_array_equal(ext[:, 1] - ext[:, 0], lengths)
        assert ext[0, 0] == 0 and np.all(ext[1:, 0] == ext[:-1, 1]) and ext[-1, 1] == blob.shape[0] == sum(lengths)
        assert blob[...].tobytes() == b"".join(values)
        assert ext.attrs["blake3"] == _logical_blake3(values) and ext.attrs["nbytes"] == sum(lengths)
        assert "blake3" not in blob.attrs  # the blob is covered by its column's digest
    assert validate_shard(path) == []
    from costmap_data.shards.describe import describe

    d = describe(path)
    assert "blobs" not in d["groups"]
    image = d["datasets"]["image"]
    assert image["dtype"] == "packed-uint8" and image["shape"] == [64] and image["blob"] == "blobs/image"
    assert image["chunks"] == [256 << 10] and image["codec"] == "none" and image["nbytes"] == sum(lengths)


def test_a_small_shard_gets_a_small_blob_chunk(tmp_path: Path) -> None:
    (path,) = _write(tmp_path, [b"ab", b"cde"])
    with h5py.File(path, "r") as h5:
        assert h5["blobs/image"].chunks == (packed.BLOB_ALIGN,)


def test_write_file_packs_bytes_in_groups_too(tmp_path: Path) -> None:
    values = [b"one", b"", b"three"]
    p = write_file(tmp_path / "series.h5", RAW_SERIES, config={}, inputs=[],
                   groups={"notes": {"stamp_ns": np.arange(3), "blob": values}})  # fmt: skip
    with h5py.File(p, "r") as h5:
        assert h5["notes/blob"].attrs["blob"] == "notes/blobs/blob"
        assert h5["notes/blobs/blob"][...].tobytes() == b"onethree"
        assert h5["notes/blob"].attrs["blake3"] == _logical_blake3(values)
    assert validate_shard(p) == []


def _damage(path: Path, fn: object) -> None:
    with h5py.File(path, "r+") as h5:
        fn(h5)  # type: ignore[operator]


def test_validate_names_a_damaged_extent_row(tmp_path: Path) -> None:
    (path,) = _write(tmp_path, [b"a" * 10, b"b" * 20, b"c" * 30, b"d" * 5])

    def shift(h5: h5py.File) -> None:
        h5["image"][2] = [31, 60]

    _damage(path, shift)
    (problem,) = validate_shard(path)
    assert problem == (
        f"{path}: image: damaged extents table: row 2 starts at byte 31 but row 1 ends at 30 (its frames cannot be "
        "cut from blobs/image); re-run the stage that wrote it"
    )
    with pytest.raises(ShardError, match=r"image: damaged extents table \(row 2 starts at byte 31"):
        open_shard(path).read("image", 0)
    with pytest.raises(ShardError, match="a shard fails its checksum: image: damaged extents table"):
        verify_shards([path])


def test_validate_names_a_truncated_blob(tmp_path: Path) -> None:
    (path,) = _write(tmp_path, [b"a" * 10, b"b" * 20, b"c" * 30])
    _damage(path, lambda h5: h5["blobs/image"].resize((50,)))
    (problem,) = validate_shard(path)
    assert problem.startswith(f"{path}: image: damaged extents table: the last row ends at byte 60 but the blob "
                              "holds 50 (its frames cannot be cut from blobs/image)")
    assert problem.endswith("; re-run the stage that wrote it")
    _damage(path, lambda h5: h5["blobs/image"].resize((60,)))  # regrown with zeros: the digest catches it
    (problem,) = validate_shard(path)
    assert problem.startswith(f"{path}: image: content blake3 ") and "the file is corrupted" in problem


def test_validate_names_a_missing_blob_and_a_changed_byte(tmp_path: Path) -> None:
    (path,) = _write(tmp_path, [b"a" * 10, b"b" * 20])
    with h5py.File(path, "r+") as h5:
        h5["blobs/image"][15] = ord("x")
    (problem,) = validate_shard(path)
    assert problem.startswith(f"{path}: image: content blake3 ") and "the file is corrupted" in problem
    _damage(path, lambda h5: h5.__delitem__("blobs/image"))
    (problem,) = validate_shard(path)
    assert problem == f"{path}: image: its blob 'blobs/image' is missing: re-run the stage that wrote it"
