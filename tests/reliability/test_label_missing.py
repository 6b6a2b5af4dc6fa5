"""label after an interrupted or failed sync: the runs left out are listed, and it stops unless --allow-missing."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest

from costmap_data.errors import InputError
from costmap_data.label.missing import check_synced, unsynced_runs


def _data(tmp_path: Path) -> Path:
    data = tmp_path / "DATA"
    for run in ("a", "b", "c", "d"):
        (data / "raw" / run).mkdir(parents=True)
        (data / "raw" / run / "series.h5").write_bytes(b"")
    (data / "raw" / ".e.x1.tmp").mkdir()  # an extract temporary: not a run
    for run, complete, poses in (("a", True, True), ("b", False, True), ("c", False, False)):
        (data / "synced" / run).mkdir(parents=True)
        (data / "synced" / run / "stage.json").write_text(json.dumps({"complete": complete}))
        if poses:
            (data / "synced" / run / "poses.h5").write_bytes(b"")
    return data


def test_unsynced_runs_listed_with_why(tmp_path: Path) -> None:
    assert unsynced_runs(_data(tmp_path)) == {
        "b": "sync was interrupted (stage.json not complete)",
        "c": "sync failed or was interrupted (no poses.h5)",
        "d": "not synced",
    }


def test_label_stops_unless_allowed(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    data = _data(tmp_path)
    with pytest.raises(InputError, match=r"3 extracted run\(s\) have no complete synced output .* d: not synced"):
        check_synced(data, allow_missing=False)
    with caplog.at_level(logging.WARNING):
        assert set(check_synced(data, allow_missing=True)) == {"b", "c", "d"}
    assert "leaving out 3 run(s)" in caplog.text


def test_label_stage_refuses_before_any_work(tmp_path: Path) -> None:
    from costmap_data.label.config import LabelConfig
    from costmap_data.label.label import LabelInputs, label

    data = _data(tmp_path)
    with pytest.raises(InputError, match="--allow-missing"):
        label(LabelInputs(data, None, tmp_path / "camera.yaml", tmp_path / "extrinsics.yaml"), LabelConfig())
    assert not (data / "labeled").exists() and not (data / "manifest.json").exists()


def test_an_exception_in_one_run_fails_that_run_only(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Not only label's own errors: any exception while labelling one run fails that run; the others are written."""
    import costmap_data.label.chunks as chunks
    from costmap_data.errors import StageFailed
    from costmap_data.geometry.camera import save_camera_info_yaml
    from costmap_data.geometry.rig import default_rig, save_extrinsics
    from costmap_data.label.config import LabelConfig
    from costmap_data.label.label import LabelInputs, label
    from tests.label.fixtures import write_run
    from tests.label.test_label_stage import centreline_poses

    rig = default_rig()
    cam = rig.camera.scaled(160, 128)
    save_camera_info_yaml(cam, tmp_path / "camera.yaml")
    save_extrinsics(rig, tmp_path / "extrinsics.yaml")
    data = tmp_path / "DATA"
    for k in range(2):
        write_run(data, f"run-{k}", centreline_poses(3, offset=250 * k), cam)
    real = chunks.label_chunk

    def flaky(setup, *args, **kw):  # type: ignore[no-untyped-def]
        if setup.run == "run-0":
            raise KeyError("boom in a library")
        return real(setup, *args, **kw)

    monkeypatch.setattr(chunks, "label_chunk", flaky)
    with pytest.raises(StageFailed) as err:
        label(LabelInputs(data, None, tmp_path / "camera.yaml", tmp_path / "extrinsics.yaml"),
              LabelConfig(workers=1, input_size=(160, 128), output_size=(40, 32)))
    assert "run-0: unexpected KeyError: boom in a library" in str(err.value) and err.value.exit_code == 9
    assert "1 item(s) failed" in str(err.value)
    assert (data / "labeled" / "run-1").is_dir() and not (data / "labeled" / "run-0").exists()


def test_allow_missing_leaves_out_a_run_whose_sync_did_not_finish(tmp_path: Path) -> None:
    """With --allow-missing a run whose poses.h5 exists but whose sync is not complete is not labelled."""
    from costmap_data.geometry.camera import save_camera_info_yaml
    from costmap_data.geometry.rig import default_rig, save_extrinsics
    from costmap_data.label.config import LabelConfig
    from costmap_data.label.label import LabelInputs, label
    from tests.label.fixtures import write_run
    from tests.label.test_label_stage import centreline_poses

    rig = default_rig()
    cam = rig.camera.scaled(160, 128)
    save_camera_info_yaml(cam, tmp_path / "camera.yaml")
    save_extrinsics(rig, tmp_path / "extrinsics.yaml")
    data = tmp_path / "DATA"
    for k, complete in enumerate((True, False)):
        write_run(data, f"run-{k}", centreline_poses(3, offset=250 * k), cam)
        (data / "raw" / f"run-{k}" / "series.h5").write_bytes(b"")
        (data / "synced" / f"run-{k}" / "stage.json").write_text(json.dumps({"complete": complete}))
    inputs = LabelInputs(data, None, tmp_path / "camera.yaml", tmp_path / "extrinsics.yaml")
    config = LabelConfig(workers=1, input_size=(160, 128), output_size=(40, 32))
    with pytest.raises(InputError, match="run-1: sync was interrupted"):
        label(inputs, config)
    result = label(inputs, config, allow_missing=True)
    assert set(result.labelled) == {"run-0"}
    assert not (data / "labeled" / "run-1").exists()
