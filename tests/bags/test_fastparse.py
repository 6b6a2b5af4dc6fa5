"""Odometry and CameraInfo rows read from the serialised bytes equal the rows of the deserialised messages."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from costmap_data.bags.fastparse import parse_camera_info, parse_odometry
from costmap_data.bags.reader import make_typestore
from costmap_data.bags.series import camera_info_row, odom_row
from tests.bags.bagfixtures import CAMERA_INFO, ODOM, T0, TYPES, build, stamp


def _serialise(ros1: bool, typename: str, values: dict[str, Any]) -> tuple[Any, bytes]:
    store = make_typestore("ros1_noetic" if ros1 else "ros2_humble")
    msg = build(store, typename, values)
    return msg, bytes((store.serialize_ros1 if ros1 else store.serialize_cdr)(msg, typename))


def _assert_rows_equal(row: dict[str, Any], expect: dict[str, Any]) -> None:
    assert row.keys() == expect.keys()
    for key in row:
        np.testing.assert_array_equal(np.asarray(row[key]), np.asarray(expect[key]))
        assert np.asarray(row[key]).dtype == np.asarray(expect[key]).dtype or key.startswith("_")


@pytest.mark.parametrize("ros1", [True, False])
@pytest.mark.parametrize(("frame_id", "child"), [("", ""), ("map", "base_link"), ("odom_x", "b"), ("abc", "ab")])
def test_odometry_fast_path_equals_generic_row(ros1: bool, frame_id: str, child: str) -> None:
    rng = np.random.default_rng(len(frame_id) + 7 * len(child))
    msg, raw = _serialise(ros1, TYPES[ODOM], {
        **stamp(T0 + 4321), "header.frame_id": frame_id, "child_frame_id": child,
        "pose.pose.position.x": 1.5, "pose.pose.position.z": -2.0, "pose.pose.orientation.w": 0.8,
        "pose.pose.orientation.y": 0.6, "twist.twist.linear.x": 3.25, "twist.twist.angular.z": -0.125,
        "pose.covariance": rng.normal(size=36), "twist.covariance": rng.normal(size=36)})
    header_ns, fid, cid, row = parse_odometry(raw, ros1)
    assert (header_ns, fid, cid) == (T0 + 4321, frame_id, child)
    _assert_rows_equal(row, odom_row(msg))
    for bad in (raw[:-8], raw + b"\0" * 8):
        with pytest.raises(ValueError):
            parse_odometry(bad, ros1)


@pytest.mark.parametrize("ros1", [True, False])
@pytest.mark.parametrize(("model", "nd"), [("plumb_bob", 5), ("rational_polynomial", 8), ("", 0), ("equi", 4)])
def test_camera_info_fast_path_equals_generic_row(ros1: bool, model: str, nd: int) -> None:
    store = make_typestore("ros1_noetic" if ros1 else "ros2_humble")
    names = {name.lower(): name for name, _ in store.fielddefs[TYPES[CAMERA_INFO]][1]}
    rng = np.random.default_rng(nd)
    msg, raw = _serialise(ros1, TYPES[CAMERA_INFO], {
        **stamp(T0 + 99), "header.frame_id": "left_camera", "width": 640, "height": 512,
        "distortion_model": model, names["d"]: rng.normal(size=nd), names["k"]: rng.normal(size=9),
        names["r"]: rng.normal(size=9), names["p"]: rng.normal(size=12), "binning_x": 2, "roi.width": 7,
        "roi.do_rectify": True})
    header_ns, fid, cid, row = parse_camera_info(raw, ros1)
    assert (header_ns, fid, cid) == (T0 + 99, "left_camera", "")
    _assert_rows_equal(row, camera_info_row(msg))
    with pytest.raises(ValueError):
        parse_camera_info(raw[:-9], ros1)
