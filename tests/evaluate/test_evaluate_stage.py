"""evaluate and compare end to end: label tiny runs, train the tiny preset briefly, score, report, compare."""

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from costmap_data.cli.main import app
from costmap_data.evaluate.compare import compare_table
from costmap_data.evaluate.evaluate import EvaluateConfig, evaluate
from costmap_data.geometry.reproject import Reprojector
from costmap_data.geometry.rig import default_rig
from costmap_data.geometry.topdown import TopdownGrid
from costmap_data.label.config import LabelConfig
from costmap_data.label.targets import TargetBuilder
from costmap_data.track import load_survey
from tests.label.test_label_stage import centreline_poses


def test_evaluate_writes_scores_report_and_figures(tiny_labelled: Path, tiny_runs: dict[str, Path]) -> None:
    labelled, runs = tiny_labelled, tiny_runs
    result = evaluate(runs["topdown"], labelled, EvaluateConfig(ablation=True, boxes=[16, 32],
                                                                ablation_frames=1, device="cpu"))
    s = json.loads((result.out_dir / "scores.json").read_text())
    assert s["target"] == "topdown" and s["split"] == "test" and s["frames"] == 8
    assert 0.0 <= s["score"] <= 1.0
    assert set(s["per_run"]) == set(json.loads((labelled / "manifest.json").read_text())["splits"]["test"])
    assert s["by_curvature"] and s["by_speed"] and s["topdown_frame"]["by_distance_ahead"]
    cov = s["topdown_frame"]["coverage_of_track"]
    assert 0.05 < cov < 0.95  # the camera sees part of the top-down track, not all of it
    assert {"16", "32"} <= set(next(iter(s["ablation"].values())))
    for name in ("frames.png", "reprojection.png", "ablation_0.png", "report.md", "report.html"):
        assert (result.out_dir / name).is_file(), name
    html = (result.out_dir / "report.html").read_text()
    assert "data:image/png;base64," in html and "<table>" in html


def test_compare_table_and_cli(tiny_labelled: Path, tiny_runs: dict[str, Path]) -> None:
    labelled, runs = tiny_labelled, tiny_runs
    runner = CliRunner()
    for target, run in runs.items():
        res = runner.invoke(app, ["evaluate", str(run), "--data", str(labelled), "--device", "cpu"])
        assert res.exit_code == 0, res.output
        assert f"{target} score" in res.output
    res = runner.invoke(app, ["evaluate", str(runs["topdown"]), "--data", str(labelled), "--device", "cpu"])
    assert res.exit_code == 0 and "nothing to do" in res.output  # same checkpoint, data and config: a no-op
    table, verdict = compare_table([runs["topdown"], runs["imageplane"]])
    assert "| topdown |" in table and "| imageplane |" in table
    assert isinstance(verdict["paper_finding_holds"], bool)
    res = runner.invoke(app, ["compare", str(runs["topdown"]), str(runs["imageplane"])])
    assert res.exit_code == 0 and "Paper's finding" in res.output
    res = runner.invoke(app, ["compare", str(labelled)])
    assert res.exit_code == 7 and "no scores.json" in res.output
    res = runner.invoke(app, ["evaluate", str(runs["topdown"]), "--data", str(labelled), "--box", "a,b"])
    assert res.exit_code == 2 and "comma-separated integers" in res.output


def test_projection_of_imageplane_truth_equals_topdown_truth() -> None:
    """Reprojecting the image-plane truth through img_H_map gives the top-down truth (interpolation tolerance)."""
    rig = default_rig()
    survey = load_survey(None)
    cfg = LabelConfig()
    builder = TargetBuilder(rig, survey.costmap, cfg)
    rep = Reprojector(TopdownGrid(), builder.input_camera.K, rig.camera.D, cfg.input_size, cfg.output_size)
    for pose in centreline_poses(4, offset=123):
        t = builder.build(pose)
        projected, covered = rep.project(t.imageplane, t.img_H_map, pose)
        assert 0.2 < covered.mean() < 0.9
        # Compare where the image-plane sampling is fine enough (within ~8 m ahead) and on known pixels.
        near = covered.copy()
        near[:48] = False
        diff = np.abs(projected - t.topdown)[near]
        assert np.median(diff) < 0.02 and np.mean(diff) < 0.05
