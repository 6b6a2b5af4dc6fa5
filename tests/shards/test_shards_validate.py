"""validate: JSON Schema per kind, content checksums, frame counts, shard-set integrity; schema file copies."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import jsonschema
import numpy as np
import pytest
import shards_fixtures as fx

from costmap_data.shards import schemagen
from costmap_data.shards.layout import SCHEMA_FILES, SCHEMAS, SHARD
from costmap_data.shards.validate import load_schema, validate_path, validate_set, validate_shard

REPO = Path(__file__).resolve().parents[2]


def test_schema_files_are_generated_valid_and_identical_in_both_places() -> None:
    docs = schemagen.documents()
    assert set(docs) == set(SCHEMAS)
    for name, doc in docs.items():
        jsonschema.Draft202012Validator.check_schema(doc)
        text = schemagen.render(doc)
        pkg = REPO / "costmap_data" / "schemas" / SCHEMA_FILES[name]
        top = REPO / "schemas" / SCHEMA_FILES[name]
        assert pkg.read_text(encoding="utf-8") == text, f"{pkg} is stale: python -m costmap_data.shards.schemagen"
        assert top.read_text(encoding="utf-8") == text, f"{top} differs from the package copy"
        assert load_schema(name) == json.loads(text)


def test_every_kind_written_to_contract_validates(tmp_path: Path) -> None:
    fx.raw_frames(tmp_path / "raw", n=5, max_frames=2)
    fx.series(tmp_path / "raw")
    fx.synced(tmp_path / "synced")
    fx.labeled(tmp_path / "labeled", n=3, max_frames=2)
    fx.truth(tmp_path / "truth")
    results = validate_path(tmp_path)
    assert len(results) == 3 + 1 + 1 + 2 + 1
    assert all(problems == [] for problems in results.values()), results


def test_corrupted_content_is_detected_by_checksum(tmp_path: Path) -> None:
    (path,) = fx.labeled(tmp_path, n=2)
    with h5py.File(path, "r+") as h5:  # a silent change of stored values (bit rot, a careless edit)
        h5["topdown"][1, 5, 7] = np.float16(0.123)
    problems = validate_shard(path)
    assert len(problems) == 1
    assert problems[0].startswith(f"{path}: topdown: content blake3")
    assert "the file is corrupted; re-run the stage that wrote it" in problems[0]
    assert validate_shard(path, checksums=False) == []


def _logical_bytes(h5: h5py.File, name: str) -> list[bytes]:
    """A packed column's elements cut straight from its extents and blob (not through the reader)."""
    blob = h5[h5[name].attrs["blob"]][...].tobytes()
    return [blob[a:b] for a, b in h5[name][...].tolist()]


def test_schema_1_0_sha256_digests_still_validate(tmp_path: Path) -> None:
    """A 1.0 shard records sha256 digests; validate recomputes sha256 for it and still catches corruption. The
    schemas without bytes columns still read 1.0 (synced); a 2.x shard with sha256 digests (a writer without the
    blake3 package) validates too, its packed image hashed by the logical definition."""
    import hashlib

    from costmap_data.shards import digest as dg

    poses = fx.synced(tmp_path / "synced")
    (path,) = fx.labeled(tmp_path / "labeled", n=2)
    for p in (poses, path):
        with h5py.File(p, "r+") as h5:
            if p == poses:
                h5.attrs["schema_version"] = "1.0"
            for name, ds in h5.items():
                if not isinstance(ds, h5py.Dataset):
                    continue
                assert len(ds.attrs["blake3"]) == 64
                h = hashlib.sha256()
                if ds.attrs.get("layout") == "packed-bytes":
                    for b in _logical_bytes(h5, name):
                        h.update(len(b).to_bytes(8, "little") + b)
                else:
                    dg.update_digest(h, dg.kind_of_dtype(ds.dtype), ds[...])
                del ds.attrs["blake3"]
                ds.attrs["sha256"] = h.hexdigest()
    assert validate_shard(poses) == [] and validate_shard(path) == []
    with h5py.File(poses, "r+") as h5:
        h5["yaw_rate"][0] = 0.5
    with h5py.File(path, "r+") as h5:
        h5["topdown"][0, 0, 0] = np.float16(0.5)
    (problem,) = validate_shard(poses)
    assert problem.startswith(f"{poses}: yaw_rate: content sha256")
    (problem,) = validate_shard(path)
    assert problem.startswith(f"{path}: topdown: content sha256")


def test_flipped_bytes_on_disk_are_reported(tmp_path: Path) -> None:
    (path,) = fx.labeled(tmp_path, n=2)
    with h5py.File(path, "r") as h5:
        offset = h5["topdown"].id.get_chunk_info(1).byte_offset
    raw = bytearray(path.read_bytes())
    raw[offset + 10 : offset + 30] = bytes(20)  # inside a zstd frame: decoding fails or the content changes
    path.write_bytes(bytes(raw))
    problems = validate_shard(path)
    assert problems and all(p.startswith(f"{path}: topdown:") for p in problems)


