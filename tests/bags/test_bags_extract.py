"""extract on synthetic logs in every format: every frame and message, bit-exact JPEG bytes, stamps, report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from costmap_data.bags.config import ExtractConfig
from costmap_data.bags.extract import REPORT, extract
from costmap_data.bags.reader import make_typestore
from costmap_data.shards.layout import FRAMES, SERIES
from costmap_data.shards.reader import list_shards, open_shard
from tests.bags.bagfixtures import (
    CAMERA,
    CHASSIS,
    GPS,
    IMU,
    LOG_DELAY,
    ODOM,
    T0,
    TYPES,
    build,
    make_log,
    stamp,
    write_ros1,
)

FORMATS = ["ros1", "sqlite3", "mcap", "mcap_ros1", "sqlite3_zstd_message"]


def read_frames(run_dir: Path) -> dict[str, list]:
    out: dict[str, list] = {k: [] for k in ("stamp_ns", "header_stamp_ns", "log_time_ns", "image", "width")}
    for path in list_shards(run_dir, FRAMES):
        with open_shard(path, "costmap-data/raw-frames") as sh:
            for k in out:
                value = sh.read(k)
                out[k].extend(value if isinstance(value, list) else value.tolist())
            assert sh.attrs["topic"] == CAMERA and sh.attrs["frame_id"] == "left_camera"
    return out


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_frame_and_message_extracted(tmp_path: Path, fmt: str) -> None:
    syn = make_log(tmp_path / "bags", fmt)
    result = extract([tmp_path / "bags"], tmp_path / "DATA", ExtractConfig())
    (run,) = result.runs
    assert run.status == "done", run.error
    run_dir = tmp_path / "DATA" / "raw" / "run1"
    frames = read_frames(run_dir)
    assert frames["image"] == [b for _, b in syn.frames]  # bit-exact, corrupt one dropped
    assert frames["stamp_ns"] == [t for t, _ in syn.frames] == frames["header_stamp_ns"]
    assert frames["log_time_ns"] == [t + LOG_DELAY for t, _ in syn.frames]
    assert set(frames["width"]) == {64}

    with open_shard(run_dir / SERIES, "costmap-data/raw-series") as sh:
        imu, gps, odom, chassis, info = (sh.group(g) for g in ("imu", "gps", "odom", "chassis", "camera_info"))
        assert imu["stamp_ns"].shape == (10,) and imu["orientation"].shape == (10, 4)
        np.testing.assert_allclose(imu["angular_velocity"][:, 2], syn.imu_gyro_z)
        np.testing.assert_allclose(imu["orientation"][0], [0, 0, 0, 1])
        np.testing.assert_array_equal(np.diff(imu["stamp_ns"][:]), 25_000_000)
        assert imu["stamp_ns"][0] == T0 and imu.attrs["topic"] == IMU
        np.testing.assert_allclose(gps["latitude"][:], syn.gps_lat)
        assert gps["status"].dtype == np.int8 and list(gps["status"][:]) == [2, 2, 2]
        assert gps["service"].dtype == np.uint16 and gps["position_covariance"].shape == (3, 9)
        np.testing.assert_allclose(odom["position"][:, 0], np.arange(5.0))
        assert odom["pose_covariance"].shape == (5, 36)
        assert odom.attrs["frame_id"] == "odom" and odom.attrs["child_frame_id"] == "base_link"
        np.testing.assert_allclose(chassis["steering"][:], syn.steering)
        np.testing.assert_allclose(chassis["throttle"][:], 0.3)
        assert "front_brake" in chassis and chassis["autonomousEnabled"][:].all()
        assert info["K"].shape == (2, 9) and info["P"].shape == (2, 12) and info["D"].shape == (2, 5)
        assert info["K"][0, 0] == pytest.approx(817.5) and info.attrs["distortion_model"] == "plumb_bob"

    from costmap_data.shards.validate import validate_shard

    for shard in [*list_shards(run_dir, FRAMES), run_dir / SERIES]:
        assert validate_shard(shard) == [], shard  # JSON Schema, frame counts, recorded checksums

    report = json.loads((run_dir / REPORT).read_text())
    assert report["source"] == str(syn.path)
    assert set(report) == {"source", "topics", "time_range_ns", "warnings"}
    cam = report["topics"][CAMERA]
    assert cam == {"type": TYPES[CAMERA], "messages": 6, "extracted": 5, "dropped": 1,
                   "reasons": {"corrupt_image": 1}}
    for topic, count in syn.counts.items():
        entry = report["topics"][topic]
        assert entry["messages"] == count
        assert entry["messages"] == entry["extracted"] + entry["dropped"]
        if topic != CAMERA:
            assert entry["extracted"] == count and entry["dropped"] == 0
    assert report["time_range_ns"][0] == T0
    assert any("corrupt_image" in w for w in report["warnings"])


def test_use_log_time(tmp_path: Path) -> None:
    syn = make_log(tmp_path / "bags", "ros1")
    extract([syn.path], tmp_path / "DATA", ExtractConfig(use_log_time=True))
    frames = read_frames(tmp_path / "DATA" / "raw" / "run1")
    assert frames["stamp_ns"] == [t + LOG_DELAY for t, _ in syn.frames]
    assert frames["header_stamp_ns"] == [t for t, _ in syn.frames]
    with open_shard(tmp_path / "DATA" / "raw" / "run1" / SERIES) as sh:
        assert sh.group("imu")["stamp_ns"][0] == T0 + LOG_DELAY


def test_out_of_order_and_duplicate_stamps_sorted_and_reported(tmp_path: Path) -> None:
    store = make_typestore("ros1_noetic")
    from tests.bags.bagfixtures import jpeg

    # header stamps (ms): 0, 20, 10, 10, 30 logged in this order; IMU: 0, 5, 5, 3
    msgs = []
    cam_ms = [0, 20, 10, 10, 30]
    for i, ms in enumerate(cam_ms):
        msgs.append((CAMERA, T0 + i * 100_000_000, build(store, TYPES[CAMERA], {
            **stamp(T0 + ms * 1_000_000), "format": "jpeg", "data": np.frombuffer(jpeg(i), np.uint8)})))
    for i, ms in enumerate([0, 5, 5, 3]):
        msgs.append((IMU, T0 + i * 100_000_000 + 1, build(store, TYPES[IMU], {
            **stamp(T0 + ms * 1_000_000), "angular_velocity.x": float(i)})))
    msgs.sort(key=lambda m: m[1])
    (tmp_path / "bags").mkdir()
    write_ros1(tmp_path / "bags" / "jumbled.bag", msgs, store)
    extract([tmp_path / "bags"], tmp_path / "DATA", ExtractConfig())
    run_dir = tmp_path / "DATA" / "raw" / "jumbled"
    paths = list_shards(run_dir, FRAMES)
    with open_shard(paths[0]) as sh:
        frames = {"stamp_ns": sh.read("stamp_ns").tolist(), "image": sh.read("image")}
    assert frames["stamp_ns"] == [T0 + ms * 1_000_000 for ms in (0, 10, 20, 30)]
    assert frames["image"] == [jpeg(0), jpeg(2), jpeg(1), jpeg(4)]  # of the two 10 ms frames the first logged
    with open_shard(run_dir / SERIES) as sh:
        imu = sh.group("imu")
        assert imu["stamp_ns"][:].tolist() == [T0 + ms * 1_000_000 for ms in (0, 3, 5)]
        assert imu["angular_velocity"][:, 0].tolist() == [0.0, 3.0, 1.0]
    report = json.loads((run_dir / REPORT).read_text())
    assert report["topics"][CAMERA]["reasons"] == {"duplicate_stamp": 1}
    assert report["topics"][IMU]["reasons"] == {"duplicate_stamp": 1}
    assert report["topics"][IMU]["extracted"] == 3
    assert any(f"{CAMERA}: 1 message(s) out of stamp order" in w for w in report["warnings"])
    assert any(f"{IMU}: 1 duplicate stamp" in w for w in report["warnings"])
    assert not list(run_dir.glob(".unsorted"))


def test_output_independent_of_workers_and_rerun_skips(tmp_path: Path) -> None:
    make_log(tmp_path / "bags", "ros1", name="a")
    make_log(tmp_path / "bags", "sqlite3", name="b", n_frames=4)

    def content(data: Path) -> dict[str, object]:
        import h5py

        out: dict[str, object] = {}
        for f in sorted(data.rglob("*.h5")):
            items: dict[str, object] = {}

            def grab(name: str, obj: object, items: dict[str, object] = items) -> None:
                if isinstance(obj, h5py.Dataset):
                    items[name] = [bytes(x) if hasattr(x, "tobytes") else x for x in obj[()]] \
                        if obj.dtype.kind == "O" else obj[()].tolist()
                items[name + "@attrs"] = {k: str(v) for k, v in obj.attrs.items()}

            with h5py.File(f) as h5:
                h5.visititems(grab)
                items["@root"] = {k: str(v) for k, v in h5.attrs.items() if k not in ("created_ns", "set_id")}
            out[str(f.relative_to(data))] = items
        for f in sorted(data.rglob(REPORT)):
            out[str(f.relative_to(data))] = f.read_text()
        return out

    r1 = extract([tmp_path / "bags"], tmp_path / "D1", ExtractConfig(), workers=1)
    r2 = extract([tmp_path / "bags"], tmp_path / "D2", ExtractConfig(), workers=2)
    assert [r.status for r in r1.runs] == [r.status for r in r2.runs] == ["done", "done"]
    c1, c2 = content(tmp_path / "D1"), content(tmp_path / "D2")
    assert c1.keys() == c2.keys() and len(c1) == 6
    assert c1 == c2
    again = extract([tmp_path / "bags"], tmp_path / "D1", ExtractConfig(), workers=1)
    assert [r.status for r in again.runs] == ["skipped", "skipped"]
    changed = extract([tmp_path / "bags"], tmp_path / "D1", ExtractConfig(image_check="header"), workers=1)
    assert [r.status for r in changed.runs] == ["done", "done"]
    assert not [p for p in (tmp_path / "D1" / "raw").iterdir() if p.name.startswith(".")]


def test_raw_image_bag_and_chassis_override(tmp_path: Path) -> None:
    store = make_typestore("ros1_noetic")
    rgb = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    msgs = [("/cam/image_raw", T0 + i, build(store, "sensor_msgs/msg/Image", {
        **stamp(T0 + i * 1000), "height": 4, "width": 6, "encoding": "rgb8", "step": 18,
        "data": rgb.reshape(-1)})) for i in range(3)]
    msgs.append((CHASSIS, T0 + 5, build(store, TYPES[CHASSIS], {**stamp(T0), "steering": 0.25})))
    (tmp_path / "bags").mkdir()
    write_ros1(tmp_path / "bags" / "raw.bag", msgs, store)
    extract([tmp_path / "bags"], tmp_path / "DATA", ExtractConfig())
    run_dir = tmp_path / "DATA" / "raw" / "raw"
    import cv2

    with open_shard(list_shards(run_dir, FRAMES)[0]) as sh:
        images = sh.read("image")
        assert sh.read("image_format") == ["png"] * 3
        decoded = cv2.imdecode(np.frombuffer(images[0], np.uint8), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(decoded, rgb[:, :, ::-1])  # stored as BGR-order PNG, lossless
    report = json.loads((run_dir / REPORT).read_text())
    assert report["topics"][CHASSIS]["extracted"] == 1
    assert report["topics"]["/cam/image_raw"]["extracted"] == 3


def test_failed_bag_leaves_nothing_and_others_written(tmp_path: Path) -> None:
    make_log(tmp_path / "bags", "ros1", name="good")
    (tmp_path / "bags" / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 100)
    (tmp_path / "bags" / "other.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x01" + (8).to_bytes(8, "little")
                                                   + (0).to_bytes(4, "little") + (0).to_bytes(4, "little"))
    result = extract([tmp_path / "bags"], tmp_path / "DATA", ExtractConfig(), workers=2)
    status = {r.run_id: r.status for r in result.runs}
    assert status == {"good": "done", "broken": "failed", "other": "failed"}
    assert "not a ROS bag" in result.failed["other"] and "other.mcap" in result.failed["other"]
    assert "broken.bag" in result.failed["broken"]
    assert sorted(p.name for p in (tmp_path / "DATA" / "raw").iterdir()) == ["good"]


def test_autorally_topics_detected_among_distractors(tmp_path: Path) -> None:
    from costmap_data.bags.config import TopicRoles
    from costmap_data.bags.detect import TopicRoleError, choose_roles
    from costmap_data.bags.reader import TopicMeta

    topics = {t: TopicMeta(t, ty, 10) for t, ty in TYPES.items()}
    topics["/right_camera/image_color/compressed"] = TopicMeta("/right_camera/image_color/compressed",
                                                               TYPES[CAMERA], 10)
    topics["/right_camera/camera_info"] = TopicMeta("/right_camera/camera_info", "sensor_msgs/msg/CameraInfo", 10)
    topics["/left_camera/image_color"] = TopicMeta("/left_camera/image_color", "sensor_msgs/msg/Image", 99)
    topics["/gpsBaseStatus"] = TopicMeta("/gpsBaseStatus", TYPES[GPS], 50)
    topics["/ground_truth/state"] = TopicMeta("/ground_truth/state", TYPES[ODOM], 50)
    roles = choose_roles(topics, TopicRoles())
    assert {r: c.topic for r, c in roles.items()} == {
        "camera": CAMERA, "camera_info": "/left_camera/camera_info", "imu": IMU, "gps": GPS, "odom": ODOM,
        "chassis": CHASSIS}
    assert choose_roles(topics, TopicRoles(gps="/gpsBaseStatus"))["gps"].how == "override"
    with pytest.raises(TopicRoleError, match="'/nope'.*not in this log"):
        choose_roles(topics, TopicRoles(imu="/nope"))
    with pytest.raises(TopicRoleError, match="cannot use"):
        choose_roles(topics, TopicRoles(imu=GPS))


@pytest.mark.parametrize("ros1", [True, False])
@pytest.mark.parametrize("frame_id", ["", "i", "imu", "imu_link", "base_imu_x"])
def test_imu_fast_path_equals_generic_rows(ros1: bool, frame_id: str) -> None:
    from costmap_data.bags.series import imu_row, parse_imu

    store = make_typestore("ros1_noetic" if ros1 else "ros2_humble")
    rng = np.random.default_rng(len(frame_id))
    msg = build(store, TYPES[IMU], {
        **stamp(T0 + 987), "header.frame_id": frame_id, "orientation.x": 0.1, "orientation.w": 0.99,
        "angular_velocity.y": -0.5, "linear_acceleration.z": 9.81,
        "orientation_covariance": rng.normal(size=9), "angular_velocity_covariance": rng.normal(size=9),
        "linear_acceleration_covariance": rng.normal(size=9)})
    raw = (store.serialize_ros1 if ros1 else store.serialize_cdr)(msg, TYPES[IMU])
    header_ns, fid, row = parse_imu(raw, ros1)
    assert header_ns == T0 + 987 and fid == frame_id
    expect = imu_row(msg)
    assert row.keys() == expect.keys()
    for key in row:
        np.testing.assert_array_equal(row[key], expect[key])
    with pytest.raises(ValueError):
        parse_imu(raw[:-8], ros1)


def test_metadata_promising_more_than_reader_yields_is_a_warning(tmp_path: Path) -> None:
    import yaml

    syn = make_log(tmp_path / "bags", "sqlite3")
    meta_path = syn.path / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    for entry in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if entry["topic_metadata"]["name"] == GPS:
            entry["message_count"] = 7  # the storage holds 3
    meta_path.write_text(yaml.safe_dump(meta))
    (run,) = extract([syn.path], tmp_path / "DATA", ExtractConfig()).runs
    report = json.loads((tmp_path / "DATA" / "raw" / "run1" / REPORT).read_text())
    assert report["topics"][GPS] == {"type": TYPES[GPS], "messages": 7, "extracted": 3, "dropped": 4,
                                     "reasons": {"not_yielded": 4}}
    warning = f"{GPS}: the log's metadata promises 7 messages but the reader yielded 3"
    assert any(w.startswith(warning) for w in report["warnings"])
    assert any(w.startswith(warning) for w in run.warnings)  # the CLI prints these


def test_undecodable_message_dropped_rest_extracted(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer

    store = make_typestore("ros1_noetic")
    good = build(store, TYPES[CHASSIS], {**stamp(T0), "steering": 0.5})
    (tmp_path / "bags").mkdir()
    with Writer(tmp_path / "bags" / "bad.bag") as w:
        conn = w.add_connection(CHASSIS, TYPES[CHASSIS], typestore=store)
        w.write(conn, T0, store.serialize_ros1(good, TYPES[CHASSIS]))
        w.write(conn, T0 + 1, b"\x01\x02\x03")  # cut-off payload
        w.write(conn, T0 + 2, store.serialize_ros1(build(store, TYPES[CHASSIS], {**stamp(T0 + 5)}), TYPES[CHASSIS]))
    (run,) = extract([tmp_path / "bags"], tmp_path / "DATA", ExtractConfig()).runs
    assert run.status == "done"
    report = json.loads((tmp_path / "DATA" / "raw" / "bad" / REPORT).read_text())
    assert report["topics"][CHASSIS]["extracted"] == 2
    assert report["topics"][CHASSIS]["reasons"] == {"undecodable": 1}
    assert any("could not be decoded" in w for w in report["warnings"])


@pytest.mark.parametrize("compression", ["file", "message"])
def test_bare_storage_files_without_metadata(tmp_path: Path, compression: str) -> None:
    from tests.bags.bagfixtures import messages, write_ros2

    store = make_typestore("ros2_humble")
    msgs, syn = messages(store)
    write_ros2(tmp_path / "rec", msgs, store, "sqlite3", compression)
    (tmp_path / "rec" / "metadata.yaml").unlink()  # as if the recorder died: `ros2 bag reindex` territory
    files = sorted(p.name for p in (tmp_path / "rec").iterdir())
    assert files == (["rec.db3.zstd"] if compression == "file" else ["rec.db3"])
    (run,) = extract([tmp_path / "rec"], tmp_path / "DATA", ExtractConfig()).runs
    assert run.status == "done", run.error
    assert run.frames == 5 and run.series["imu"] == 10
    assert frames_equal(tmp_path / "DATA" / "raw" / "rec", syn)
    assert any("ros2 bag reindex" in w for w in run.warnings)


def frames_equal(run_dir: Path, syn) -> bool:
    frames = read_frames(run_dir)
    return frames["image"] == [b for _, b in syn.frames] and frames["stamp_ns"] == [t for t, _ in syn.frames]


@pytest.mark.parametrize("fmt,needle", [("ros1", "truncated or its index is damaged"),
                                        ("mcap_ros1", "truncated or corrupt"),
                                        ("mcap", "truncated or corrupt"),
                                        ("sqlite3", "SQLite storage file is corrupt")])
def test_truncated_logs_fail_with_a_reason(tmp_path: Path, fmt: str, needle: str) -> None:
    syn = make_log(tmp_path / "bags", fmt, name="cut")
    files = [syn.path] if syn.path.is_file() else sorted(p for p in syn.path.iterdir() if p.suffix != ".yaml")
    data = files[0].read_bytes()
    files[0].write_bytes(data[: len(data) // 2])
    make_log(tmp_path / "bags", "ros1", name="fine")
    result = extract([tmp_path / "bags"], tmp_path / "DATA", ExtractConfig())
    assert {r.run_id: r.status for r in result.runs} == {"cut": "failed", "fine": "done"}
    assert needle in result.failed["cut"] and str(syn.path) in result.failed["cut"]
    assert sorted(p.name for p in (tmp_path / "DATA" / "raw").iterdir()) == ["fine"]
