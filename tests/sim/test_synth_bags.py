"""The synth stage end to end on a tiny world: bags (all three formats), truth, GPS/IMU against the truth."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from costmap_data.sim.bagwriter import CHASSIS_STATE_MSGTYPE, BagFormat
from costmap_data.sim.synth import SynthConfig, synth

SIZE = (320, 256)
DURATION = 3.0
RATES = {
    "/imu/imu": ("sensor_msgs/msg/Imu", 200.0),
    "/gpsRoverStatus": ("sensor_msgs/msg/NavSatFix", 10.0),
    "/pose_estimate": ("nav_msgs/msg/Odometry", 50.0),
    "/chassisState": (CHASSIS_STATE_MSGTYPE, 50.0),
    "/left_camera/image_color/compressed": ("sensor_msgs/msg/CompressedImage", 40.0),
    "/left_camera/camera_info": ("sensor_msgs/msg/CameraInfo", 40.0),
}
COUNTS = {"/imu/imu": 601, "/gpsRoverStatus": 31, "/pose_estimate": 151, "/chassisState": 151,
          "/left_camera/image_color/compressed": 120, "/left_camera/camera_info": 120}


def read_bag(path: Path) -> dict[str, list[tuple[int, object]]]:
    """topic -> [(log_time_ns, message)] with rosbags' AnyReader."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    out["__types__"] = types  # type: ignore[assignment]
    return out


def stamp_ns(msg: object) -> int:
    st = msg.header.stamp  # type: ignore[attr-defined]
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("synth") / "world"
    cfg = SynthConfig(runs=2, duration_s=DURATION, image_size=SIZE, seed=3, camera_offset_ms=12.5, workers=1)
    return out, synth(out, cfg)


def test_outputs_and_run_names(world: tuple[Path, object]) -> None:
    out, result = world
    names = [r.name for r in result.runs]  # type: ignore[attr-defined]
    assert [n.split("-")[:3] for n in names] == [["run", "000", "ccw"], ["run", "001", "cw"]]
    for r in result.runs:  # type: ignore[attr-defined]
        assert 3.0 <= r.target_speed <= 8.0 and r.name.endswith(f"{r.target_speed:.1f}mps")
        assert (out / "bags" / f"{r.name}.bag").is_file() and (out / "truth" / f"{r.name}.h5").is_file()
        assert r.frames == 120 and r.distance_m > 3.0
    for rel in ("survey/track.geojson", "survey/costmap.npz", "rig/camera.yaml", "rig/extrinsics.yaml",
                "stage.json"):
        assert (out / rel).is_file(), rel
    from costmap_data.geometry.camera import load_camera_info_yaml

    cam = load_camera_info_yaml(out / "rig" / "camera.yaml")
    assert (cam.width, cam.height) == SIZE


@pytest.mark.parametrize("fmt", [BagFormat.ros2, BagFormat.mcap])
def test_rosbag2_formats_have_the_topics_types_rates_and_counts(tmp_path: Path, fmt: BagFormat) -> None:
    out = tmp_path / fmt.value
    result = synth(out, SynthConfig(runs=1, duration_s=DURATION, image_size=SIZE, format=fmt, seed=3))
    path = out / result.runs[0].bag
    assert path.is_dir() and (path / "metadata.yaml").is_file()
    check_bag(read_bag(path))


def test_ros1_bag_has_the_topics_types_rates_and_counts(world: tuple[Path, object]) -> None:
    out, result = world
    for r in result.runs:  # type: ignore[attr-defined]
        check_bag(read_bag(out / r.bag))


def check_bag(bag: dict) -> None:
    types = bag.pop("__types__")
    assert types == {t: v[0] for t, v in RATES.items()}
    for topic, (_, hz) in RATES.items():
        msgs = bag[topic]
        assert len(msgs) == COUNTS[topic], topic
        stamps = np.array([stamp_ns(m) for _, m in msgs])
        logs = np.array([t for t, _ in msgs])
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9)
        assert rate == pytest.approx(hz, rel=0.01), topic
        assert np.all(np.diff(stamps) > 0) and np.all(np.diff(logs) >= 0), topic
    for _, img in bag["/left_camera/image_color/compressed"]:
        assert img.format == "jpeg"
        decoded = cv2.imdecode(np.asarray(img.data), cv2.IMREAD_COLOR)
        assert decoded is not None and decoded.shape == (SIZE[1], SIZE[0], 3)
        assert decoded.std() > 5.0  # a picture, not a flat fill
    info = bag["/left_camera/camera_info"][0][1]
    assert (info.width, info.height, info.distortion_model) == (SIZE[0], SIZE[1], "plumb_bob")
    odom = bag["/pose_estimate"][0][1]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    chassis = bag["/chassisState"][-1][1]
    assert chassis.steeringCommander == "RC" and -1.0 <= chassis.steering <= 1.0


