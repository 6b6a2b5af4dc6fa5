"""``report.md`` and a self-contained ``report.html`` (figures embedded as base64) of one evaluation."""

from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from costmap_data.io import atomic_write_text

PAPER_SCORES = {"topdown": 0.92, "imageplane": 0.82}
"""Held-out scores reported by Drews et al. (2017)."""


def _fmt(v: Any) -> str:
    return "–" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v)


def _table(title: str, rows: dict[str, Any]) -> list[str]:
    if not rows:
        return []
    lines = [f"| {title} | score |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v)} |" for k, v in rows.items()]
    return lines + [""]


def report_markdown(scores: dict[str, Any], figures: Sequence[Path]) -> str:
    """The report as Markdown (figures linked by file name)."""
    target = scores["target"]
    td = scores.get("topdown_frame", {})
    lines = [
        f"# Evaluation of `{scores.get('run_dir')}`",
        "",
        f"**{target}** network ({scores.get('preset')} preset) on the **{scores['split']}** split of "
        f"`{scores.get('data_dir')}`: **{scores['frames']} frames**.",
        "",
        f"- Paper score (1 − mean |prediction − truth| over track pixels): **{_fmt(scores['score'])}** "
        f"(paper: {PAPER_SCORES.get(target, float('nan')):.2f} for this target on real data).",
        f"- On the shared top-down map in front of the car: {_fmt(td.get('score_all_track'))} over all track "
        f"pixels, {_fmt(td.get('score_in_camera_fov'))} inside the camera's field of view"
        + (f", {_fmt(td.get('score_beyond_camera_fov'))} beyond it (around corners)"
           if td.get("score_beyond_camera_fov") is not None else "") + ".",
        f"- Share of the top-down track inside the camera's field of view: {_fmt(td.get('coverage_of_track'))} "
        "(an image-plane network can never predict the rest).",
        "",
    ]
    lines += _table("run", scores.get("per_run", {}))
    lines += _table("speed", scores.get("by_speed", {}))
    lines += _table("curvature", scores.get("by_curvature", {}))
    lines += _table("distance ahead (top-down frame)", td.get("by_distance_ahead", {}))
    if "evidence" in scores:
        from costmap_data.evaluate.metrics_report import evidence_markdown

        lines += evidence_markdown(scores["evidence"])
    if "ablation" in scores:
        lines += ["## Ablation (occlusion by a dataset-mean box)", "",
                  "| frame | box | base error | largest error increase |", "|---|---|---|---|"]
        for frame, per_box in scores["ablation"].items():
            for box, v in per_box.items():
                lines.append(f"| {frame} | {box} px | {v['base_error']:.3f} | {v['max_increase']:.3f} |")
        lines.append("")
    lines += ["## Figures", ""]
    lines += [f"![{f.stem}]({f.name})" for f in figures]
    return "\n".join(lines) + "\n"


STYLE = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse;"
         "margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px}img{max-width:100%}")


def _md_to_html(md: str, figures: Sequence[Path]) -> str:
    """The report as one self-contained HTML page (``markdown`` with tables; figures embedded as base64 PNG)."""
    import markdown

    for f in figures:
        if f.is_file():
            uri = "data:image/png;base64," + base64.b64encode(f.read_bytes()).decode()
            md = md.replace(f"]({f.name})", f"]({uri})")
    heading = next((line[2:] for line in md.splitlines() if line.startswith("# ")), "Evaluation")
    title = html.escape(heading.replace("`", ""))
    body = markdown.markdown(md, extensions=["tables"], output_format="html")
    return (f"<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>"
            f"<style>{STYLE}</style></head>\n<body>\n{body}\n</body></html>\n")


def write_report(out_dir: Path, scores: dict[str, Any], figures: Sequence[Path]) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.html`` into ``out_dir``."""
    md = report_markdown(scores, figures)
    atomic_write_text(Path(out_dir) / "report.md", md)
    atomic_write_text(Path(out_dir) / "report.html", _md_to_html(md, figures))
    return Path(out_dir) / "report.md", Path(out_dir) / "report.html"
