"""info and extract through the CLI: exit codes, messages, --json, overrides, --keep-going."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from costmap_data.cli.main import app
from tests.bags.bagfixtures import CAMERA, GPS, IMU, make_log

runner = CliRunner()


def test_info_json_and_overrides(tmp_path: Path) -> None:
    syn = make_log(tmp_path / "bags", "mcap")
    res = runner.invoke(app, ["info", "--json", str(syn.path)])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    (bag,) = doc["bags"]
    assert bag["roles"]["camera"]["topic"] == CAMERA and bag["roles"]["gps"]["topic"] == GPS
    stats = {t["topic"]: t for t in bag["topics"]}
    assert stats[IMU]["messages"] == 10 and stats[IMU]["rate_hz"] > 39
    res = runner.invoke(app, ["info", str(syn.path), "--imu-topic", "/missing"])
    assert res.exit_code == 9
    assert "imu topic '/missing' (given as an override) is not in this log" in res.output
    topic_map = tmp_path / "map.yaml"
    topic_map.write_text("wheels: /x\n")
    res = runner.invoke(app, ["info", str(syn.path), "--topic-map", str(topic_map)])
    assert res.exit_code == 2 and "unknown role(s) wheels" in res.output


def test_info_table(tmp_path: Path) -> None:
    syn = make_log(tmp_path / "bags", "ros1")
    res = runner.invoke(app, ["info", str(syn.path)])
    assert res.exit_code == 0, res.output
    assert "/pose_estimate" in res.stdout and "[auto]" in res.stdout


def test_extract_exit_codes_and_keep_going(tmp_path: Path) -> None:
    make_log(tmp_path / "bags", "sqlite3", name="good")
    (tmp_path / "bags" / "cut.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 50)
    args = ["extract", str(tmp_path / "bags"), "--out", str(tmp_path / "DATA"), "--workers", "1"]
    res = runner.invoke(app, args)
    assert res.exit_code == 9, res.output
    assert "FAILED" in res.output and "cut.bag" in res.output
    assert "1 of 2 log(s) failed (cut" in res.output
    assert (tmp_path / "DATA" / "raw" / "good" / "series.h5").is_file()
    res = runner.invoke(app, [*args, "--keep-going"])
    assert res.exit_code == 0, res.output
    assert "skipped good: up to date" in res.output and "--keep-going" in res.output
    res = runner.invoke(app, ["extract", str(tmp_path / "nothing"), "--out", str(tmp_path / "D2")])
    assert res.exit_code == 3 and "input does not exist" in res.output
    res = runner.invoke(app, [*args, "--typestore", "ros9"])
    assert res.exit_code == 2 and "unknown typestore 'ros9'" in res.output


def test_extract_two_workers_with_progress(tmp_path: Path) -> None:
    make_log(tmp_path / "bags", "ros1", name="a")
    make_log(tmp_path / "bags", "mcap_ros1", name="b", n_frames=3, corrupt_index=9)
    res = runner.invoke(app, ["extract", str(tmp_path / "bags"), "--out", str(tmp_path / "DATA"), "-j", "2"])
    assert res.exit_code == 0, res.output
    assert "done    a: 5 frames" in res.output and "done    b: 3 frames" in res.output
    assert "with 2 worker(s)" in res.output


def test_extract_config_file_and_topic_override(tmp_path: Path) -> None:
    from costmap_data.shards.reader import open_shard

    syn = make_log(tmp_path / "bags", "ros1")
    cfg = tmp_path / "extract.yaml"
    cfg.write_text("use_log_time: true\nimage_check: header\ntopics:\n  gps: /gpsRoverStatus\n")
    res = runner.invoke(app, ["extract", str(syn.path), "--out", str(tmp_path / "DATA"), "--config", str(cfg),
                              "--imu-topic", IMU])
    assert res.exit_code == 0, res.output
    run_dir = tmp_path / "DATA" / "raw" / "run1"
    stage = json.loads((run_dir / "stage.json").read_text())
    assert stage["config"]["use_log_time"] is True and stage["config"]["image_check"] == "header"
    assert stage["config"]["topics"]["gps"] == GPS and stage["config"]["topics"]["imu"] == IMU
    with open_shard(run_dir / "frames-00000.h5") as sh:
        assert (sh.read("stamp_ns") == sh.read("log_time_ns")).all()
    cfg.write_text("no_such_field: 1\n")
    res = runner.invoke(app, ["extract", str(syn.path), "--out", str(tmp_path / "DATA"), "--config", str(cfg)])
    assert res.exit_code == 2 and "no_such_field" in res.output
    for bad, text in (("topics: /imu/imu\n", "'topics' must map roles"), ("topics:\n  lidar: /x\n", "lidar")):
        cfg.write_text(bad)
        res = runner.invoke(app, ["extract", str(syn.path), "--out", str(tmp_path / "D2"), "--config", str(cfg)])
        assert res.exit_code == 2 and text in res.output, res.output
        assert not (tmp_path / "D2").exists()


def test_extract_workers_zero_means_one_per_core_and_negative_is_refused(tmp_path: Path) -> None:
    """``--workers 0`` means one per core, as for synth, sync and label; a negative count names the flag."""
    syn = make_log(tmp_path / "bags", "ros1")
    res = runner.invoke(app, ["extract", str(syn.path), "--out", str(tmp_path / "DATA"), "--workers", "0"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "DATA" / "raw").is_dir()
    res = runner.invoke(app, ["extract", str(syn.path), "--out", str(tmp_path / "D2"), "--workers", "-1"])
    assert res.exit_code == 2
    assert "--workers must be 0 (one per core) or more, got -1" in res.output