def test_camera_stamps_carry_the_injected_offset(world: tuple[Path, object]) -> None:
    from costmap_data.sim.truth import read_truth

    out, result = world
    run = result.runs[0]  # type: ignore[attr-defined]
    truth = read_truth(out / run.truth)
    assert truth.camera_offset_ns == 12_500_000 and truth.attrs["seed"] == 3
    bag = read_bag(out / run.bag)
    header = np.array([stamp_ns(m) for _, m in bag["/left_camera/image_color/compressed"]])
    np.testing.assert_array_equal(header, truth.camera["header_stamp_ns"])
    np.testing.assert_array_equal(header - truth.camera["stamp_ns"], 12_500_000)
    imu = np.array([stamp_ns(m) for _, m in bag["/imu/imu"]])
    np.testing.assert_array_equal(imu, truth.imu["stamp_ns"])


def test_gps_fixes_lie_within_5_cm_of_the_truth(world: tuple[Path, object]) -> None:
    from costmap_data.geometry.geodesy import Datum, LocalENU
    from costmap_data.geometry.rig import load_extrinsics
    from costmap_data.geometry.rotations import rot_from_quat
    from costmap_data.sim.truth import read_truth

    out, result = world
    lever = load_extrinsics(out / "rig" / "extrinsics.yaml")["T_base_gps"][:3, 3]
    for run in result.runs:  # type: ignore[attr-defined]
        truth = read_truth(out / run.truth)
        enu = LocalENU(Datum.from_dict(truth.attrs["datum"]))
        fixes = read_bag(out / run.bag)["/gpsRoverStatus"]
        lat, lon, alt = (np.array([getattr(m, k) for _, m in fixes]) for k in ("latitude", "longitude", "altitude"))
        e, n, u = enu.to_enu(lat, lon, alt)
        idx = np.searchsorted(truth.imu["stamp_ns"], [stamp_ns(m) for _, m in fixes])
        R = rot_from_quat(truth.imu["quaternion"][idx])
        antenna = truth.imu["position"][idx] + np.einsum("nij,j->ni", R, lever)
        err = np.stack([e, n, u], axis=-1) - antenna
        assert np.max(np.hypot(err[:, 0], err[:, 1])) < 0.05
        assert np.max(np.abs(err[:, 2])) < 0.1


def test_imu_integrates_to_the_true_attitude_change(world: tuple[Path, object]) -> None:
    from costmap_data.geometry.rig import load_extrinsics
    from costmap_data.geometry.rotations import rot_from_quat
    from costmap_data.sim.truth import read_truth
    from tests.sim.test_sensors_imu import angle_between, integrate_gyro

    out, result = world
    base_R_imu = load_extrinsics(out / "rig" / "extrinsics.yaml")["T_base_imu"][:3, :3]
    for run in result.runs:  # type: ignore[attr-defined]
        truth = read_truth(out / run.truth)
        imu = read_bag(out / run.bag)["/imu/imu"]
        w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for _, m in imu])
        R = rot_from_quat(truth.imu["quaternion"])
        turned = 0.0
        for start in (0, 200, 400):
            stop = start + 200
            true_delta = base_R_imu.T @ R[start].T @ R[stop] @ base_R_imu
            assert angle_between(true_delta, integrate_gyro(w[start:stop + 1], 1 / 200)) < 1.0
            turned = max(turned, angle_between(true_delta, np.eye(3)))
        assert turned > 5.0  # the car did turn: the check is not trivial
        f = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for _, m in imu])
        assert np.mean(f[:, 2]) == pytest.approx(9.8, abs=0.3)  # specific force includes gravity


def test_state_estimate_is_in_the_odom_frame_of_the_first_fix(world: tuple[Path, object]) -> None:
    from costmap_data.geometry.rotations import transform_points
    from costmap_data.sim.truth import read_truth

    out, result = world
    run = result.runs[1]  # type: ignore[attr-defined]
    truth = read_truth(out / run.truth)
    odom = read_bag(out / run.bag)["/pose_estimate"]
    p = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for _, m in odom])
    idx = np.searchsorted(truth.imu["stamp_ns"], [stamp_ns(m) for _, m in odom])
    in_map = transform_points(truth.map_T_odom, p)
    assert np.max(np.linalg.norm(in_map - truth.imu["position"][idx], axis=1)) < 0.15
    assert np.linalg.norm(truth.map_T_odom[:2, 3]) > 1.0  # odom is not the survey frame
    vx = np.array([m.twist.twist.linear.x for _, m in odom])
    np.testing.assert_allclose(vx, truth.imu["velocity_body"][idx, 0], atol=0.1)  # twist in base_link


