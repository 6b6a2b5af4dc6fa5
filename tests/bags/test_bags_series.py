"""Column store of the series collectors: growth, late columns, atomic rejection of a malformed row."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.bags.series import Collector, order_stamps


def test_columns_grow_and_keep_order() -> None:
    col = Collector("chassis", "/c", "x/msg/Y", False, expected=2)
    for i in range(40):
        row = {"steering": 0.01 * i, "throttle": 0.5}
        if i >= 30:
            row["extra"] = float(i)  # a field that appears late: earlier rows are NaN
        col.add_row(row, 1000 + (39 - i), "base", "", 0)  # stamps arrive in reverse
    arrays, attrs, order = col.finish()
    assert order.out_of_order == 39 and order.duplicates == 0
    np.testing.assert_array_equal(arrays["stamp_ns"], np.arange(1000, 1040))
    np.testing.assert_allclose(arrays["steering"], 0.01 * np.arange(39, -1, -1))
    assert np.isnan(arrays["extra"][10:]).all() and arrays["extra"][:10].tolist() == list(range(39, 29, -1))
    assert attrs == {"topic": "/c", "msgtype": "x/msg/Y", "frame_id": "base"}


def test_malformed_row_rejected_whole() -> None:
    col = Collector("imu", "/i", "sensor_msgs/msg/Imu", False)
    good = {"orientation": [0, 0, 0, 1], "orientation_covariance": np.zeros(9)}
    col.add_row(good, 5, "", "", 0)
    with pytest.raises(ValueError):
        col.columns.append({"orientation": [0, 0, 1], "orientation_covariance": np.zeros(9)})
    col.add_row(good, 6, "", "", 0)
    arrays, _, _ = col.finish()
    assert arrays["orientation"].shape == (2, 4)


def test_zero_header_stamp_falls_back_to_log_time_for_the_topic() -> None:
    col = Collector("gps", "/g", "sensor_msgs/msg/NavSatFix", False)
    row = {"latitude": 1.0}
    col.add_row(row, 0, "", "", 77)
    col.add_row(row, 123, "", "", 88)
    arrays, _, _ = col.finish()
    assert arrays["stamp_ns"].tolist() == [77, 88]
    assert col.chooser.warning and "log time is used" in col.chooser.warning
    hdr = Collector("gps", "/g", "sensor_msgs/msg/NavSatFix", False)
    hdr.add_row(row, 5, "", "", 77)
    hdr.add_row(row, 0, "", "", 88)
    assert hdr.dropped == {"zero_header_stamp": 1}


def test_order_stamps_keeps_first_logged_of_equal() -> None:
    order = order_stamps(np.array([5, 3, 5, 1, 3]))
    assert order.keep.tolist() == [3, 1, 0] and order.duplicates == 2 and order.out_of_order == 2


def test_imu_packed_and_row_paths_mix_in_arrival_order() -> None:
    from costmap_data.bags.series import IMU_SLICES

    col = Collector("imu", "/i", "sensor_msgs/msg/Imu", False)
    payload = np.arange(37, dtype="<f8")
    col.add_packed(payload.tobytes(), 10, "imu", 0)
    col.add_row({name: payload[sl] + 100 for name, sl in IMU_SLICES.items()}, 20, "imu", "", 0)
    col.add_packed((payload + 200).tobytes(), 30, "imu", 0)
    arrays, attrs, _ = col.finish()
    assert arrays["orientation"][:, 0].tolist() == [0.0, 100.0, 200.0]
    assert arrays["linear_acceleration_covariance"].shape == (3, 9) and attrs["frame_id"] == "imu"
    only = Collector("imu", "/i", "sensor_msgs/msg/Imu", False)
    only.add_packed(payload.tobytes(), 10, "", 0)
    only.add_packed(payload.tobytes(), 10, "", 0)  # duplicate stamp
    arrays, _, order = only.finish()
    assert order.duplicates == 1 and arrays["angular_velocity"].tolist() == [[13.0, 14.0, 15.0]]
