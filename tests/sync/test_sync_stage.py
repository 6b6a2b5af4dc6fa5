"""The sync stage end to end on fabricated raw runs: accuracy, flags, offset, report, plot, skip, refusal."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from sync_fabricate import truth
from sync_rawrun import write_extrinsics, write_raw_run, write_survey

from costmap_data.errors import SyncError
from costmap_data.geometry.rotations import quat_conjugate, quat_multiply, rpy_from_quat
from costmap_data.shards.reader import open_shard
from costmap_data.sync.config import SyncConfig
from costmap_data.sync.flags import CODE
from costmap_data.sync.sync import sync


def _errors(poses: dict[str, np.ndarray], capture_ns: np.ndarray, t0: int) -> dict[str, float]:
    ok = poses["usable"]
    tr = truth((capture_ns[ok] - t0) * 1e-9)
    d = poses["position"][ok] - tr["position"]
    e = rpy_from_quat(quat_multiply(quat_conjugate(tr["quaternion"]), poses["quaternion"][ok]))
    return {"pos": float(np.sqrt(np.mean(np.sum(d**2, 1)))),
            **{k: float(np.degrees(np.sqrt(np.mean(e[:, i] ** 2)))) for i, k in enumerate(["roll", "pitch", "yaw"])}}


def _read(path: Path) -> dict[str, np.ndarray]:
    with open_shard(path, "costmap-data/synced") as sh:
        out = {k: sh[k][:] for k in sh.datasets()}
        out["_attrs"] = sh.attrs  # type: ignore[assignment]
        out["_codes"] = json.loads(sh["reason"].attrs["reason_codes"])  # type: ignore[assignment]
    return out


@pytest.fixture(scope="module")
def synced(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray], SyncConfig]:
    root = tmp_path_factory.mktemp("sync")
    truth_info = write_raw_run(root / "data" / "raw" / "run1", offset_ns=25_000_000, dropout=(8.0, 10.0),
                               jump=(15.0, 300.0))
    cfg = SyncConfig(survey=write_survey(root / "track.geojson"), extrinsics=write_extrinsics(root / "ext.yaml"),
                     estimate_offset=True, offset_reduce=1, offset_frame_step=5)
    sync(root / "data", cfg)
    return root, truth_info, cfg


def test_poses_are_accurate_at_the_camera_stamps_and_names_follow_the_contract(synced) -> None:
    root, info, _ = synced
    poses = _read(root / "data" / "synced" / "run1" / "poses.h5")
    for name in ("stamp_ns", "frame_index", "position", "quaternion", "rpy", "velocity_body", "yaw_rate", "gap_ns",
                 "nearest_ns", "gps_status", "usable", "reason"):
        assert name in poses
    n = len(info["capture_ns"])
    assert poses["position"].shape == (n, 3) and poses["velocity_body"].shape == (n, 2)
    assert poses["_codes"]["0"] == "ok" and poses["_codes"][str(CODE["time_jump"])] == "time_jump"
    err = _errors(poses, info["capture_ns"], int(info["t0_ns"][0]))
    assert err["pos"] < 0.03 and err["yaw"] < 0.3 and err["roll"] < 0.3 and err["pitch"] < 0.3, err
    # the estimated offset (25 ms injected) is what the stamps were corrected by
    off = poses["_attrs"]["camera_offset_ns"]
    assert abs(off / 1e6 - 25.0) < 5.0
    np.testing.assert_array_equal(poses["stamp_ns"], info["stamp_ns"] - off)
    assert poses["_attrs"]["odom_to_map_rms_m"] < 0.05
    from costmap_data.shards.validate import validate_shard

    assert validate_shard(root / "data" / "synced" / "run1" / "poses.h5") == []


def test_dropout_and_time_jump_are_flagged_not_interpolated(synced) -> None:
    root, info, _ = synced
    poses = _read(root / "data" / "synced" / "run1" / "poses.h5")
    t = (info["capture_ns"] - int(info["t0_ns"][0])) * 1e-9
    reason = poses["reason"]
    in_drop = (t > 8.1) & (t < 9.9)
    assert np.all(reason[in_drop] == CODE["gps_dropout"])
    after_jump = t >= 15.0 + 1e-3  # the frame at 15.0 s may fall either side of the step in float
    assert np.all(reason[after_jump] == CODE["time_jump"])
    assert np.isnan(poses["position"][after_jump]).all()
    assert not poses["usable"][in_drop | after_jump].any()
    assert poses["usable"][(t > 1) & (t < 7.5)].all()
    report = json.loads((root / "data" / "synced" / "run1" / "sync_report.json").read_text())
    assert report["frames"] == len(t) and report["usable"] == int(poses["usable"].sum())
    assert report["reasons"]["time_jump"] == int(after_jump.sum())
    assert report["offset_estimate"]["sigma_ms"] > 0 and report["pose_source"] == "odom"
    png = (root / "data" / "synced" / "run1" / "sync.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_second_run_is_a_no_op(synced) -> None:
    root, _, cfg = synced
    before = (root / "data" / "synced" / "run1" / "poses.h5").stat().st_mtime_ns
    result = sync(root / "data", cfg)
    assert result.no_op and result.runs[0].status == "skipped"
    assert (root / "data" / "synced" / "run1" / "poses.h5").stat().st_mtime_ns == before


def test_filter_source_without_state_estimate(tmp_path: Path) -> None:
    info = write_raw_run(tmp_path / "data" / "raw" / "r", odom=False, no_fix=(5.0, 6.0), seconds=14.0)
    cfg = SyncConfig(survey=write_survey(tmp_path / "t.geojson"), extrinsics=write_extrinsics(tmp_path / "e.yaml"))
    res = sync(tmp_path / "data", cfg)
    assert res.runs[0].pose_source == "filter"
    poses = _read(tmp_path / "data" / "synced" / "r" / "poses.h5")
    t = (info["capture_ns"] - int(info["t0_ns"][0])) * 1e-9
    assert np.all(poses["reason"][(t > 5.05) & (t < 5.95)] == CODE["no_fix"])
    assert np.all(poses["gps_status"][(t > 5.05) & (t < 5.95)] == -1)
    err = _errors(poses, info["capture_ns"], int(info["t0_ns"][0]))
    assert err["pos"] < 0.03 and err["yaw"] < 0.3 and err["roll"] < 0.3 and err["pitch"] < 0.3, err
    from costmap_data.shards.validate import validate_shard

    assert validate_shard(tmp_path / "data" / "synced" / "r" / "poses.h5") == []


def test_gps_from_elsewhere_is_refused_with_a_clear_message(tmp_path: Path) -> None:
    write_raw_run(tmp_path / "data" / "raw" / "far", gps_far_m=3000.0, seconds=6.0)
    cfg = SyncConfig(survey=write_survey(tmp_path / "t.geojson"))
    with pytest.raises(SyncError, match="different places"):
        sync(tmp_path / "data", cfg)


def test_one_bad_run_of_two_fails_alone_in_parallel(tmp_path: Path) -> None:
    from costmap_data.errors import StageFailed

    write_raw_run(tmp_path / "data" / "raw" / "good", seconds=4.0)
    write_raw_run(tmp_path / "data" / "raw" / "far", seconds=4.0, gps_far_m=3000.0)
    cfg = SyncConfig(survey=write_survey(tmp_path / "t.geojson"), workers=2)
    with pytest.raises(StageFailed) as err:
        sync(tmp_path / "data", cfg)
    assert set(err.value.failed) == {"far"} and "different places" in err.value.failed["far"]
    assert (tmp_path / "data" / "synced" / "good" / "poses.h5").is_file()
    assert not (tmp_path / "data" / "synced" / "far" / "poses.h5").exists()


def test_clock_step_is_a_jump_but_a_logging_stall_is_not() -> None:
    from costmap_data.sync.flags import camera_time_jumps

    capture = np.arange(400, dtype=np.int64) * 25_000_000
    header = capture + 5_000_000
    log = capture + 12_000_000
    log[100:108] += 150_000_000  # the recorder stalled: 8 frames logged 150 ms late
    header[300:] += 200_000_000  # the camera clock stepped by 200 ms
    jumps = camera_time_jumps(header, log, 20_000_000)
    assert not jumps[:295].any()
    assert jumps[306:].all()
