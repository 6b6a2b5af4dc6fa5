"""IMU messages parsed in blocks (``series.imu_block`` + ``Collector.add_packed_block``, ``bags/imuqueue.py``)
give exactly what the message-by-message path gives: stamps, drops, rows, frame_id, undecodable counts."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from costmap_data.bags import series
from costmap_data.bags.reader import make_typestore
from tests.bags.bagfixtures import IMU, T0, TYPES, build, stamp, write_ros2


def _imu(store: Any, ns: int, frame_id: str = "imu", gz: float = 0.0) -> Any:
    return build(store, TYPES[IMU], {**stamp(ns), "header.frame_id": frame_id, "orientation.w": 1.0,
                                     "angular_velocity.z": gz, "linear_acceleration.z": 9.81})


def _raws(ros1: bool, stamps: list[int], frame_ids: list[str] | None = None) -> list[bytes]:
    store = make_typestore("ros1_noetic" if ros1 else "ros2_humble")
    ser = store.serialize_ros1 if ros1 else store.serialize_cdr
    ids = frame_ids or ["imu"] * len(stamps)
    return [bytes(ser(_imu(store, t, f, 0.01 * i), TYPES[IMU]))
            for i, (t, f) in enumerate(zip(stamps, ids, strict=True))]


@pytest.mark.parametrize("ros1", [True, False])
def test_block_equals_message_by_message(ros1: bool) -> None:
    stamps = [T0 + 7 * i for i in range(20)] + [0, T0 + 999, 5, 1_000_000_000 * 3 + 17]
    raws = _raws(ros1, stamps)
    header_ns, frame_id, payload = series.imu_block([memoryview(r) for r in raws], ros1)
    for i, raw in enumerate(raws):
        ns, fid, pay = series.imu_payload(raw, ros1)
        assert (int(header_ns[i]), frame_id, payload[i].tobytes()) == (ns, fid, pay)


@pytest.mark.parametrize("ros1", [True, False])
def test_block_refuses_what_differs(ros1: bool) -> None:
    with pytest.raises(ValueError):
        series.imu_block(_raws(ros1, [T0, T0 + 1], ["imu", "imu_link"]), ros1)
    with pytest.raises(ValueError):
        series.imu_block(_raws(ros1, [T0, T0 + 1], ["imu", "abc"]), ros1)  # same length, other text
    raws = _raws(ros1, [T0, T0 + 1])
    with pytest.raises(ValueError):
        series.imu_block([raws[0], raws[1][:-8]], ros1)
    if not ros1:
        big = bytes([0, 0]) + raws[1][2:]  # big-endian CDR
        with pytest.raises(ValueError):
            series.imu_block([raws[0], big], ros1)


@pytest.mark.parametrize("use_log", [False, True])
@pytest.mark.parametrize("first_zero", [False, True])
def test_collector_block_equals_per_message(use_log: bool, first_zero: bool) -> None:
    stamps = [0 if first_zero else T0] + [T0 + 10 * i for i in range(1, 9)] + [0, T0 + 500]
    raws = _raws(True, stamps)
    logs = [T0 + 1000 + i for i in range(len(raws))]
    one = series.Collector("imu", IMU, TYPES[IMU], use_log)
    for raw, log_ns in zip(raws, logs, strict=True):
        ns, fid, pay = series.imu_payload(raw, True)
        one.add_packed(pay, ns, fid, log_ns)
    block = series.Collector("imu", IMU, TYPES[IMU], use_log)
    for a, b in ((0, 4), (4, 11)):
        header_ns, fid, payload = series.imu_block(raws[a:b], True)
        block.add_packed_block(header_ns, fid, payload, np.asarray(logs[a:b], np.int64))
    (arrays1, attrs1, order1), (arrays2, attrs2, order2) = one.finish(), block.finish()
    assert attrs1 == attrs2 and one.dropped == block.dropped and one.chooser.warning == block.chooser.warning
    assert arrays1.keys() == arrays2.keys()
    for key in arrays1:
        np.testing.assert_array_equal(arrays1[key], arrays2[key])
    np.testing.assert_array_equal(order1.keep, order2.keep)


def _write_raw_ros1(path: Path, raws: list[tuple[int, bytes]], store: Any) -> None:
    from rosbags.rosbag1 import Writer

    with Writer(path) as w:
        conn = w.add_connection(IMU, TYPES[IMU], typestore=store)
        for t, raw in raws:
            w.write(conn, t, raw)


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
def test_extract_series_same_with_and_without_blocks(tmp_path: Path, fmt: str,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Blocks of 4 over an IMU topic with two frame_ids, a zero stamp and (ROS1) a message that does not decode:
    series.h5 and the report are those of the message-by-message path."""
    import json

    import h5py

    from costmap_data.bags import extract as ex
    from costmap_data.bags import imuqueue
    from costmap_data.bags.config import ExtractConfig

    ros1 = fmt == "ros1"
    store = make_typestore("ros1_noetic" if ros1 else "ros2_humble")
    msgs = [(IMU, T0 + 10 * i + 3, _imu(store, 0 if i == 5 else T0 + 10 * i, "imu" if i < 9 else "imu2", 0.1 * i))
            for i in range(14)]
    folder = tmp_path / "logs"
    folder.mkdir()
    path = folder / ("run.bag" if ros1 else "run")
    if ros1:
        raws = [(t, bytes(store.serialize_ros1(m, TYPES[IMU]))) for _, t, m in msgs]
        raws[2] = (raws[2][0], raws[2][1][:40])  # cut short: neither the fast path nor rosbags decodes it
        _write_raw_ros1(path, raws, store)
    else:
        write_ros2(path, msgs, store, "sqlite3")
    monkeypatch.setattr(imuqueue, "IMU_BLOCK", 4)

    def run(out: Path) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
        result = ex.extract([path], out, ExtractConfig())
        run_dir = Path(result.runs[0].out_dir)
        with h5py.File(run_dir / "series.h5") as h5:
            arrays = {k: np.asarray(v) for k, v in h5["imu"].items()}
            attrs = {k: v for k, v in h5["imu"].attrs.items() if k != "created_ns"}
        return arrays, attrs, json.loads((run_dir / "extract_report.json").read_text())

    blocks = run(tmp_path / "a")
    monkeypatch.setattr(series, "imu_block", lambda raws, is_ros1: (_ for _ in ()).throw(ValueError("off")))
    one_by_one = run(tmp_path / "b")
    assert blocks[2] == one_by_one[2] and blocks[1] == one_by_one[1]
    assert blocks[0].keys() == one_by_one[0].keys()
    for key in blocks[0]:
        np.testing.assert_array_equal(blocks[0][key], one_by_one[0][key])
    imu = blocks[2]["topics"][IMU]
    assert imu["reasons"].get("zero_header_stamp") == 1
    assert imu["reasons"].get("undecodable") == (1 if ros1 else None)