def test_truth_groups_are_consistent(world: tuple[Path, object]) -> None:
    from costmap_data.geometry.rotations import rpy_from_quat
    from costmap_data.sim.truth import read_truth

    out, result = world
    truth = read_truth(out / result.runs[0].truth)  # type: ignore[attr-defined]
    assert len(truth.imu["stamp_ns"]) == 601 and len(truth.camera["stamp_ns"]) == 120
    for g in (truth.camera, truth.imu):
        assert g["position"].shape[1] == 3 and g["quaternion"].shape[1] == 4
        np.testing.assert_allclose(np.linalg.norm(g["quaternion"], axis=1), 1.0, atol=1e-12)
        d = rpy_from_quat(g["quaternion"]) - g["rpy"]
        assert np.max(np.abs(np.angle(np.exp(1j * d)))) < 1e-9
    # camera truth lies on the 200 Hz trajectory (interpolated between its samples)
    t_imu, t_cam = truth.imu["stamp_ns"], truth.camera["stamp_ns"]
    x = np.interp(t_cam, t_imu, truth.imu["position"][:, 0])
    np.testing.assert_allclose(truth.camera["position"][:, 0], x, atol=0.005)


def test_logged_frames_show_the_track_where_the_truth_pose_projects_it(world: tuple[Path, object]) -> None:
    """Centreline points projected with the rig and the true pose of a frame land on dirt, boundaries on pipe."""
    from costmap_data.geometry.camera import load_camera_info_yaml
    from costmap_data.geometry.rig import load_extrinsics
    from costmap_data.geometry.rotations import invert_se3, pose_matrix, transform_points
    from costmap_data.sim.truth import read_truth
    from costmap_data.track import load_survey

    out, result = world
    cam = load_camera_info_yaml(out / "rig" / "camera.yaml")
    base_T_cam = load_extrinsics(out / "rig" / "extrinsics.yaml")["T_base_camera"]
    track = load_survey(out / "survey").track
    assert track is not None
    lines = {"centre": track.centerline(0.05), "inner": np.asarray(track.inner), "outer": np.asarray(track.outer)}
    run = result.runs[0]  # type: ignore[attr-defined]
    truth = read_truth(out / run.truth)
    frames = read_bag(out / run.bag)["/left_camera/image_color/compressed"]
    checked = 0
    for k in range(0, len(frames), 20):
        gray = cv2.cvtColor(cv2.imdecode(np.asarray(frames[k][1].data), cv2.IMREAD_COLOR), cv2.COLOR_BGR2GRAY)
        cam_T_map = invert_se3(pose_matrix(truth.camera["position"][k], truth.camera["quaternion"][k]) @ base_T_cam)
        mean = {}
        for name, pts in lines.items():
            p_cam = transform_points(cam_T_map, np.column_stack([pts, np.zeros(len(pts))]))
            near = (p_cam[:, 2] > 1.5) & (p_cam[:, 2] < 6.0)
            uv, ok = cam.project(p_cam[near])
            uv = uv[ok & cam.in_image(uv, margin=-2)]
            mean[name] = float(np.mean(gray[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)]))
        assert mean["centre"] > 1.5 * max(mean["inner"], mean["outer"]), (k, mean)  # dirt vs dark pipe
        checked += 1
    assert checked >= 5


def test_the_car_stays_on_the_track(world: tuple[Path, object]) -> None:
    from costmap_data.sim.truth import read_truth
    from costmap_data.track import CostMap

    out, result = world
    costmap = CostMap.from_npz(out / "survey" / "costmap.npz")
    for run in result.runs:  # type: ignore[attr-defined]
        p = read_truth(out / run.truth).imu["position"]
        assert np.max(costmap.sample(p[:, 0], p[:, 1])) < 1.0  # channel0 < 1: inside the surveyed boundaries


def test_chassis_steering_has_autorally_sign(world: tuple[Path, object]) -> None:
    """chassisState.steering is AutoRally's (+ = right): the negated steering the simulated car applied."""
    from costmap_data.sim.truth import read_truth

    out, result = world
    run = result.runs[0]  # type: ignore[attr-defined]
    truth = read_truth(out / run.truth)
    bag = read_bag(out / run.bag)
    stamps = np.array([stamp_ns(m) for _, m in bag["/chassisState"]])
    logged = np.array([m.steering for _, m in bag["/chassisState"]])
    applied = np.interp(stamps, truth.imu["stamp_ns"], truth.imu["steering"])
    assert np.abs(applied).max() > 0.05  # the car did steer
    np.testing.assert_allclose(logged, -applied, atol=0.02)
