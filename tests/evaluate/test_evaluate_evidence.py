"""scores.json's evidence on the tiny fixture: the constant baseline against an independent computation, and the
presence and consistency of skill, ceilings, false track and intervals for every family."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from costmap_data.evaluate.evaluate import EvaluateConfig, evaluate


def _split_arrays(data: Path, split: str, target: str) -> tuple[np.ndarray, np.ndarray]:
    from costmap_data.label.dataset import open_labeled, split_frames
    from costmap_data.label.manifest import read_manifest

    truths, masks = [], []
    for ref in split_frames(read_manifest(data), split):
        with open_labeled(ref.path) as shard:
            truths.append(shard.targets(target, [ref.index])[0])
            masks.append(shard.score_masks(target, [ref.index])[0])
    return np.stack(truths), np.stack(masks)


@pytest.mark.parametrize("target", ["topdown", "imageplane"])
def test_evidence_is_complete_and_the_constant_is_independently_right(
        tiny_labelled: Path, tiny_runs: dict[str, Path], tmp_path: Path, one_torch_thread: None, target: str) -> None:
    result = evaluate(tiny_runs[target], tiny_labelled, EvaluateConfig(device="cpu", bootstrap_block=1,
                                                                        bootstrap_reps=200), out_dir=tmp_path)
    ev = json.loads((tmp_path / "scores.json").read_text())["evidence"]
    manifest = json.loads((tiny_labelled / "manifest.json").read_text())
    assert ev["baselines"]["train_runs"] == manifest["splits"]["train"]
    assert not set(manifest["splits"]["val"]) & (set(manifest["splits"]["train"]) | set(manifest["splits"]["test"]))
    # Independent: the median of the train split's scored targets, scored on the test split.
    for t, family in ((target, ev["own_frame"]["overall"]), ("topdown", ev["topdown_frame"]["all_track"])):
        tr, tm = _split_arrays(tiny_labelled, "train", t)
        c = float(np.median(tr[tm].astype(np.float64)))
        assert ev["baselines"]["constant"][t] == pytest.approx(c, abs=1e-3)
        te, sm = _split_arrays(tiny_labelled, "test", t)
        assert family["constant"] == pytest.approx(1 - np.abs(te[sm] - c).mean(), abs=0.005)
    own = ev["own_frame"]["overall"]
    assert own["score"] == pytest.approx(result.scores["score"], abs=1e-6)
    assert own["interval"][0] <= own["score"] <= own["interval"][1]
    base = max(own["constant"], own["per_pixel"])
    assert own["skill"] == pytest.approx((own["score"] - base) / (1 - base))
    assert own["ceiling"] <= 1.0 and own["ceiling"] > own["per_pixel"]
    td = ev["topdown_frame"]
    assert td["all_track"]["score"] == pytest.approx(result.scores["topdown_frame"]["score_all_track"], abs=1e-6)
    ft = td["all_track"]["false_track"]
    assert 0 <= ft["iou"] <= 1 and 0 <= ft["false_drivable"] <= 1 and ft["ceiling_iou"] >= ft["iou"] - 0.5
    assert ev["false_track"]["crash_threshold"] == 0.65
    for family in ("per_run", "by_speed", "by_curvature"):
        assert set(ev["own_frame"][family]) == set(result.scores[family])
    assert set(td["by_distance_ahead"]) == set(result.scores["topdown_frame"]["by_distance_ahead"])
    if target == "imageplane":  # its own pixels by the distance of the ground they see
        bins = ev["own_frame"]["by_distance_ahead"]
        assert set(bins) <= {"0-4 m", "4-8 m", "8-12.8 m", ">12.8 m"} and "0-4 m" in bins
        assert sum(b["pixels"] for b in bins.values()) == own["pixels"]  # every track pixel sees ground ahead
    else:
        assert ev["own_frame"]["by_distance_ahead"] == {}
    assert (tmp_path / "baselines.npz").is_file()
    assert ev["checkpoint"]["chosen_on"] == "val" and ev["checkpoint"]["val_runs"] == manifest["splits"]["val"]
    assert ev["checkpoint"]["chosen_on_the_scored_split"] is False


def test_report_has_the_evidence_tables(tiny_labelled: Path, tiny_runs: dict[str, Path], tmp_path: Path,
                                        one_torch_thread: None) -> None:
    evaluate(tiny_runs["topdown"], tiny_labelled, EvaluateConfig(device="cpu", bootstrap_reps=50), out_dir=tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert "## Evidence on the own frame" in md and "**Skill** = (score − baseline)" in md
    assert "| own frame | frames | score [95 %] | constant | per-pixel | skill [95 %] | ceiling |" in md
    assert "| beyond camera FOV |" in md and "crash threshold 0.65" in md
    assert "<h2>Evidence on the same top-down map in front of the car</h2>" in (tmp_path / "report.html").read_text()


def test_baselines_are_cached_per_manifest(tiny_labelled: Path, tmp_path: Path) -> None:
    import shutil

    from costmap_data.evaluate.metrics_pass import checkpoint_provenance, fit_baselines

    first = fit_baselines(tiny_labelled, tmp_path)
    cache = tmp_path / "baselines.npz"
    mtime = cache.stat().st_mtime_ns
    again = fit_baselines(tiny_labelled, tmp_path)
    assert cache.stat().st_mtime_ns == mtime and again.constant == first.constant
    assert np.array_equal(again.per_pixel["topdown"], first.per_pixel["topdown"])
    other = tmp_path / "DATA2"
    shutil.copytree(tiny_labelled, other)
    doc = json.loads((other / "manifest.json").read_text())
    doc["splits"]["train"], doc["splits"]["val"] = doc["splits"]["val"], doc["splits"]["train"]
    (other / "manifest.json").write_text(json.dumps(doc))
    refit = fit_baselines(other, tmp_path)  # another manifest: the cache is not reused
    assert refit.train_runs == doc["splits"]["train"] and refit.manifest_sha256 != first.manifest_sha256
    # A run from before the val split: its best.pt was chosen on test, and the report says so.
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "train_result.json").write_text(json.dumps({"best_step": 5}))
    assert checkpoint_provenance(tmp_path / "old", "test")["chosen_on_the_scored_split"] is True
