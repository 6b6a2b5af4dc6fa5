"""Damaged logs: a damaged ROS1 chunk costs its messages only (reported with byte and time range), a corrupt
JPEG is never kept, and the good log beside a bad one is always extracted."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from costmap_data.bags.config import ExtractConfig
from costmap_data.bags.extract import extract
from tests.reliability.damage import Case, Clean, damage, frame_digests


def _extract_one(log: Path, out: Path) -> tuple[Path, dict]:
    """Extract one log with the defaults; (its run folder, its extract_report.json), the run asserted done."""
    run = extract([log], out, ExtractConfig(), workers=1).runs[0]
    assert run.status == "done", run.error
    return Path(run.out_dir), json.loads((Path(run.out_dir) / "extract_report.json").read_text())


def test_damaged_ros1_chunk_costs_only_its_messages(tiny_logs: dict[str, Path], clean: dict[str, Clean],
                                                    tmp_path: Path) -> None:
    from rosbags.rosbag1 import Reader

    with Reader(tiny_logs["ros1"]) as reader:
        info = reader.chunk_infos[3]
        head = reader.chunks[info.pos]
        total = reader.message_count
    log = tmp_path / "in" / "bad.bag"
    log.parent.mkdir()
    data = bytearray(tiny_logs["ros1"].read_bytes())
    data[head.datapos + 50: head.datapos + 250] = np.random.default_rng(0).integers(0, 256, 200, np.uint8).tobytes()
    log.write_bytes(bytes(data))
    result = extract([log.parent], tmp_path / "out", ExtractConfig(), workers=1)
    run = result.runs[0]
    assert run.status == "done", run.error
    report = json.loads((Path(run.out_dir) / "extract_report.json").read_text())
    [hit] = report["damaged"]
    assert hit["byte_range"][0] == info.pos and hit["byte_range"][1] == head.datapos + head.datasize
    assert info.start_time <= hit["time_range_ns"][0] <= hit["time_range_ns"][1] < info.end_time
    assert "LZ4F_decompress" in hit["error"]
    lost = sum(hit["messages"].values())
    assert 0 < lost < total / 4
    assert any("lost in a damaged chunk at bytes" in w for w in report["warnings"])
    for topic, entry in report["topics"].items():
        assert entry["messages"] == entry["extracted"] + entry["dropped"]
        assert entry["reasons"].get("damaged_chunk", 0) == hit["messages"].get(topic, 0)
    kept = frame_digests(Path(run.out_dir))
    assert set(kept) <= clean["ros1"].frames
    assert len(kept) == len(clean["ros1"].frames) - hit["messages"].get("/left_camera/image_color/compressed", 0)


@pytest.mark.parametrize("workers", [1, 2])
def test_good_log_beside_a_raising_one_is_extracted(tiny_logs: dict[str, Path], tmp_path: Path,
                                                    workers: int) -> None:
    """A log whose reading fails (cut off before its first whole chunk) fails alone, for every worker count."""
    inputs = tmp_path / "in"
    damage(tiny_logs["ros1"], Case("ros1", "truncate", 0.02, 0, 0), inputs)
    (inputs / "good.bag").write_bytes(tiny_logs["ros1"].read_bytes())
    result = extract([inputs], tmp_path / "out", ExtractConfig(), workers=workers)
    status = {r.run_id: r.status for r in result.runs}
    assert status["good"] == "done"
    [(bad, why)] = result.failed.items()
    assert "\n" not in why and "Traceback" not in why


def test_unexpected_exception_fails_that_log_only(tiny_logs: dict[str, Path], tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Not only the project's own errors: any exception inside one log's extraction is that log's failure."""
    import costmap_data.bags.extract as ex

    inputs = tmp_path / "in"
    inputs.mkdir()
    for name in ("a", "b"):
        (inputs / f"{name}.bag").write_bytes(tiny_logs["ros1"].read_bytes())
    real = ex._extract_into

    def flaky(source, *args, **kw):  # type: ignore[no-untyped-def]
        if source.run_id == "a":
            raise AssertionError("boom inside a library")
        return real(source, *args, **kw)

    monkeypatch.setattr(ex, "_extract_into", flaky)
    result = extract([inputs], tmp_path / "out", ExtractConfig(), workers=1)
    assert [r.status for r in result.runs] == ["failed", "done"]
    assert "unexpected AssertionError: boom inside a library" in result.failed["a"]
    assert not list((tmp_path / "out" / "raw").glob(".*"))  # no temporary left behind
    assert not (tmp_path / "out" / "raw" / "a").exists()


