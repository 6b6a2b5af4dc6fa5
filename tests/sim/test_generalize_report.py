"""scripts/generalize.py: held-out survey names and the report keeps same-distribution and unseen figures apart."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "generalize.py"


def _module():
    spec = importlib.util.spec_from_file_location("generalize_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


def _scores(path: Path, score: float, constant: float) -> None:
    fig = {"score": score, "interval": [score - 0.01, score + 0.01], "constant": constant, "per_pixel": constant - 0.1,
           "baseline": "constant", "skill": (score - constant) / (1 - constant), "skill_interval": [0.1, 0.2],
           "frames": 40}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"evidence": {"own_frame": {"overall": fig}, "topdown_frame": {"all_track": fig}}}))


def test_survey_names() -> None:
    g = _module()
    assert g.survey_name(Path("/x/autorally/marietta/track_boundaries.npz")) == "marietta"
    assert g.survey_name(Path("/x/gazebo/track.geojson")) == "gazebo"
    assert g.survey_name(Path("/x/my_field.geojson")) == "my_field"


def test_report_rows_and_laps(tmp_path: Path) -> None:
    g = _module()
    _scores(tmp_path / "runs" / "topdown" / "eval" / "scores.json", 0.9, 0.7)
    _scores(tmp_path / "heldout" / "marietta" / "eval" / "topdown" / "scores.json", 0.8, 0.75)
    drive = tmp_path / "heldout" / "marietta" / "drive" / "topdown" / "summary.json"
    drive.parent.mkdir(parents=True)
    drive.write_text(json.dumps({"target_speed": 6.0, "laps_attempted": 10, "laps_completed": 9, "failures": 1,
                                 "failure_reasons": ["left the track"], "avg_lap_s": 12.3, "wall_s": 300.0}))
    g.main(["report", "--out", str(tmp_path)])
    md = (tmp_path / "report.md").read_text()
    assert "| randomised test worlds (same distribution) | topdown | own_frame | 0.900 [0.890, 0.910]" in md
    assert "| unseen: marietta | topdown | topdown_frame | 0.800 [0.790, 0.810] | 0.750 (constant) | 0.200" in md
    assert "| marietta | 6.0 | 9 / 10 | 1" in md
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["unseen_tracks"]["marietta"]["drive"]["laps_completed"] == 9
    assert doc["same_track_distribution"]["topdown"]["own_frame"]["score"] == 0.9


def test_paper_finding_verdicts() -> None:
    g = _module()

    def fig(share: float, lo: float, hi: float, ceiling: float = 0.98) -> dict:
        return {"share_of_ceiling": share, "share_of_ceiling_interval": [lo, hi], "ceiling": ceiling}

    assert g.paper_finding(fig(0.6, 0.5, 0.7), fig(0.3, 0.2, 0.4, 0.8)).startswith("**holds**")
    assert g.paper_finding(fig(0.3, 0.2, 0.4), fig(0.6, 0.5, 0.7)).startswith("**does not hold (reversed)**")
    verdict = g.paper_finding(fig(0.5, 0.4, 0.6), fig(0.45, 0.35, 0.55))
    assert verdict.startswith("**not shown**") and "0.500 [0.400, 0.600]" in verdict
    assert g.paper_finding(fig(0.5, 0.4, 0.6), None).startswith("not judged")
