"""The real robot_localization test2.bag (Jackal: IMU + wheel odometry, no camera, no GPS).

Poses interpolated from the odometry at the IMU stamps must be continuous, and must agree with the odometry's
own samples: leaving every other sample out and interpolating at the held-out stamps reproduces them, better
than a plain linear interpolation would (the Hermite tangents come from the odometry's twist).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from costmap_data.geometry.rotations import quat_continuous, quat_log_delta, quat_normalize, quat_rotate
from costmap_data.sync.interp import PoseTrack, interpolate

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"
BAG = REAL / "bags" / "cra-ros-pkg__robot_localization" / "test" / "test2.bag"


@pytest.fixture(scope="module")
def bag_data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    if not BAG.is_file():
        pytest.skip(f"../shared/real not present: {BAG} is missing")
    from rosbags.highlevel import AnyReader

    local = tmp_path_factory.mktemp("bag") / "test2.bag"
    shutil.copy(BAG, local)
    odom, imu = [], []
    with AnyReader([local]) as reader:
        for con, _t, raw in reader.messages():
            msg = reader.deserialize(raw, con.msgtype)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if con.msgtype == "nav_msgs/msg/Odometry":
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                v, w = msg.twist.twist.linear, msg.twist.twist.angular
                odom.append([stamp, p.x, p.y, p.z, q.x, q.y, q.z, q.w, v.x, v.y, v.z, w.x, w.y, w.z])
            elif con.msgtype == "sensor_msgs/msg/Imu":
                imu.append(stamp)
    o = np.array(odom, dtype=np.float64)
    order = np.argsort(o[:, 0], kind="stable")
    o = o[order]
    return {"stamp_ns": np.array([int(x) for x in np.array(odom)[order, 0]], dtype=np.int64),
            "position": o[:, 1:4], "quaternion": quat_continuous(quat_normalize(o[:, 4:8])),
            "twist": o[:, 8:11], "omega": o[:, 11:14], "imu_ns": np.sort(np.array(imu, dtype=np.int64))}


def _track(d: dict[str, np.ndarray], index: slice | np.ndarray = slice(None)) -> PoseTrack:
    q = d["quaternion"][index]
    return PoseTrack(d["stamp_ns"][index], d["position"][index], q,
                     velocity=quat_rotate(q, d["twist"][index]), angular_velocity=d["omega"][index])


def test_poses_at_imu_stamps_are_continuous(bag_data: dict[str, np.ndarray]) -> None:
    d = bag_data
    assert len(d["stamp_ns"]) == 3060 and len(d["imu_ns"]) == 3061
    at = interpolate(_track(d), d["imu_ns"])
    inside = (d["imu_ns"] >= d["stamp_ns"][0]) & (d["imu_ns"] <= d["stamp_ns"][-1])
    np.testing.assert_array_equal(at.valid, inside)
    assert inside.sum() > 3000
    t = d["imu_ns"][inside] * 1e-9
    pos, quat = at.position[inside], at.quaternion[inside]
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) / np.diff(t)
    assert speed.max() < 1.2 * np.linalg.norm(d["twist"], axis=1).max() + 0.05  # no jumps in position
    turn = np.linalg.norm(quat_log_delta(quat[:-1], quat[1:]), axis=1) / np.diff(t)
    assert turn.max() < 1.2 * np.abs(d["omega"][:, 2]).max() + 0.05  # nor in attitude
    assert (at.gap_ns[inside] <= 40_000_000).all() and (at.nearest_ns[inside] <= 20_000_000).all()


def test_interpolation_reproduces_held_out_odometry_samples(bag_data: dict[str, np.ndarray]) -> None:
    d = bag_data
    n = len(d["stamp_ns"])
    keep = np.arange(0, n, 2)
    held = np.arange(1, n - 1, 2)
    at = interpolate(_track(d, keep), d["stamp_ns"][held])
    assert at.valid.all()
    err = np.linalg.norm(at.position - d["position"][held], axis=1)
    ang = np.degrees(np.linalg.norm(quat_log_delta(at.quaternion, d["quaternion"][held]), axis=1))
    # a plain linear interpolation of the positions over the same 40 ms brackets, for comparison
    t = d["stamp_ns"] * 1e-9
    lin = np.stack([np.interp(t[held], t[keep], d["position"][keep, k]) for k in range(3)], axis=1)
    lin_err = np.linalg.norm(lin - d["position"][held], axis=1)
    # measured: Hermite 0.10 mm RMS (0.8 mm max) vs linear 0.42 mm RMS; attitude 0.03 deg RMS
    assert np.sqrt(np.mean(err**2)) < 0.0005 and err.max() < 0.002
    assert np.sqrt(np.mean(err**2)) < 0.5 * np.sqrt(np.mean(lin_err**2))
    assert np.sqrt(np.mean(ang**2)) < 0.1
