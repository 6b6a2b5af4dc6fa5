"""A DATA folder travels: paths inside labelled shards are relative to DATA (absolute outside it), a copied DATA
works from another directory, and show warns (instead of silently drawing no boundaries) when the survey is gone."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from costmap_data.cli.main import app
from costmap_data.label.label import LabelInputs, label
from costmap_data.paths import portable, resolve
from costmap_data.shards.reader import open_shard
from costmap_data.track import builtin_track
from costmap_data.track.survey import write_geojson
from tests.label.fixtures import write_run
from tests.label.test_label_stage import centreline_poses, config, rig_files

runner = CliRunner()


def test_portable_and_resolve(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    data = tmp_path / "DATA"
    assert portable(data / "synced" / "r" / "poses.h5", data) == "synced/r/poses.h5"
    assert portable(tmp_path / "x" / ".." / "cam.yaml", data) == (tmp_path / "cam.yaml").as_posix()
    monkeypatch.chdir(tmp_path)
    assert portable(Path("DATA/survey.geojson"), Path("DATA")) == "survey.geojson"  # relative inputs too
    assert resolve("survey.geojson", data) == data / "survey.geojson"
    assert resolve("/abs/file", data) == Path("/abs/file")


def test_copied_data_works_from_elsewhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cam, cam_yaml, ext_yaml = rig_files(tmp_path)
    data = tmp_path / "DATA"
    write_run(data, "run-0", centreline_poses(4), cam)
    write_geojson(builtin_track(), data / "survey.geojson")
    monkeypatch.chdir(tmp_path)
    label(LabelInputs(Path("DATA"), Path("DATA/survey.geojson"), cam_yaml, ext_yaml), config())
    shard_path = next((data / "labeled").rglob("*.h5"))
    with open_shard(shard_path, "costmap-data/labeled") as shard:
        assert shard.attrs["survey"] == "survey.geojson"
        paths = [r["path"] for r in shard.inputs]
    assert "synced/run-0/poses.h5" in paths and (tmp_path / "camera.yaml").as_posix() in paths
    assert not any(p.startswith("DATA/") for p in paths)

    copy = tmp_path / "elsewhere" / "COPY"
    shutil.copytree(data, copy)
    shutil.rmtree(data)  # the original is gone: nothing may still point into it
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    res = runner.invoke(app, ["show", str(copy), "--out", "sheets", "--frames", "1"])
    assert res.exit_code == 0, res.output
    assert "warning" not in res.output and len(list((work / "sheets").glob("*.png"))) == 1
    (copy / "survey.geojson").unlink()
    res = runner.invoke(app, ["show", str(copy), "--out", "sheets2", "--frames", "1"])
    assert res.exit_code == 0, res.output
    assert "warning: survey" in res.output and "not found" in res.output and str(copy / "survey.geojson") in res.output
    manifest = json.loads((copy / "manifest.json").read_text())
    assert manifest["runs"]["run-0"]["shards"][0].startswith("labeled/")


def test_evaluate_a_copied_data_folder_from_another_directory(tiny_labelled: Path, tiny_runs: dict[str, Path],
                                                              tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    copy = tmp_path / "copy" / "DATA"
    shutil.copytree(tiny_labelled, copy)
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["evaluate", str(tiny_runs["topdown"]), "--data", "copy/DATA", "--device", "cpu",
                              "--max-frames", "2", "--out", "ev", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["scores"]["frames"] == 2 and (tmp_path / "ev" / "scores.json").is_file()
