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
    best: dict[str, float] = {}
    for _, s in rows:
        if s.get("score") is not None:
            best[s["target"]] = max(best.get(s["target"], -1.0), float(s["score"]))
    verdict: dict[str, Any] = {"best": best}
    if "topdown" in best and "imageplane" in best:
        holds = best["topdown"] > best["imageplane"]
        verdict["paper_finding_holds"] = holds
        lines += ["", f"Paper's finding (top-down scores higher than image-plane; paper: 0.92 vs 0.82): "
                      f"**{'holds' if holds else 'does NOT hold'}** on this data "
                      f"(top-down {best['topdown']:.3f} vs image-plane {best['imageplane']:.3f})."]
    return "\n".join(lines) + "\n", verdict
