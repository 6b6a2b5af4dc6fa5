"""End to end against synthetic truth: synth → extract → sync, scored at the camera stamps against OUT/truth.

One synthetic run (320x256 camera at 40 Hz, 25 ms camera offset, a 1.5 s GPS dropout and a 200 ms camera clock
jump near the end) is made once for the module; sync runs with ``--estimate-offset`` on the images at full
resolution (the same pixel scale as a 1280x1024 camera decoded at 1/4).
"""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.geometry.rotations import quat_conjugate, quat_multiply, rpy_from_quat

pytestmark = pytest.mark.slow

DURATION_S = 12.0


@pytest.fixture(scope="module")
def e2e(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from costmap_data.bags.config import ExtractConfig
    from costmap_data.bags.extract import extract
    from costmap_data.shards.reader import open_shard
    from costmap_data.sim.synth import SynthConfig, synth
    from costmap_data.sim.truth import read_truth
    from costmap_data.sync.config import SyncConfig
    from costmap_data.sync.sync import sync

    root = tmp_path_factory.mktemp("e2e")
    cfg = SynthConfig(runs=1, duration_s=DURATION_S, image_size=(320, 256), camera_offset_ms=25.0,
                      gps_dropouts=[{"start_s": 4.0, "duration_s": 1.5}],
                      camera_time_jump={"at_s": DURATION_S - 2.5, "jump_ms": 200.0})
    synth(root / "OUT", cfg)
    extract(sorted((root / "OUT" / "bags").iterdir()), root / "DATA", ExtractConfig())
    scfg = SyncConfig(survey=root / "OUT" / "survey", extrinsics=root / "OUT" / "rig" / "extrinsics.yaml",
                      estimate_offset=True, offset_reduce=1)
    result = sync(root / "DATA", scfg)
    truth_path = sorted((root / "OUT" / "truth").glob("*.h5"))[0]
    truth = read_truth(truth_path)
    with open_shard(root / "DATA" / "synced" / truth_path.stem / "poses.h5", "costmap-data/synced") as sh:
        poses = {k: sh[k][:] for k in sh.datasets()}
        attrs = dict(sh.attrs)
    order = np.argsort(truth.camera["header_stamp_ns"], kind="stable")  # raw frames are sorted by stamp
    cam = {k: v[order] for k, v in truth.camera.items()}
    return {"poses": poses, "attrs": attrs, "cam": cam, "truth": truth, "report": result.runs[0]}


def test_poses_match_truth_at_the_camera_stamps(e2e: dict) -> None:
    p, cam = e2e["poses"], e2e["cam"]
    ok = p["usable"]
    assert ok.sum() > 0.5 * len(ok)
    pos = np.sqrt(np.mean(np.sum((p["position"][ok] - cam["position"][ok]) ** 2, axis=1)))
    rel = quat_multiply(quat_conjugate(cam["quaternion"][ok]), p["quaternion"][ok])
    err = np.degrees(np.sqrt(np.mean(rpy_from_quat(rel) ** 2, axis=0)))
    assert pos <= 0.03, pos
    assert err[2] <= 0.3 and err[0] <= 0.3 and err[1] <= 0.3, err
    vel = np.sqrt(np.mean((p["velocity_body"][ok] - cam["velocity_body"][ok, :2]) ** 2))
    assert vel < 0.1


def test_injected_offset_is_recovered_within_5ms(e2e: dict) -> None:
    est = e2e["report"].offset_estimate
    true_ms = e2e["truth"].camera_offset_ns / 1e6
    assert true_ms == 25.0
    assert abs(est["offset_ms"] - true_ms) < 5.0, est
    assert e2e["attrs"]["camera_offset_ns"] == round(est["offset_ms"] * 1e6)


def test_dropout_and_clock_jump_are_flagged(e2e: dict) -> None:
    from costmap_data.sync.flags import CODE

    p, cam = e2e["poses"], e2e["cam"]
    t = (cam["stamp_ns"] - e2e["truth"].imu["stamp_ns"][0]) * 1e-9
    reason = p["reason"]
    assert np.all(reason[(t > 4.1) & (t < 5.4)] == CODE["gps_dropout"])
    jumped = cam["header_stamp_ns"] - cam["stamp_ns"] != e2e["truth"].camera_offset_ns
    assert jumped.sum() > 50
    assert np.all(reason[jumped] == CODE["time_jump"]) and not p["usable"][jumped].any()