def test_schema_violations_name_the_place(tmp_path: Path) -> None:
    (path,) = fx.labeled(tmp_path, n=2)
    with h5py.File(path, "r+") as h5:
        del h5["img_H_base"]
        data = h5["yaw_rate"][...]
        del h5["yaw_rate"]
        h5["yaw_rate"] = data.astype(np.int16)
        h5["yaw_rate"].attrs["blake3"] = "0" * 64
        h5["yaw_rate"].attrs["nbytes"] = 4
        h5.attrs["run"] = 5
    problems = validate_shard(path, checksums=False)
    text = "\n".join(problems)
    assert f"{path}: datasets: 'img_H_base' is a required property" in text
    assert f"{path}: datasets/yaw_rate/dtype: 'int16' is not one of" in text
    assert f"{path}: attrs/run: 5 is not of type 'string'" in text
    assert "(JSON Schema labeled.schema.json)" in text


def test_frame_count_and_grid_size_mismatch(tmp_path: Path) -> None:
    (path,) = fx.labeled(tmp_path, n=3, h=8, w=10)
    with h5py.File(path, "r+") as h5:
        h5["stamp_ns"].resize(2, axis=0)
        h5.attrs["output_size"] = np.array([10, 9])
    problems = validate_shard(path, checksums=False)
    assert f"{path}: stamp_ns: 2 rows but the root frames is 3" in problems
    assert f"{path}: topdown: grid [8, 10] (rows, cols) differs from output_size [10, 9]" in problems
    assert f"{path}: imageplane: grid [8, 10] (rows, cols) differs from output_size [10, 9]" in problems
    with h5py.File(path, "r+") as h5:
        h5.attrs["td_size"] = np.array([10, 8])  # the top-down grid has its own size when recorded
    problems = validate_shard(path, checksums=False)
    assert not any(p.startswith(f"{path}: topdown: grid") for p in problems)
    assert f"{path}: imageplane: grid [8, 10] (rows, cols) differs from output_size [10, 9]" in problems


def test_unsorted_raw_frames_and_refused_files_are_problems(tmp_path: Path) -> None:
    (path,) = fx.raw_frames(tmp_path, n=3, max_frames=None)
    with h5py.File(path, "r+") as h5:
        h5["stamp_ns"][0] = 2_000_000_000
    assert f"{path}: stamp_ns: not sorted (raw frames must be sorted by stamp_ns)" in validate_shard(path)
    garbage = tmp_path / "frames-00001.h5"
    garbage.write_bytes(b"nope")
    (problem,) = validate_shard(garbage)
    assert problem.startswith(f"{garbage}: truncated or not an HDF5 file: re-run the stage that wrote it")


def test_set_integrity(tmp_path: Path) -> None:
    paths = fx.labeled(tmp_path / "a", n=5, h=4, w=4, max_frames=2)
    assert len(paths) == 3 and validate_set(tmp_path / "a", SHARD) == []
    paths[1].unlink()
    assert validate_set(tmp_path / "a", SHARD) == [
        f"{tmp_path / 'a' / 'shard-*.h5'}: missing shard(s) [1] of 3; re-run the stage that wrote it"
    ]
    other = fx.labeled(tmp_path / "b", n=5, h=4, w=4, max_frames=2)
    other[1].rename(paths[1])  # a shard from another write slipped in
    problems = validate_set(tmp_path / "a", SHARD)
    assert len(problems) == 1 and "shards of 2 different writes are mixed" in problems[0]
    results = validate_path(tmp_path / "a")
    assert results[str(tmp_path / "a" / "shard-*.h5")] == problems


def test_missing_path_raises(tmp_path: Path) -> None:
    from costmap_data.errors import ShardError

    with pytest.raises(ShardError, match="no such file or folder"):
        validate_path(tmp_path / "none")


def test_group_contract_of_series_and_truth(tmp_path: Path) -> None:
    series = fx.series(tmp_path)
    truth = fx.truth(tmp_path)
    with h5py.File(series, "r+") as h5:
        del h5["imu/orientation"]
        del h5["gps"].attrs["topic"]
    with h5py.File(truth, "r+") as h5:
        del h5["imu"]
    problems = validate_shard(series, checksums=False)
    assert (
        f"{series}: groups/gps/attrs: 'topic' is a required property (JSON Schema raw-series.schema.json)" in problems
    )
    assert (
        f"{series}: groups/imu/datasets: 'orientation' is a required property (JSON Schema raw-series.schema.json)"
        in problems
    )
    assert validate_shard(truth) == [f"{truth}: groups: 'imu' is a required property (JSON Schema truth.schema.json)"]
