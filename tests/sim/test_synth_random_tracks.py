"""``synth --tracks random``: each run drives its own procedural track, its survey is written beside the others
(``OUT/survey/<run>/``), and sync and label take that folder, each run with its own survey."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from costmap_data.sim.synth import SynthConfig, synth
from costmap_data.track.runsurvey import RunSurveys, is_per_run_folder, run_survey_path

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict:
    root = tmp_path_factory.mktemp("random")
    cfg = SynthConfig(runs=2, duration_s=3.0, camera_hz=10, image_size=(320, 256), tracks="random",
                      track_lap_range=(50.0, 120.0), workers=1)
    result = synth(root / "OUT", cfg)
    return {"root": root, "cfg": cfg, "result": result}


def test_each_run_has_its_own_survey_and_track(world: dict) -> None:
    from costmap_data.sim.truth import read_truth
    from costmap_data.track import load_survey

    out = world["root"] / "OUT"
    runs = world["result"].runs
    assert not (out / "survey" / "track.geojson").exists()
    assert is_per_run_folder(out / "survey")
    tracks = []
    for r in runs:
        folder = out / "survey" / r.name
        assert (folder / "track.geojson").is_file() and (folder / "costmap.npz").is_file()
        assert run_survey_path(out / "survey", r.name) == folder
        survey = load_survey(folder)
        tracks.append(survey.track)
        truth = read_truth(out / r.truth)
        assert truth.attrs["survey"] == f"survey/{r.name}"
        # the car drives on its own track: every camera pose is on that survey's surface
        cost = survey.costmap.sample(truth.camera["position"][:, 0], truth.camera["position"][:, 1])
        assert np.mean(cost < 1.0) > 0.95
        assert 50.0 * 0.98 <= survey.track.length <= 120.0 * 1.02
    assert tracks[0].inner.shape != tracks[1].inner.shape or not np.allclose(tracks[0].inner, tracks[1].inner)


def test_same_seed_same_tracks_and_bags(world: dict, tmp_path: Path) -> None:
    cfg = world["cfg"].model_copy(update={"runs": 1})
    synth(tmp_path / "OUT", cfg)
    name = world["result"].runs[0].name
    a = (world["root"] / "OUT" / "survey" / name / "track.geojson").read_bytes()
    b = (tmp_path / "OUT" / "survey" / name / "track.geojson").read_bytes()
    assert a == b
    bag = world["result"].runs[0].bag
    assert (world["root"] / "OUT" / bag).read_bytes() == (tmp_path / "OUT" / bag).read_bytes()


def test_sync_and_label_take_the_folder_of_per_run_surveys(world: dict) -> None:
    from costmap_data.bags.config import ExtractConfig
    from costmap_data.bags.extract import extract
    from costmap_data.label.config import LabelConfig
    from costmap_data.label.label import LabelInputs, label
    from costmap_data.sync.config import SyncConfig
    from costmap_data.sync.sync import sync

    root = world["root"]
    out, data = root / "OUT", root / "DATA"
    extract(sorted((out / "bags").iterdir()), data, ExtractConfig())
    sync(data, SyncConfig(survey=out / "survey", extrinsics=out / "rig" / "extrinsics.yaml"))
    for r in world["result"].runs:
        report = json.loads((data / "synced" / r.name / "sync_report.json").read_text())
        assert report["usable"] > 0.8 * report["frames"]
    lcfg = LabelConfig(input_size=(320, 256), workers=1, min_overlap=0.5)
    label(LabelInputs(data, out / "survey", out / "rig" / "camera.yaml", out / "rig" / "extrinsics.yaml"), lcfg)
    from costmap_data.shards.layout import SHARD
    from costmap_data.shards.reader import list_shards, open_shard

    for r in world["result"].runs:
        shard = list_shards(data / "labeled" / r.name, SHARD)[0]
        with open_shard(shard, "costmap-data/labeled") as sh:
            assert sh.attrs["survey"] == str(out / "survey" / r.name)
            td = np.asarray(sh["topdown"][:], np.float32)
        assert 0.02 < float(np.mean(td < 0.5)) < 0.9  # the run's own track is under the car


def test_run_surveys_one_file_for_all(tmp_path: Path) -> None:
    s = RunSurveys(None)
    assert not s.per_run and s.path_for("any") is None
    assert s.for_run("a") is s.for_run("b")
