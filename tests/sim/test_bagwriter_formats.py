"""costmap_data.sim.bagwriter: every message kind, all three formats, read back with rosbags' AnyReader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from costmap_data.sim.bagwriter import (
    CHASSIS_STATE_MSGTYPE,
    BagFormat,
    BagWriteError,
    BagWriter,
    bag_path,
)

STAMP = 1_500_000_000_123_456_789
TOPICS = {
    "/imu/imu": "sensor_msgs/msg/Imu",
    "/gpsRoverStatus": "sensor_msgs/msg/NavSatFix",
    "/pose_estimate": "nav_msgs/msg/Odometry",
    "/chassisState": CHASSIS_STATE_MSGTYPE,
    "/left_camera/image_color/compressed": "sensor_msgs/msg/CompressedImage",
    "/left_camera/camera_info": "sensor_msgs/msg/CameraInfo",
}


def write_sample(path: Path, fmt: BagFormat) -> None:
    with BagWriter(path, fmt) as bag:
        for topic, msgtype in TOPICS.items():
            bag.add_topic(topic, msgtype)
        m = bag.messages
        for k in range(3):
            t = STAMP + k * 5_000_000
            bag.write("/imu/imu", t + 1000, m.imu(
                t, "imu", orientation=[0, 0, 0.6, 0.8], orientation_covariance=np.eye(3) * 1e-4,
                angular_velocity=[0.1, 0.2, 0.3 + k], angular_velocity_covariance=np.eye(3).ravel(),
                linear_acceleration=[0.0, 0.5, 9.8], linear_acceleration_covariance=np.zeros(9), seq=k))
            bag.write("/gpsRoverStatus", t + 2000, m.navsatfix(
                t, "gps", latitude=33.774497, longitude=-84.405001, altitude=290.5 + k, status=2, service=1,
                position_covariance=np.diag([1e-4, 1e-4, 4e-4]), position_covariance_type=2, seq=k))
            bag.write("/pose_estimate", t + 3000, m.odometry(
                t, "odom", "base_link", position=[1.0, 2.0, -0.45], orientation=[0, 0, 0, 1],
                pose_covariance=np.eye(6) * 0.01, linear_velocity=[5.0, 0.1, 0.0],
                angular_velocity=[0.0, 0.0, 0.5], twist_covariance=np.eye(6) * 0.001, seq=k))
            bag.write("/chassisState", t + 4000, m.chassis_state(
                t, "chassis", steering=-0.25, throttle=0.5, front_brake=0.0, commander="RC", seq=k))
            bag.write("/left_camera/image_color/compressed", t + 5000,
                      m.compressed_image(t, "left_camera_optical", bytes([255, 216, k, 255, 217]), seq=k))
            bag.write("/left_camera/camera_info", t + 5000, m.camera_info(
                t, "left_camera_optical", width=640, height=512, distortion_model="plumb_bob",
                D=[-0.2, 0.07, 0, 0, 0], K=np.diag([400.0, 410.0, 1.0]), R=np.eye(3),
                P=np.hstack([np.diag([400.0, 410.0, 1.0]), np.zeros((3, 1))]), seq=k))


@pytest.mark.parametrize("fmt", list(BagFormat))
def test_every_message_kind_round_trips_through_anyreader(tmp_path: Path, fmt: BagFormat) -> None:
    from rosbags.highlevel import AnyReader

    path = bag_path(tmp_path / "bags", "run-000", fmt)
    write_sample(path, fmt)
    assert path.exists() and path.name == ("run-000.bag" if fmt == BagFormat.ros1 else "run-000")
    assert not any(p.name.startswith(".") for p in path.parent.iterdir())  # temporaries are gone
    with AnyReader([path]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        got: dict[str, list] = {}
        for conn, log_time, raw in reader.messages():
            got.setdefault(conn.topic, []).append((log_time, reader.deserialize(raw, conn.msgtype)))
    assert {k: len(v) for k, v in got.items()} == dict.fromkeys(TOPICS, 3)
    imu_t, imu = got["/imu/imu"][2]
    assert imu_t == STAMP + 10_000_000 + 1000
    assert imu.header.stamp.sec == STAMP // 10**9 and imu.header.stamp.nanosec == STAMP % 10**9 + 10_000_000
    assert imu.header.frame_id == "imu" and imu.angular_velocity.z == pytest.approx(2.3)
    assert imu.orientation.w == pytest.approx(0.8) and imu.orientation_covariance[0] == pytest.approx(1e-4)
    fix = got["/gpsRoverStatus"][1][1]
    assert fix.latitude == 33.774497 and fix.altitude == 291.5 and fix.status.status == 2
    assert fix.position_covariance_type == 2
    odom = got["/pose_estimate"][0][1]
    assert odom.child_frame_id == "base_link" and odom.header.frame_id == "odom"
    assert odom.pose.pose.position.z == pytest.approx(-0.45) and odom.twist.twist.linear.x == 5.0
    assert odom.pose.covariance.shape == (36,)
    ch = got["/chassisState"][0][1]
    # written with steering=-0.25 (simulator: + = left); the message carries AutoRally's sign (+ = right)
    assert (ch.steering, ch.throttle, ch.frontBrake, ch.steeringCommander) == (0.25, 0.5, 0.0, "RC")
    assert ch.runstopMotionEnabled is True and ch.autonomousEnabled is False
    img = got["/left_camera/image_color/compressed"][2][1]
    assert img.format == "jpeg" and bytes(img.data) == bytes([255, 216, 2, 255, 217])
    info = got["/left_camera/camera_info"][0][1]
    K = info.K if fmt == BagFormat.ros1 else info.k
    assert info.width == 640 and info.distortion_model == "plumb_bob" and K[4] == 410.0
    if fmt == BagFormat.ros1:
        assert imu.header.seq == 2


def test_ros1_chunks_are_lz4_and_chassis_definition_embedded(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Reader

    path = tmp_path / "a.bag"
    write_sample(path, BagFormat.ros1)
    assert b"compression=lz4" in path.read_bytes()
    with Reader(path) as reader:
        conn = next(c for c in reader.connections if c.topic == "/chassisState")
        assert "float64 frontBrake" in conn.msgdef.data and "runstopMotionEnabled" in conn.msgdef.data


def test_mcap_storage_and_sqlite_storage(tmp_path: Path) -> None:
    write_sample(tmp_path / "m", BagFormat.mcap)
    write_sample(tmp_path / "s", BagFormat.ros2)
    assert (tmp_path / "m" / "m.mcap").is_file() and (tmp_path / "m" / "metadata.yaml").is_file()
    assert (tmp_path / "s" / "s.db3").is_file()
    assert "storage_identifier: mcap" in (tmp_path / "m" / "metadata.yaml").read_text()


def test_failed_write_leaves_the_old_bag_and_no_partial(tmp_path: Path) -> None:
    path = tmp_path / "run.bag"
    write_sample(path, BagFormat.ros1)
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="boom"), BagWriter(path, BagFormat.ros1) as bag:
        bag.add_topic("/x", "sensor_msgs/msg/Imu")
        raise RuntimeError("boom")
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.bag"]
    write_sample(path, BagFormat.ros1)  # rewriting replaces it
    assert path.read_bytes() == before  # and is deterministic


def test_writer_errors_name_the_problem(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b", BagFormat.mcap) as bag:
        bag.add_topic("/a", "sensor_msgs/msg/Imu")
        with pytest.raises(BagWriteError, match="added twice"):
            bag.add_topic("/a", "sensor_msgs/msg/Imu")
        with pytest.raises(BagWriteError, match="unknown to the typestore"):
            bag.add_topic("/b", "nope_msgs/msg/Nope")
        with pytest.raises(BagWriteError, match="was not added"):
            bag.write("/c", 1, None)
        with pytest.raises(BagWriteError, match="negative"):
            bag.messages.header(-1, "x")
        with pytest.raises(BagWriteError, match="needs 9 values"):
            bag.messages.navsatfix(1, "gps", latitude=0, longitude=0, altitude=0, status=0, service=1,
                                   position_covariance=[1, 2], position_covariance_type=0)


def test_mcap_is_read_by_the_mcap_library_too(tmp_path: Path) -> None:
    """Interoperability: the official mcap + mcap_ros2 readers decode the standard messages of our MCAP bags.

    (``autorally_msgs/chassisState`` keeps AutoRally's camelCase field names, which rosidl's strict ROS 2 name
    check rejects; rosbags and this project's reader decode it, so it is only checked to be embedded here.)
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    write_sample(tmp_path / "m", BagFormat.mcap)
    with open(tmp_path / "m" / "m.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        schemas = {s.name: s.data.decode() for s in reader.get_summary().schemas.values()}
        assert "float64 frontBrake" in schemas[CHASSIS_STATE_MSGTYPE]
        standard = [t for t in TOPICS if t != "/chassisState"]
        got = {}
        for _, channel, _, msg in reader.iter_decoded_messages(topics=standard):
            got.setdefault(channel.topic, []).append(msg)
    assert {t: len(v) for t, v in got.items()} == dict.fromkeys(standard, 3)
    assert got["/imu/imu"][2].angular_velocity.z == pytest.approx(2.3)
    assert got["/left_camera/camera_info"][0].k[4] == 410.0
