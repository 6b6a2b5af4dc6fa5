"""compare on synthetic scores.json documents: the evidence tables, seeds, and the beyond-the-ceiling verdict."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from costmap_data.evaluate.compare import compare_table


def _m(score: float, ceiling: float, gap_ci: list[float], skill_ci: list[float]) -> dict:
    return {"score": score, "interval": [score - 0.01, score + 0.01], "constant": 0.75, "per_pixel": 0.8,
            "skill": (score - 0.8) / 0.2, "skill_interval": skill_ci, "ceiling": ceiling,
            "gap_to_ceiling": ceiling - score, "gap_to_ceiling_interval": gap_ci, "frames": 100,
            "false_track": {"iou": 0.9, "iou_interval": [0.88, 0.92], "false_drivable": 0.05}}


def _doc(tmp: Path, name: str, target: str, all_track: dict, in_fov: dict) -> Path:
    ev = {"own_frame": {"overall": all_track, "per_run": {"r": all_track}},
          "topdown_frame": {"all_track": all_track, "in_camera_fov": in_fov, "beyond_camera_fov": None,
                            "by_distance_ahead": {"0-4 m": in_fov}}}
    doc = {"target": target, "preset": "demo", "split": "test", "frames": 100, "score": all_track["score"],
           "topdown_frame": {"score_all_track": all_track["score"]}, "evidence": ev}
    path = tmp / name / "eval" / "scores.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(doc))
    return tmp / name


def test_topdown_beats_imageplane_beyond_the_ceiling_only_when_the_gaps_intervals_separate(tmp_path: Path) -> None:
    td = _doc(tmp_path, "td", "topdown", _m(0.92, 0.98, [0.05, 0.07], [0.55, 0.65]),
              _m(0.93, 0.98, [0.04, 0.06], [0.6, 0.7]))
    ip = _doc(tmp_path, "ip", "imageplane", _m(0.78, 0.86, [0.075, 0.09], [-0.2, -0.0]),
              _m(0.84, 0.90, [0.05, 0.07], [0.1, 0.3]))
    table, verdict = compare_table([td, ip])
    b = verdict["beyond_ceiling"]
    assert b["all track"]["topdown_closer_to_ceiling"] is True  # gaps [0.05, 0.07] vs [0.075, 0.09]
    assert b["all track"]["score_gap"] == pytest.approx(0.14) and b["all track"]["ceiling_gap"] == pytest.approx(0.12)
    assert b["inside camera FOV"]["topdown_closer_to_ceiling"] is None  # [0.04, 0.06] vs [0.05, 0.07] overlap
    assert b["inside camera FOV"]["topdown_skill_higher"] is True
    assert "not distinguishable" in table and "| same map: inside camera FOV | td | topdown |" in table
    assert "| same map, ahead 0-4 m | ip | imageplane |" in table and "| own frame, run r | td |" in table
    assert "Across seeds" not in table


def test_seeds_give_mean_and_sd_and_the_verdict_uses_the_mean(tmp_path: Path) -> None:
    runs = [_doc(tmp_path, f"td{k}", "topdown", _m(0.90 + 0.01 * k, 0.99, [0.0, 0.1], [0.0, 1.0]),
                 _m(0.9, 0.98, [0.0, 0.1], [0.0, 1.0])) for k in range(3)]
    runs += [_doc(tmp_path, f"ip{k}", "imageplane", _m(0.80, 0.86, [0.0, 0.1], [0.0, 1.0]),
                  _m(0.8, 0.9, [0.0, 0.1], [0.0, 1.0])) for k in range(3)]
    table, verdict = compare_table(runs)
    assert "## Across seeds (mean ± sd)" in table
    assert "| same map: all track | topdown | 3 | 0.910 ± 0.010 |" in table
    b = verdict["beyond_ceiling"]["all track"]
    assert b["topdown"]["score"] == pytest.approx(0.91) and b["topdown"]["seeds"] == 3
    # gaps: top-down 0.08 ± 1.96·0.01/√3, image-plane 0.06 ± 0: image-plane is closer to its ceiling
    assert b["topdown_closer_to_ceiling"] is False


def test_scores_json_paths_are_named_by_their_run(tmp_path: Path) -> None:
    from costmap_data.evaluate.compare import run_name

    assert run_name(tmp_path / "td") == "td"
    assert run_name(tmp_path / "td" / "eval-v2" / "scores.json") == "td"
    assert run_name(tmp_path / "mine" / "scores.json") == "mine"
