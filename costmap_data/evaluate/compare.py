"""``costmap-data compare``: a side-by-side table of evaluated runs and the paper's finding on this data."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from costmap_data.evaluate.evaluate import load_scores


def _f(v: Any) -> str:
    return "–" if v is None else f"{v:.3f}"


def compare_table(runs: Sequence[Path]) -> tuple[str, dict[str, Any]]:
    """Markdown table of the runs' scores, and a verdict on "top-down scores higher than image-plane"."""
    rows = [(Path(r), load_scores(Path(r))) for r in runs]
    lines = [
        "| run | target | preset | split | frames | paper score | top-down frame: all track | in camera FOV |"
        " FOV share of track |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for path, s in rows:
        td = s.get("topdown_frame", {})
        lines.append(
            f"| {path.name} | {s['target']} | {s.get('preset', '–')} | {s['split']} | {s['frames']} | "
            f"{_f(s['score'])} | {_f(td.get('score_all_track'))} | {_f(td.get('score_in_camera_fov'))} | "
            f"{_f(td.get('coverage_of_track'))} |")
    verdict: dict[str, Any] = {}
    metrics = {
        "own_frame": ("its own target frame (the paper's score: 0.92 top-down vs 0.82 image-plane)",
                      lambda s: s.get("score")),
        "topdown_frame": ("the same top-down map in front of the car (image-plane projected through img_H_map)",
                          lambda s: s.get("topdown_frame", {}).get("score_all_track")),
    }
    for key, (what, get) in metrics.items():
        best: dict[str, float] = {}
        for _, s in rows:
            v = get(s)
            if v is not None:
                best[s["target"]] = max(best.get(s["target"], -1.0), float(v))
        verdict[key] = {"best": best}
        if "topdown" in best and "imageplane" in best:
            holds = best["topdown"] > best["imageplane"]
            verdict[key]["topdown_higher"] = holds
            lines.append(f"\nTop-down scores {'higher' if holds else 'NOT higher'} than image-plane on {what}: "
                         f"{best['topdown']:.3f} vs {best['imageplane']:.3f}.")
    if "topdown_higher" in verdict["own_frame"]:
        verdict["paper_finding_holds"] = bool(verdict["own_frame"]["topdown_higher"])
        lines.append(f"\nPaper's finding (top-down scores higher than image-plane): "
                     f"**{'holds' if verdict['paper_finding_holds'] else 'does NOT hold'}** on this data by the "
                     "paper's own-frame score.")
    return "\n".join(lines) + "\n", verdict
