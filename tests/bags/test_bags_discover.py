"""Discovery: files and folders mixed, rosbag2 folders, split bare storage files, run ids."""

from __future__ import annotations

from pathlib import Path

import pytest

from costmap_data.bags.discover import BagKind, discover
from costmap_data.errors import InputError


def test_mixed_inputs_kinds_and_unique_run_ids(tmp_path: Path) -> None:
    (tmp_path / "a" / "wbag").mkdir(parents=True)
    (tmp_path / "a" / "wbag" / "metadata.yaml").write_text("x")
    (tmp_path / "a" / "wbag" / "wbag_0.db3").write_bytes(b"")
    (tmp_path / "b" / "wbag").mkdir(parents=True)
    (tmp_path / "b" / "wbag" / "metadata.yaml").write_text("x")
    (tmp_path / "b" / "drive.bag").write_bytes(b"#ROSBAG V2.0\n")
    (tmp_path / "b" / "LICENSE").write_text("x")
    (tmp_path / "split").mkdir()
    for i in range(3):
        (tmp_path / "split" / f"rec_{i}.db3.zstd").write_bytes(b"")
    (tmp_path / "split" / "rec_0.db3-wal").write_bytes(b"")
    (tmp_path / "ros1.mcap").write_bytes(b"\x89MCAP0\r\n\x01" + (8).to_bytes(8, "little") + (4).to_bytes(4, "little")
                                         + b"ros1" + (0).to_bytes(4, "little"))
    (tmp_path / "other.mcap").write_bytes(b"\x89MCAP0\r\n\x01" + (4).to_bytes(8, "little")
                                          + (0).to_bytes(4, "little"))
    sources = discover([tmp_path / "a", tmp_path / "b", tmp_path / "split", tmp_path / "ros1.mcap",
                        tmp_path / "other.mcap", tmp_path / "a" / "wbag" / "wbag_0.db3"])
    by_id = {s.run_id: s for s in sources}
    assert sorted(by_id) == ["a-wbag", "b-wbag", "drive", "other", "rec", "ros1"]
    assert by_id["a-wbag"].kind is BagKind.rosbag2  # the storage file named explicitly is the same recording
    assert by_id["drive"].kind is BagKind.ros1
    assert by_id["rec"].kind is BagKind.rosbag2_files and len(by_id["rec"].paths) == 3
    assert "ros2 bag reindex" in by_id["rec"].note
    assert by_id["ros1"].kind is BagKind.mcap_ros1 and by_id["other"].kind is BagKind.not_ros
    assert [s.run_id for s in discover([tmp_path / "b"])] == ["drive", "wbag"]  # stable and readable


def test_missing_input_and_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        discover([tmp_path / "nope"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no ROS1 bag, rosbag2 folder or MCAP file"):
        discover([tmp_path / "empty"])


def test_run_ids_use_the_nearest_distinguishing_folders(tmp_path: Path) -> None:
    for fmt in ("ros1", "ros2", "mcap"):
        (tmp_path / fmt / "bags").mkdir(parents=True)
        (tmp_path / fmt / "bags" / "run-000.bag").write_bytes(b"#ROSBAG V2.0\n")
    (tmp_path / "ros1" / "bags" / "run-000.mcap").write_bytes(b"")
    ids = [s.run_id for s in discover([tmp_path])]
    assert ids == ["mcap-run-000", "ros1-run-000-bag", "ros1-run-000-mcap", "ros2-run-000"]
