"""``costmap-data shards inspect|validate`` through typer's CliRunner: exit codes and messages."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import shards_fixtures as fx
from typer.testing import CliRunner

from costmap_data.cli.main import app

runner = CliRunner()


def test_inspect_shows_schema_frames_datasets_and_provenance(tmp_path: Path) -> None:
    bag = tmp_path / "run1.bag"
    bag.write_bytes(b"log")
    from costmap_data.shards.layout import LABELED, SCHEMAS, SHARD
    from costmap_data.shards.writer import ShardSetWriter

    out = tmp_path / "labeled"
    with ShardSetWriter(out, SHARD, LABELED, config={"td": 0.1}, inputs=[bag], max_shard_frames=2) as w:
        w.append_batch({"topdown": np.zeros((3, 128, 160), np.float16), "image": [b"j1", b"j2", b"j3"]})
    res = runner.invoke(app, ["shards", "inspect", str(out)])
    assert res.exit_code == 0, res.output
    text = res.stdout
    assert f"{out / 'shard-00000.h5'}" in text and f"{out / 'shard-00001.h5'}" in text
    version = ".".join(map(str, SCHEMAS[LABELED]))
    assert f"costmap-data/labeled {version}   frames 2   (shard 0 of 2: frames 0..1 of 3)" in text
    assert "frames 1   (shard 1 of 2: frames 2..2 of 3)" in text
    assert f"{bag}  blake3 " in text and '{"td": 0.1}' in text
    row = next(line for line in text.splitlines() if line.startswith("topdown"))
    assert row.split()[:8] == ["topdown", "(2,", "128,", "160)", "float16", "(1,", "128,", "160)"]
    assert row.split()[8] == "lz4" and row.rstrip().endswith("x")
    assert float(row.split()[-1].rstrip("x")) > 50  # zeros compress well
    image_row = next(line for line in text.splitlines() if line.startswith("image"))
    # packed: the blob's chunk (one 4 KiB chunk for this tiny shard), no codec, the stored size of extents + blob
    assert image_row.split()[:4] == ["image", "(2)", "packed-uint8", "(4096)"]
    assert "none" in image_row and " 4 B " in image_row and "(heap)" not in image_row


def test_inspect_json_and_unreadable_files(tmp_path: Path) -> None:
    fx.synced(tmp_path)
    res = runner.invoke(app, ["shards", "inspect", "--json", str(tmp_path / "poses.h5")])
    assert res.exit_code == 0, res.output
    (doc,) = json.loads(res.stdout)
    assert doc["attrs"]["schema"] == "costmap-data/synced" and doc["attrs"]["frames"] == 4
    assert doc["datasets"]["position"]["shape"] == [4, 3] and doc["datasets"]["position"]["dtype"] == "float64"
    assert doc["datasets"]["reason"]["attrs"]["reason_codes"] == '{"0": "ok", "1": "gap"}'
    (tmp_path / "broken.h5").write_bytes(b"garbage")
    res = runner.invoke(app, ["shards", "inspect", str(tmp_path)])
    assert res.exit_code == 3
    assert "ERROR:" in res.stderr and "1 file(s) could not be read" in res.stderr
    assert "broken.h5: truncated or not an HDF5 file" in res.stderr
    assert "poses.h5" in res.stdout
    res = runner.invoke(app, ["shards", "inspect", str(tmp_path / "missing")])
    assert res.exit_code == 3 and "no such file or folder" in res.stderr


def test_validate_ok_and_problems(tmp_path: Path) -> None:
    paths = fx.labeled(tmp_path, n=3, h=8, w=10, max_frames=2)
    res = runner.invoke(app, ["shards", "validate", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert f"OK   {paths[0]}" in res.stdout and "2 file(s) valid" in res.stderr
    with h5py.File(paths[1], "r+") as h5:
        h5["topdown"][0, 0, 0] = np.float16(0.5) if h5["topdown"][0, 0, 0] != 0.5 else np.float16(0.25)
        del h5.attrs["run"]
    res = runner.invoke(app, ["shards", "validate", str(tmp_path)])
    assert res.exit_code == 3
    fails = [line for line in res.stdout.splitlines() if line.startswith("FAIL")]
    assert fails == [
        f"FAIL {paths[1]}: attrs: 'run' is a required property (JSON Schema labeled.schema.json)",
        f"FAIL {paths[1]}: topdown: content blake3 " + fails[1].split("content blake3 ", 1)[1],
    ]
    assert "differs from the recorded" in fails[1]
    assert "ERROR: 2 problem(s) in 1 of 2 checked file(s)/set(s)" in res.stderr
    res = runner.invoke(app, ["shards", "validate", "--no-checksums", str(paths[0])])
    assert res.exit_code == 0
    empty = tmp_path / "empty"
    empty.mkdir()
    res = runner.invoke(app, ["shards", "validate", str(empty)])
    assert res.exit_code == 3 and "no .h5 files in this folder" in res.stderr
