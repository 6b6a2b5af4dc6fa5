"""extract --start/--end (relative to the log's first message, or absolute stamps) and --topics/--exclude-topics."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from costmap_data.bags.config import ExtractConfig, topic_selected
from costmap_data.cli.main import app
from tests.bags.bagfixtures import CAMERA, IMU, T0, make_log

runner = CliRunner()


def _report(data: Path) -> dict:
    return json.loads((data / "raw" / "run1" / "extract_report.json").read_text())


def test_window_and_globs_units() -> None:
    cfg = ExtractConfig(start=0.1, end=0.2)
    assert cfg.window_ns(5_000_000_000) == (5_100_000_000, 5_200_000_000)
    absolute = ExtractConfig(start=1.7e9, end=1.7e9 + 2)
    assert absolute.window_ns(123) == (1_700_000_000_000_000_000, 1_700_000_002_000_000_000)
    assert ExtractConfig().window_ns(0) is None
    with pytest.raises(ValueError, match="must be after start"):
        ExtractConfig(start=2.0, end=1.0)
    assert topic_selected("/left_camera/image", ["/left_camera/*"], [])
    assert not topic_selected("/right_camera/image", ["/left_camera/*"], [])
    assert not topic_selected("/left_camera/thumb", [], ["*thumb*"])


def test_extract_time_window(tmp_path: Path) -> None:
    syn = make_log(tmp_path / "bags", "ros1")
    data = tmp_path / "DATA"
    # first message at T0 + 3 ms; camera every 50 ms (frame 2 truncated), IMU every 25 ms
    res = runner.invoke(app, ["extract", str(syn.path), "--out", str(data), "--start", "0.1", "--end", "0.2"])
    assert res.exit_code == 0, res.output
    rep = _report(data)
    cam, imu = rep["topics"][CAMERA], rep["topics"][IMU]
    assert cam["extracted"] == 2 and cam["reasons"]["outside_window"] == 3  # frames 3, 4 kept; 2 is corrupt
    assert imu["extracted"] == 5 and imu["reasons"]["outside_window"] == 5
    assert cam["messages"] == cam["extracted"] + cam["dropped"]
    lo, hi = rep["time_range_ns"]
    assert T0 + 100_000_000 <= lo and hi <= T0 + 203_000_000
    start_abs = (T0 + 150_000_000) / 1e9  # an absolute stamp (float seconds: ~0.2 us steps): frames 3, 4, 5
    res = runner.invoke(app, ["extract", str(syn.path), "--out", str(tmp_path / "D2"), "--start", f"{start_abs:.3f}"])
    assert res.exit_code == 0, res.output
    assert _report(tmp_path / "D2")["topics"][CAMERA]["extracted"] == 3
    res = runner.invoke(app, ["extract", str(syn.path), "--out", str(tmp_path / "D3"), "--start", "2", "--end", "1"])
    assert res.exit_code == 2 and "must be after start" in res.output


def test_extract_topic_filters(tmp_path: Path) -> None:
    syn = make_log(tmp_path / "bags", "ros1")
    data = tmp_path / "DATA"
    res = runner.invoke(app, ["extract", str(syn.path), "--out", str(data), "--exclude-topics", "/left_camera/*"])
    assert res.exit_code == 0, res.output
    rep = _report(data)
    assert rep["topics"][CAMERA]["reasons"] == {"unused_topic": 6} and rep["topics"][IMU]["extracted"] == 10
    assert any("no topic of the expected type for: camera, camera_info" in w for w in rep["warnings"])
    res = runner.invoke(app, ["info", "--json", str(syn.path), "--topics", "/imu/*,/left_camera/*"])
    roles = json.loads(res.stdout)["bags"][0]["roles"]
    assert roles["imu"]["topic"] == IMU and roles["camera"]["topic"] == CAMERA and roles["gps"]["topic"] is None


def test_extract_two_cameras_one_frames_set_each(tmp_path: Path) -> None:
    from costmap_data.shards.reader import open_shard
    from tests.bags.bagfixtures import make_typestore, messages, write_ros1

    store = make_typestore("ros1_noetic")
    msgs, _ = messages(store)
    right = "/right_camera/image_color/compressed"
    msgs += [(right, t + 1_000_000, m) for topic, t, m in msgs if topic == CAMERA]
    msgs.sort(key=lambda x: x[1])
    path = tmp_path / "run1.bag"
    write_ros1(path, msgs, store)
    data = tmp_path / "DATA"
    res = runner.invoke(app, ["extract", str(path), "--out", str(data), "--camera-topic", f"{CAMERA},{right}"])
    assert res.exit_code == 0, res.output
    run = data / "raw" / "run1"
    rep = _report(data)
    assert rep["cameras"] == {CAMERA: ".", right: "cameras/right_camera"}
    assert rep["topics"][right]["extracted"] == 5 and rep["topics"][CAMERA]["extracted"] == 5
    with open_shard(run / "frames-00000.h5") as left_set, open_shard(run / "cameras" / "right_camera" /
                                                                       "frames-00000.h5") as right_set:
        assert left_set.frames == right_set.frames == 5
        assert (right_set.read("log_time_ns") - left_set.read("log_time_ns") == 1_000_000).all()
    res = runner.invoke(app, ["extract", str(path), "--out", str(tmp_path / "D2"), "--camera-topic",
                              f"{CAMERA},/imu/imu"])
    assert res.exit_code == 9 and "not an image" in res.output
