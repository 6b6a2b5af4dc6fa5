"""A frame whose damage libjpeg decodes without a warning is dropped as corrupt_image by the neighbour test, named
(topic, index, stamp) in the report, with the same output for every worker and thread count."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from costmap_data.bags.config import ExtractConfig
from costmap_data.bags.extract import extract
from tests.reliability.damage import Clean, clean_decoding_damage, extract_clean, frame_digests, rechunk, sha256_tree

CAMERA = "/left_camera/image_color/compressed"
FRAME, SEED = 12, 0
"""The damaged frame (of 24) and the search seed. The log's images are 320x256: in the suite's 96x64 logs (3x4 MCUs
of 16x16 pixels) the neighbour test catches few such frames (BENCHMARKS.md, reliability)."""


@pytest.fixture(scope="module")
def camera_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Clean]:
    """One 3 s synth run (8 Hz camera, 320x256) as a ROS1 bag of small LZ4 chunks, and its clean extraction."""
    from costmap_data.sim.synth import SynthConfig, synth

    root = tmp_path_factory.mktemp("log320")
    result = synth(root / "synth", SynthConfig(runs=1, duration_s=3.0, camera_hz=8.0, image_size=(320, 256),
                                               workers=1, format="ros1"))
    log = rechunk(root / "synth" / result.runs[0].bag, root / "chunked" / "log.bag")
    return log, extract_clean({"ros1": log}, root / "clean")["ros1"]


def _with_damaged_frame(src: Path, dst: Path) -> tuple[int, bytes, bytes]:
    """A copy of the ROS1 log ``src`` whose camera frame FRAME has clean-decoding damage: (log time, old, new)."""
    from rosbags.rosbag1 import Reader, Writer

    from tests.reliability.damage import CHUNK_BYTES

    dst.parent.mkdir(parents=True, exist_ok=True)
    writer = Writer(dst)
    writer.set_compression(Writer.CompressionFormat.LZ4)
    writer.chunk_threshold = CHUNK_BYTES
    seen, hit = 0, (0, b"", b"")
    with Reader(src) as reader, writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest,
                                             callerid=c.ext.callerid) for c in reader.connections}
        for conn, stamp, data in reader.messages():
            if conn.topic == CAMERA:
                if seen == FRAME:
                    jpeg = data[data.index(b"\xff\xd8\xff"):]
                    bad = clean_decoding_damage(jpeg, SEED, min_offset=8)
                    data = data[:len(data) - len(jpeg)] + bad
                    hit = (stamp, jpeg, bad)
                seen += 1
            writer.write(conns[conn.id], stamp, data)
    return hit


@pytest.mark.parametrize("workers", [1, 2])
def test_clean_decoding_damage_is_dropped_and_named(camera_log: tuple[Path, Clean], tmp_path: Path,
                                                    workers: int) -> None:
    log, clean = camera_log
    _, old, new = _with_damaged_frame(log, tmp_path / "in" / "bad.bag")
    assert old != new and len(old) == len(new)
    result = extract([tmp_path / "in"], tmp_path / "out", ExtractConfig(), workers=workers)
    [run] = result.runs
    assert run.status == "done", run.error
    out = Path(run.out_dir)
    report = json.loads((out / "extract_report.json").read_text())
    entry = report["topics"][CAMERA]
    assert entry["reasons"] == {"corrupt_image": 1}
    [note] = [w for w in report["warnings"] if w.startswith(f"{CAMERA}: frame {FRAME} (stamp ")]
    assert "dropped as corrupt_image" in note and "offset from the frames before and after it" in note
    kept = frame_digests(out)
    assert set(kept) <= clean.frames and len(kept) == len(clean.frames) - 1
    assert entry["extracted"] == len(kept)


def test_the_verdicts_do_not_depend_on_threads(camera_log: tuple[Path, Clean], tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The decode check's thread pool (min(4, cores) threads) does not change which frames are dropped."""
    import os

    _with_damaged_frame(camera_log[0], tmp_path / "in" / "bad.bag")
    trees = []
    for cores in (1, 4):
        monkeypatch.setattr(os, "cpu_count", lambda cores=cores: cores)
        result = extract([tmp_path / "in"], tmp_path / f"out{cores}", ExtractConfig(), workers=1)
        [run] = result.runs
        trees.append(sha256_tree(Path(run.out_dir), skip=("stage.json", "extract_report.json")))
        report = json.loads((Path(run.out_dir) / "extract_report.json").read_text())
        assert report["topics"][CAMERA]["reasons"] == {"corrupt_image": 1}
    assert trees[0] == trees[1]
