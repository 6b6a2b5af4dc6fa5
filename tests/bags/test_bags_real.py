"""Every real log in ../shared/real/bags (copied to tmp_path): counts match an independent count; broken logs
give a clear reason and do not stop the others."""

from __future__ import annotations

import json
import shutil
import sqlite3
from collections import Counter
from pathlib import Path

import cv2
import hdf5plugin  # noqa: F401  (zstd filter for datasets read straight through h5py)
import numpy as np
import pytest

from costmap_data.bags.config import ExtractConfig, InfoConfig
from costmap_data.bags.discover import BagKind, discover
from costmap_data.bags.extract import REPORT, extract
from costmap_data.bags.info import bag_info
from costmap_data.bags.reader import BagReadError
from costmap_data.shards.layout import FRAMES, SERIES
from costmap_data.shards.reader import list_shards, open_shard
from tests.bags.bagfixtures import REAL

BROKEN = {  # run id -> what the one-line reason must say
    "invalid": "truncated or its index is damaged",
    "empty-file": "the file is empty",
    "bag-with-empty-message-definition": "does not match the checksum",
    "mcap-wrong_rmw_test": "unsupported serialization format",
    "sqlite3-wrong_rmw_test": "unsupported serialization format",
    **{name: "not a ROS bag" for name in (
        "NoData", "NoData-st-sum", "OneMessage", "OneMessage-st-sum", "OneMessage-ch-chx-mx-pad-rch-rsh-st-sum",
        "TenMessages", "TenMessages-st-sum", "TenMessages-ch-chx-mx-pad-rch-rsh-st-sum")},
}


@pytest.fixture(scope="module")
def real_bags(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = REAL / "bags"
    if not src.is_dir():
        pytest.skip(f"../shared/real not present: {src} (real-log tests need it)")
    dst = tmp_path_factory.mktemp("real") / "bags"
    shutil.copytree(src, dst)
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return dst


def independent_counts(kind: BagKind, paths: tuple[Path, ...], tmp: Path) -> Counter[str]:
    """Messages per topic, counted without costmap_data: rosbags' own readers or SQL on the storage files."""
    counts: Counter[str] = Counter()
    if kind is BagKind.ros1:
        from rosbags.rosbag1 import Reader

        with Reader(paths[0]) as r:
            counts.update(c.topic for c, _, _ in r.messages())
    elif kind is BagKind.rosbag2:
        from rosbags.rosbag2 import Reader as Reader2

        with Reader2(paths[0]) as r:
            counts.update(c.topic for c, _, _ in r.messages())
    else:
        from backports import zstd

        for p in paths:
            db = p
            if p.name.endswith(".zstd"):
                db = tmp / p.name.removesuffix(".zstd")
                db.write_bytes(zstd.decompress(p.read_bytes()))
            with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as con:
                rows = con.execute("SELECT t.name, count(*) FROM messages m JOIN topics t ON m.topic_id = t.id "
                                   "GROUP BY t.name").fetchall()
            counts.update(dict(rows))
    return counts


def test_every_real_log(real_bags: Path, tmp_path: Path) -> None:
    sources = {s.run_id: s for s in discover([real_bags])}
    assert set(BROKEN) <= set(sources)
    result = extract([real_bags], tmp_path / "DATA", ExtractConfig(), workers=2)
    status = {r.run_id: r for r in result.runs}
    for run_id, needle in BROKEN.items():
        run = status[run_id]
        assert run.status == "failed", run_id
        assert needle in run.error and str(sources[run_id].root) in run.error, run.error
        assert "\n" not in run.error
        assert not (tmp_path / "DATA" / "raw" / run_id).exists()
    valid = [r for r in result.runs if r.run_id not in BROKEN]
    assert len(valid) == 14 and all(r.status == "done" for r in valid), [(r.run_id, r.error) for r in valid]
    for run in valid:
        src = sources[run.run_id]
        report = json.loads((tmp_path / "DATA" / "raw" / run.run_id / REPORT).read_text())
        expect = independent_counts(src.kind, src.paths, tmp_path)
        got = {t: e["messages"] for t, e in report["topics"].items() if e["messages"]}
        assert got == dict(expect), run.run_id
        for entry in report["topics"].values():
            assert entry["messages"] == entry["extracted"] + entry["dropped"]
    assert not [p for p in (tmp_path / "DATA" / "raw").iterdir() if p.name.startswith(".")]

    # the robot_localization log: every IMU and odometry message extracted, stamps sorted
    with open_shard(tmp_path / "DATA" / "raw" / "test2" / SERIES) as sh:
        imu, odom = sh.group("imu"), sh.group("odom")
        assert imu["stamp_ns"].shape == (3061,) and odom["stamp_ns"].shape == (3060,)
        assert (np.diff(imu["stamp_ns"][:]) > 0).all()
        assert odom.attrs["child_frame_id"] == "base_link"
    # the Spot camera frame: rgb8 640x480 stored losslessly as PNG in BGR order
    from rosbags.highlevel import AnyReader

    with AnyReader([sources["raw"].paths[0]]) as r:
        (conn, _, data), = list(r.messages())
        msg = r.deserialize(data, conn.msgtype)
    rgb = np.asarray(msg.data, np.uint8).reshape(480, msg.step)[:, : 640 * 3].reshape(480, 640, 3)
    with open_shard(list_shards(tmp_path / "DATA" / "raw" / "raw", FRAMES)[0]) as sh:
        (png,) = sh.read("image")
        assert sh.read("width").tolist() == [640] and sh.read("height").tolist() == [480]
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED),
                                  rgb[:, :, ::-1])


def test_info_on_real_logs(real_bags: Path) -> None:
    sources = {s.run_id: s for s in discover([real_bags])}
    info = bag_info(sources["test2"], InfoConfig())
    stats = {t.topic: t for t in info.topics}
    assert stats["/imu/data"].messages == stats["/imu/data"].read == 3061
    assert stats["/imu/data"].rate_hz == pytest.approx(50.0, rel=0.01)
    assert info.roles["imu"]["topic"] == "/imu/data"
    assert info.roles["odom"]["topic"] == "/jackal_velocity_controller/odom"
    wbag = bag_info(sources["sqlite3-wbag"], InfoConfig())  # no embedded definitions: default typestore
    assert sum(t.read for t in wbag.topics) == 6074
    with pytest.raises(BagReadError, match="not a ROS bag"):
        bag_info(sources["OneMessage"], InfoConfig())