@pytest.mark.parametrize("kind", ["truncate", "zero_index"])
def test_ros1_without_a_usable_index_is_read_by_walking_its_chunks(tiny_logs: dict[str, Path],
                                                                    clean: dict[str, Clean], tmp_path: Path,
                                                                    kind: str) -> None:
    """A bag cut off half-way (no index at its end) or with a zeroed index: every whole chunk is still read."""
    log = damage(tiny_logs["ros1"], Case("ros1", kind, 0.5, 64, 0), tmp_path / "in")
    out_dir, report = _extract_one(log, tmp_path / "out")
    assert any("read by walking its records" in w for w in report["warnings"])
    kept = frame_digests(out_dir)
    assert set(kept) <= clean["ros1"].frames
    if kind == "truncate":
        assert 0.3 * len(clean["ros1"].frames) < len(kept) < 0.6 * len(clean["ros1"].frames)
        [tail] = report["damaged"]
        assert tail["byte_range"][1] == log.stat().st_size and "runs past the end" in tail["error"]
    else:
        assert len(kept) == len(clean["ros1"].frames)


def test_damaged_sqlite_is_read_row_by_row(tiny_logs: dict[str, Path], clean: dict[str, Clean],
                                           tmp_path: Path) -> None:
    """A damaged page makes rosbags refuse the whole .db3; the rows around it are still read, the loss reported."""
    log = damage(tiny_logs["ros2"], Case("ros2", "random_bytes", 0.5, 512, 0), tmp_path / "in")
    out_dir, report = _extract_one(log, tmp_path / "out")
    assert any("read row by row around the damaged pages" in w for w in report["warnings"])
    assert report["damaged"] and report["damaged"][0]["where"].startswith("rows ")
    lost = sum(e["reasons"].get("not_yielded", 0) for e in report["topics"].values())
    got = sum(e["extracted"] for e in report["topics"].values())
    assert 0 < lost < 0.05 * (lost + got)
    assert set(frame_digests(out_dir)) <= clean["ros2"].frames


def test_damaged_mcap_is_read_up_to_the_damage(tiny_logs: dict[str, Path], clean: dict[str, Clean],
                                               tmp_path: Path) -> None:
    """A record length of garbage makes rosbags stop the MCAP; the records before it are still read."""
    log = damage(tiny_logs["mcap"], Case("mcap", "random_bytes", 0.2, 512, 0), tmp_path / "in")
    out_dir, report = _extract_one(log, tmp_path / "out")
    assert any("read chunk by chunk" in w for w in report["warnings"])
    assert report["damaged"] and report["damaged"][0]["byte_range"][0] > 0
    got = sum(e["extracted"] for e in report["topics"].values())
    assert 0 < got < sum(clean["mcap"].extracted.values())
    assert all(e["messages"] == e["extracted"] + e["dropped"] for e in report["topics"].values())
    assert set(frame_digests(out_dir)) <= clean["mcap"].frames


def test_unused_topic_promised_but_not_yielded_is_reported() -> None:
    """rosbag2: a topic without a role whose metadata promises messages the reader does not yield."""
    from collections import Counter
    from types import SimpleNamespace

    from costmap_data.bags.extract import _count_unused, _Tally, _unused_entry

    topics = {"/chatter": SimpleNamespace(count=10), "/imu": SimpleNamespace(count=3)}
    reader = SimpleNamespace(is_ros1=False, topics=topics,
                             messages=lambda wanted: iter([SimpleNamespace(topic="/chatter")] * 4))
    tally = _Tally()
    _count_unused(reader, {}, {"/imu": object()}, tally)
    assert tally.unused == Counter({"/chatter": 4})
    entry: dict = {"messages": 10, "extracted": 0, "dropped": 0, "reasons": {}}
    warnings: list[str] = []
    _unused_entry(entry, "/chatter", 10, tally.unused, warnings)
    assert entry["reasons"] == {"unused_topic": 4, "not_yielded": 6} and entry["dropped"] == 10
    assert warnings == ["/chatter: the log's metadata promises 10 messages but the reader yielded 4"]
    ros1 = _Tally()
    _count_unused(SimpleNamespace(is_ros1=True, topics=topics, messages=None), {}, {}, ros1)
    assert ros1.unused is None  # a ROS1 bag's counts are its index's: nothing to check
