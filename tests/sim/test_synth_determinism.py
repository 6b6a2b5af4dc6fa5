"""synth is deterministic (byte-identical bags), runs are independent, finished runs are skipped, the pool agrees."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from costmap_data.io import sha256_tree
from costmap_data.sim.sensors import GpsDropout, TimeJump
from costmap_data.sim.synth import SynthConfig, SynthProgress, synth
from costmap_data.sim.truth import read_truth

SIZE = (320, 256)


def small(**kw: object) -> SynthConfig:
    base = {"runs": 2, "duration_s": 1.0, "image_size": SIZE, "seed": 3, "workers": 1}
    base.update(kw)
    return SynthConfig(**base)  # type: ignore[arg-type]


def bag_hashes(out: Path) -> dict[str, str]:
    return {p.name: sha256_tree(p) for p in sorted((out / "bags").iterdir())}


def truth_equal(a: Path, b: Path) -> None:
    ta, tb = read_truth(a), read_truth(b)
    for g in ("camera", "imu"):
        da, db = getattr(ta, g), getattr(tb, g)
        assert sorted(da) == sorted(db)
        for k in da:
            np.testing.assert_array_equal(da[k], db[k])


def test_same_seed_same_bytes_and_runs_are_independent(tmp_path: Path) -> None:
    a = synth(tmp_path / "a", small())
    b = synth(tmp_path / "b", small())
    one = synth(tmp_path / "one", small(runs=1))
    ha, hb = bag_hashes(tmp_path / "a"), bag_hashes(tmp_path / "b")
    assert len(ha) == 2 and ha == hb and len(set(ha.values())) == 2
    for ra, rb in zip(a.runs, b.runs, strict=True):
        truth_equal(tmp_path / "a" / ra.truth, tmp_path / "b" / rb.truth)
        # byte-identical too: the truth shard's created_ns is the run's own start stamp, not the wall clock
        assert (tmp_path / "a" / ra.truth).read_bytes() == (tmp_path / "b" / rb.truth).read_bytes()
    # adding runs does not change the earlier ones
    assert bag_hashes(tmp_path / "one") == {k: v for k, v in ha.items() if k == f"{one.runs[0].name}.bag"}


def test_repeat_is_a_noop_and_a_lost_run_is_redone(tmp_path: Path) -> None:
    out = tmp_path / "w"
    first = synth(out, small())
    before = bag_hashes(out)
    events: list[SynthProgress] = []
    again = synth(out, small(), progress=events.append)
    assert again.skipped and "up to date" in again.message and events == []
    lost = out / first.runs[1].truth
    lost.unlink()
    events.clear()
    redo = synth(out, small(), progress=events.append)
    assert not redo.skipped and lost.is_file()
    phases = {(e.run, e.phase) for e in events}
    assert (first.runs[0].name, "skipped") in phases and (first.runs[1].name, "done") in phases
    assert not any(e.run == first.runs[0].name and e.phase == "render" for e in events)
    assert bag_hashes(out) == before
    # a changed config starts afresh
    changed = synth(out, small(jpeg_quality=70))
    assert not changed.skipped and bag_hashes(out) != before
    # runs of an earlier plan that the new one does not have are removed: OUT holds exactly this world
    fewer = synth(out, small(jpeg_quality=70, runs=1))
    assert sorted(bag_hashes(out)) == [f"{fewer.runs[0].name}.bag"]
    assert sorted(p.name for p in (out / "truth").iterdir()) == [f"{fewer.runs[0].name}.h5"]


def test_worker_pool_writes_the_same_bytes(tmp_path: Path) -> None:
    serial = synth(tmp_path / "serial", small(workers=1))
    events: list[SynthProgress] = []
    pooled = synth(tmp_path / "pool", small(workers=2), progress=events.append)
    assert [r.name for r in pooled.runs] == [r.name for r in serial.runs]
    assert bag_hashes(tmp_path / "pool") == bag_hashes(tmp_path / "serial")
    assert {e.run for e in events if e.phase == "done"} == {r.name for r in serial.runs}


def test_injected_time_jump_and_gps_dropout(tmp_path: Path) -> None:
    cfg = small(runs=1, duration_s=2.0, camera_time_jump=TimeJump(at_s=1.0, jump_ms=-40.0),
                gps_dropouts=[GpsDropout(start_s=0.5, duration_s=0.8)])
    result = synth(tmp_path / "j", cfg)
    truth = read_truth(tmp_path / "j" / result.runs[0].truth)
    rel = (truth.camera["stamp_ns"] - truth.imu["stamp_ns"][0]) / 1e9
    diff = truth.camera["header_stamp_ns"] - truth.camera["stamp_ns"]
    assert np.all(diff[rel < 1.0] == 0) and np.all(diff[rel >= 1.0] == -40_000_000)
    assert truth.attrs["camera_time_jump"] == {"at_s": 1.0, "jump_ms": -40.0}
    from tests.sim.test_synth_bags import read_bag, stamp_ns

    fixes = read_bag(tmp_path / "j" / result.runs[0].bag)["/gpsRoverStatus"]
    t = (np.array([stamp_ns(m) for _, m in fixes]) - truth.imu["stamp_ns"][0]) / 1e9
    assert len(t) == 21 - 8 and not np.any((t >= 0.5) & (t < 1.3))


def test_config_errors_are_clear() -> None:
    from costmap_data.config import build_config
    from costmap_data.errors import ConfigError

    with pytest.raises(ConfigError, match="format"):
        build_config(SynthConfig, None, format="ros3")
    with pytest.raises(ConfigError, match="image size"):
        build_config(SynthConfig, None, image_size=(8, 8))
    with pytest.raises(ConfigError, match="speed range"):
        build_config(SynthConfig, None, speed_range=(8.0, 3.0))
