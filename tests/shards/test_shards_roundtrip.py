"""Write -> read round trips of the shard writers for every dtype, bool, str and variable-length bytes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from costmap_data.errors import ShardError
from costmap_data.shards.layout import LABELED, RAW_FRAMES, RAW_SERIES, SHARD, SYNCED, Codec, StoragePolicy
from costmap_data.shards.reader import list_shards, open_shard
from costmap_data.shards.writer import InputRecord, ShardSetWriter, write_file

NUMERIC = ["int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64",
           "float16", "float32", "float64", "complex64", "bool"]  # fmt: skip


def _values(dtype: str, n: int, shape: tuple[int, ...], seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    dt = np.dtype(dtype)
    if dt.kind == "b":
        return rng.random((n, *shape)) > 0.5
    if dt.kind in "iu":
        info = np.iinfo(dt)
        return rng.integers(info.min, info.max, size=(n, *shape), dtype=dt, endpoint=True)
    if dt.kind == "c":
        return (rng.normal(size=(n, *shape)) + 1j * rng.normal(size=(n, *shape))).astype(dt)
    return rng.normal(size=(n, *shape)).astype(dt)


@pytest.mark.parametrize("dtype", NUMERIC)
def test_every_numeric_dtype_round_trips_through_numbered_shards(tmp_path: Path, dtype: str) -> None:
    data = _values(dtype, 11, (3, 2))
    with ShardSetWriter(tmp_path, SHARD, LABELED, config={"k": 1}, inputs=[], max_shard_frames=4) as w:
        for i in range(6):
            w.append({"x": data[i], "i": i})
        w.append_batch({"x": data[6:], "i": np.arange(6, 11)})
    paths = list_shards(tmp_path, SHARD)
    assert [p.name for p in paths] == ["shard-00000.h5", "shard-00001.h5", "shard-00002.h5"]
    got, idx = [], []
    for p in paths:
        with open_shard(p, LABELED) as s:
            assert s["x"].dtype == np.dtype(dtype)
            got.append(s.read("x"))
            idx.append(s.read("i"))
            assert s.frames == len(got[-1])
            assert s.attrs["frame_offset"] == sum(len(g) for g in got[:-1])
            assert s.attrs["shard_count"] == 3 and s.attrs["set_frames"] == 11
    np.testing.assert_array_equal(np.concatenate(got), data)
    np.testing.assert_array_equal(np.concatenate(idx), np.arange(11))
    assert [len(g) for g in got] == [4, 4, 3]


def test_bytes_str_and_scalars_round_trip_including_equal_lengths_and_empty(tmp_path: Path) -> None:
    images = [b"", b"\x00\xff" * 5, b"\xff\xd8jpeg", b"same", b"same", bytes(range(256))]
    names = ["jpeg", "png", "ünïcödé", "", "jpeg", "x" * 300]
    with ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[]) as w:
        for i, (img, name) in enumerate(zip(images[:3], names[:3], strict=True)):
            w.append({"image": img, "fmt": name, "flag": i % 2 == 0, "t": float(i), "n": i})
        w.append_batch({"image": images[3:], "fmt": names[3:], "flag": [False, True, False],
                        "t": np.array([3.0, 4.0, 5.0]), "n": [3, 4, 5]})  # fmt: skip
    (path,) = list_shards(tmp_path, SHARD)
    with open_shard(path) as s:
        assert s.read("image") == images
        assert s.read("image", 2) == images[2]
        assert s.read("image", slice(3, 5)) == [b"same", b"same"]
        assert s.read("fmt") == names
        assert s.read("fmt", 2) == "ünïcödé"
        np.testing.assert_array_equal(s.read("flag"), [True, False, True, False, True, False])
        assert s["flag"].dtype == np.bool_ and s["t"].dtype == np.float64 and s["n"].dtype == np.int64
        assert s.read("image", [1, 4]) == [images[1], images[4]]


def test_size_bound_splits_on_uncompressed_payload(tmp_path: Path) -> None:
    frame_bytes = 1000 + 8  # 1000-byte image + int64 stamp
    with ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[], max_shard_bytes=3 * frame_bytes) as w:
        w.append_batch({"image": [bytes(1000)] * 7, "stamp_ns": np.arange(7, dtype=np.int64)})
        w.append({"image": bytes(5000), "stamp_ns": 7})  # larger than the bound: its own shard
        w.append({"image": bytes(10), "stamp_ns": 8})
    frames = [open_shard(p).frames for p in list_shards(tmp_path, SHARD)]
    assert frames == [3, 3, 1, 1, 1]


@pytest.mark.parametrize("codec", list(Codec))
def test_every_codec_round_trips(tmp_path: Path, codec: Codec) -> None:
    policy = StoragePolicy(codec=codec, level=1 if codec is Codec.gzip else 3, shuffle=codec is not Codec.lz4)
    target = np.linspace(0, 1, 5 * 128 * 160).reshape(5, 128, 160).astype(np.float16)
    with ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[], policy=policy) as w:
        w.append_batch({"topdown": target})
    with open_shard(tmp_path / "shard-00000.h5") as s:
        np.testing.assert_array_equal(s.read("topdown"), target)
        assert s.read("topdown", 3).shape == (128, 160)
        if codec is not Codec.none:
            assert s["topdown"].id.get_storage_size() < target.nbytes / 2


def test_provenance_attributes(tmp_path: Path) -> None:
    bag = tmp_path / "in.bag"
    bag.write_bytes(b"bag-bytes")
    rec = InputRecord.of(bag)
    assert rec.size == 9
    import hashlib

    import blake3

    assert rec.algorithm == "blake3" and rec.digest == blake3.blake3(b"bag-bytes").hexdigest()
    old = InputRecord.of(bag, algorithm="sha256")  # what 1.0 and 1.1 shards record
    assert old.as_json() == {"path": str(bag), "sha256": hashlib.sha256(b"bag-bytes").hexdigest(), "size": 9}
    assert InputRecord.from_json(old.as_json()) == old and InputRecord.from_json(rec.as_json()) == rec
    out = tmp_path / "raw"
    attrs = {"topic": "/cam/image/compressed", "size": [640, 512], "codes": {"0": "ok"}}
    config = {"b": [1, 2], "a": "x"}
    with ShardSetWriter(out, "frames-{index:05d}.h5", RAW_FRAMES, config=config, inputs=[bag], attrs=attrs) as w:
        w.append({"stamp_ns": 5})
    s = open_shard(out / "frames-00000.h5", RAW_FRAMES)
    assert s.schema == RAW_FRAMES and s.schema_version == (2, 0)
    assert s.config == {"a": "x", "b": [1, 2]}
    assert s.inputs == [{"path": str(bag), "blake3": rec.digest, "size": 9}]
    assert s.attrs["producer"].startswith("costmap-data ") and s.producer_version
    assert s.attrs["topic"] == "/cam/image/compressed" and s.attrs["size"] == [640, 512]
    assert json.loads(s.attrs["codes"]) == {"0": "ok"}
    assert s.attrs["complete"] is True and s.attrs["schema_version"] == "2.0"


def test_write_file_groups_and_frames(tmp_path: Path) -> None:
    p = write_file(
        tmp_path / "series.h5", RAW_SERIES, config={}, inputs=[],
        groups={"imu": {"stamp_ns": np.arange(4), "orientation": np.zeros((4, 4))},
                "gps": {"stamp_ns": np.arange(2), "status": np.array([0, 1], np.int8)}},
        group_attrs={"imu": {"topic": "/imu", "frame_id": "imu_link"}},
    )  # fmt: skip
    s = open_shard(p, RAW_SERIES)
    assert s.frames == 0 and sorted(s.keys()) == ["gps", "imu"]
    assert s.group("imu").attrs["frames"] == 4 and s.group("gps").attrs["frames"] == 2
    assert s.group("imu").attrs["topic"] == "/imu"
    np.testing.assert_array_equal(s.read("gps/status"), [0, 1])
    poses = write_file(tmp_path / "poses.h5", SYNCED, config={}, inputs=[],
                       datasets={"stamp_ns": np.arange(3), "usable": np.array([True, False, True])})  # fmt: skip
    assert open_shard(poses).frames == 3
    with pytest.raises(ShardError, match="different first-axis lengths"):
        write_file(tmp_path / "bad.h5", SYNCED, config={}, inputs=[],
                   datasets={"stamp_ns": np.arange(3), "usable": np.array([True])})  # fmt: skip
    assert not (tmp_path / "bad.h5").exists()
    assert not list(tmp_path.glob(".*.tmp"))


def test_writer_rejects_inconsistent_frames(tmp_path: Path) -> None:
    w = ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[])
    w.append({"x": np.zeros((2, 2)), "b": b"1"})
    with pytest.raises(ShardError, match="frame shape"):
        w.append({"x": np.zeros((3, 2)), "b": b"1"})
    with pytest.raises(ShardError, match="missing \\['b'\\]"):
        w.append({"x": np.zeros((2, 2))})
    with pytest.raises(ShardError, match="expected bytes"):
        w.append({"x": np.zeros((2, 2)), "b": "text"})
    with pytest.raises(ShardError, match="different frame counts"):
        w.append_batch({"x": np.zeros((2, 2, 2)), "b": [b"1"]})
    with pytest.raises(ShardError, match="reserved"):
        ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[], attrs={"frames": 3})
    w.abort()
    assert list(tmp_path.iterdir()) == []
    first = ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[])
    with pytest.raises(ShardError, match="different frame counts"):
        first.append_batch({"x": np.zeros((2, 3)), "b": [b"1"]})
    first.append({"y": 1})  # the refused first batch fixed no dataset
    (path,) = first.close()
    assert open_shard(path).keys() == ["y"]


def test_exception_inside_writer_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError):
        with ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[], max_shard_frames=2) as w:
            w.append_batch({"x": np.arange(5)})
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_rewrite_with_fewer_shards_removes_stale_ones(tmp_path: Path) -> None:
    for n in (5, 2):
        with ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[], max_shard_frames=1) as w:
            w.append_batch({"x": np.arange(n)})
    assert [p.name for p in list_shards(tmp_path, SHARD)] == ["shard-00000.h5", "shard-00001.h5"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shard-00000.h5", "shard-00001.h5"]


def test_a_fresh_process_reads_compressed_shards_through_the_reader_alone(tmp_path: Path) -> None:
    """The reader registers the hdf5plugin filters itself (a worker process may never import the writer)."""
    import subprocess
    import sys

    target = np.arange(2 * 128 * 160).reshape(2, 128, 160).astype(np.float16)
    with ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[]) as w:
        w.append_batch({"topdown": target})
    code = (
        "import sys; from costmap_data.shards.reader import open_shard; "
        "s = open_shard(sys.argv[1]); print(repr(float(s.read('topdown').astype('f8').sum())), s.frames)"
    )
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path / "shard-00000.h5")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == [repr(float(target.astype(np.float64).sum())), "2"]


def test_reused_byte_buffers_store_what_was_appended(tmp_path: Path) -> None:
    buf = bytearray(b"frame-0")
    with ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[]) as w:
        for i in range(3):
            buf[-1:] = str(i).encode()
            w.append({"image": buf, "view": memoryview(buf)})
    s = open_shard(tmp_path / "shard-00000.h5")
    assert s.read("image") == [b"frame-0", b"frame-1", b"frame-2"] == s.read("view")


def test_read_with_unsorted_repeated_and_negative_indices(tmp_path: Path) -> None:
    with ShardSetWriter(tmp_path, SHARD, LABELED, config={}, inputs=[]) as w:
        w.append_batch(
            {"x": np.arange(10) * 10, "b": [bytes([i]) for i in range(10)], "s": [str(i) for i in range(10)]}
        )
    s = open_shard(tmp_path / "shard-00000.h5")
    assert len(s) == 10
    np.testing.assert_array_equal(s.read("x", [7, 2, 7, -1]), [70, 20, 70, 90])
    np.testing.assert_array_equal(s.read("x", np.array([3, 1])), [30, 10])
    assert s.read("b", [5, 0, 5]) == [b"\x05", b"\x00", b"\x05"]
    assert s.read("s", [9, 8]) == ["9", "8"]
    assert s.read("x", []).shape == (0,)
    with pytest.raises(ShardError, match="index out of range for 10 frames"):
        s.read("x", [10])
