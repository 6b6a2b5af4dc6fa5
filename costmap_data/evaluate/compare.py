"""``costmap-data compare``: a side-by-side table of evaluated runs and the paper's finding on this data.

With the runs' ``evidence`` (scores.json of this version) it adds, for every metric, each run's score and skill with
their 95 % intervals, the constant / per-pixel baselines, the ceiling and the false track; with several runs of a
target (seeds), mean ± sd across them; and the verdict that matters: does top-down beat image-plane on the same
top-down map *beyond* the difference their representations' ceilings already make (gap to ceiling, skill)?
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from costmap_data.evaluate.evaluate import load_scores


def _f(v: Any) -> str:
    return "–" if v is None else f"{v:.3f}"


def run_name(path: Path) -> str:
    """The run a compared path names: RUN, or RUN for RUN/eval*/scores.json (any scores.json: its folder)."""
    if path.suffix != ".json":
        return path.name
    folder = path.parent
    return folder.parent.name if folder.name.startswith("eval") else folder.name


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
            f"| {run_name(path)} | {s['target']} | {s.get('preset', '–')} | {s['split']} | {s['frames']} | "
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
    ev = [(path, sc) for path, sc in rows if "evidence" in sc]
    if ev:
        lines += evidence_tables(ev)
        lines += seed_tables(ev)
        ceiling_lines, verdict["beyond_ceiling"] = ceiling_verdict(ev)
        lines += ceiling_lines
    return "\n".join(lines) + "\n", verdict


METRICS: dict[str, tuple[str, ...]] = {
    "own frame (paper's score)": ("own_frame", "overall"),
    "same map: all track": ("topdown_frame", "all_track"),
    "same map: inside camera FOV": ("topdown_frame", "in_camera_fov"),
    "same map: beyond camera FOV": ("topdown_frame", "beyond_camera_fov"),
}
"""The headline metrics: label -> path into ``evidence``; the breakdowns follow from the families below."""
FAMILIES = {"own frame": "own_frame", "same map": "topdown_frame"}
BREAKDOWNS = {"per_run": "run", "by_speed": "speed", "by_curvature": "curvature", "by_distance_ahead": "ahead"}


def _get(doc: dict[str, Any], path: Sequence[str]) -> Any:
    for key in path:
        doc = doc.get(key) if isinstance(doc, dict) else None  # type: ignore[assignment]
    return doc


def _ci(v: Any) -> str:
    return "" if not v else f" [{v[0]:.3f}, {v[1]:.3f}]"


def _metric_paths(rows: Sequence[tuple[Path, dict[str, Any]]]) -> dict[str, tuple[str, ...]]:
    paths = dict(METRICS)
    for label, fam in FAMILIES.items():
        for b, what in BREAKDOWNS.items():
            keys = sorted({k for _, s in rows for k in (_get(s["evidence"], (fam, b)) or {})})
            paths.update({f"{label}, {what} {k}": (fam, b, k) for k in keys})
    return paths


def evidence_tables(rows: Sequence[tuple[Path, dict[str, Any]]]) -> list[str]:
    """Both networks x every metric: score and skill with intervals, floors, ceiling, false track."""
    lines = ["", "## Every metric with its floor, ceiling and interval", "",
             "| metric | run | target | score [95 %] | constant | per-pixel | skill [95 %] | ceiling | gap to ceiling "
             "[95 %] | drivable IoU [95 %] | false drivable [95 %] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, path in _metric_paths(rows).items():
        for run, s in rows:
            m = _get(s["evidence"], path)
            if not m:
                continue
            ft = m.get("false_track") or {}
            lines.append(
                f"| {label} | {run_name(run)} | {s['target']} | {_f(m['score'])}{_ci(m.get('interval'))} | "
                f"{_f(m.get('constant'))} | {_f(m.get('per_pixel'))} | {_f(m.get('skill'))}"
                f"{_ci(m.get('skill_interval'))} | {_f(m.get('ceiling'))} | {_f(m.get('gap_to_ceiling'))}"
                f"{_ci(m.get('gap_to_ceiling_interval'))} | {_f(ft.get('iou'))}{_ci(ft.get('iou_interval'))} | "
                f"{_f(ft.get('false_drivable'))}{_ci(ft.get('false_drivable_interval'))} |")
    return lines


SEED_FIELDS = ("score", "skill", "ceiling", "gap_to_ceiling")


def seed_summary(rows: Sequence[tuple[Path, dict[str, Any]]]) -> dict[str, dict[str, dict[str, Any]]]:
    """{target: {metric: {field: [mean, sd, n]}}} across the runs (seeds) of each target, headline metrics."""
    import numpy as np

    out: dict[str, dict[str, dict[str, Any]]] = {}
    for target in sorted({s["target"] for _, s in rows}):
        mine = [s for _, s in rows if s["target"] == target]
        for label, path in METRICS.items():
            for fld in (*SEED_FIELDS, "iou", "false_drivable"):
                vals = [(_get(s["evidence"], (*path, "false_track", fld)) if fld in ("iou", "false_drivable")
                         else _get(s["evidence"], (*path, fld))) for s in mine]
                v = np.array([x for x in vals if x is not None], np.float64)
                if len(v):
                    out.setdefault(target, {}).setdefault(label, {})[fld] = [
                        float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else None, len(v)]
    return out


def seed_tables(rows: Sequence[tuple[Path, dict[str, Any]]]) -> list[str]:
    """Mean ± sd across seeds, when a target has more than one run."""
    summary = seed_summary(rows)
    if not any(f["score"][2] > 1 for t in summary.values() for f in t.values() if "score" in f):
        return []
    lines = ["", "## Across seeds (mean ± sd)", "",
             "| metric | target | seeds | score | skill | ceiling | gap to ceiling | drivable IoU | false drivable |",
             "|---|---|---|---|---|---|---|---|---|"]

    def ms(v: Any) -> str:
        return "–" if not v else f"{v[0]:.3f}" + (f" ± {v[1]:.3f}" if v[1] is not None else "")

    for label in METRICS:
        for target, per in summary.items():
            f = per.get(label)
            if f:
                lines.append(f"| {label} | {target} | {f['score'][2]} | {ms(f.get('score'))} | {ms(f.get('skill'))} | "
                             f"{ms(f.get('ceiling'))} | {ms(f.get('gap_to_ceiling'))} | {ms(f.get('iou'))} | "
                             f"{ms(f.get('false_drivable'))} |")
    return lines


def _above(a: Sequence[float] | None, b: Sequence[float] | None) -> bool | None:
    """True when interval ``a`` lies wholly above ``b``, False when wholly below, None when they overlap."""
    if not a or not b:
        return None
    return True if a[0] > b[1] else False if a[1] < b[0] else None


def _pick(rows: Sequence[tuple[Path, dict[str, Any]]], target: str, path: Sequence[str]) -> dict[str, Any] | None:
    """The ``target`` run's figures on ``path``; with several runs (seeds) their means, each interval the mean ±
    1.96 sd/√n across seeds (seed-to-seed spread; never the best seed, which would flatter)."""
    import numpy as np

    cands = [_get(s["evidence"], path) for _, s in rows if s["target"] == target]
    cands = [c for c in cands if c and c.get("score") is not None]
    if len(cands) <= 1:
        return cands[0] if cands else None
    out: dict[str, Any] = {"seeds": len(cands)}
    for key in ("score", "skill", "ceiling", "gap_to_ceiling"):
        v = np.array([c[key] for c in cands if c.get(key) is not None], np.float64)
        if len(v) != len(cands):
            out[key] = None
            continue
        half = 1.96 * float(v.std(ddof=1)) / np.sqrt(len(v))
        out[key] = float(v.mean())
        out[f"{key}_interval"] = [out[key] - half, out[key] + half]
    out["interval"] = out.pop("score_interval", None)
    return out


VERDICT_FIELDS = ("score", "skill", "skill_interval", "ceiling", "gap_to_ceiling", "gap_to_ceiling_interval")


def ceiling_verdict(rows: Sequence[tuple[Path, dict[str, Any]]]) -> tuple[list[str], dict[str, Any]]:
    """Does top-down beat image-plane on the same map beyond the ceiling difference? Per region (all track, inside
    the camera's FOV): the score gap vs the ceiling gap, and the gap to ceiling and skill with their intervals."""
    out: dict[str, Any] = {}
    lines = ["", "## Beyond the ceiling: perception, not representation", ""]
    for region, path in (("all track", ("topdown_frame", "all_track")),
                         ("inside camera FOV", ("topdown_frame", "in_camera_fov"))):
        td, ip = _pick(rows, "topdown", path), _pick(rows, "imageplane", path)
        if td is None or ip is None or td.get("ceiling") is None or ip.get("ceiling") is None:
            continue
        closer = _above(ip.get("gap_to_ceiling_interval"), td.get("gap_to_ceiling_interval"))
        skill_higher = _above(td.get("skill_interval"), ip.get("skill_interval"))
        d_score, d_ceiling = td["score"] - ip["score"], td["ceiling"] - ip["ceiling"]
        out[region] = {"score_gap": d_score, "ceiling_gap": d_ceiling, "beyond_ceiling_gap": d_score - d_ceiling,
                       "topdown_closer_to_ceiling": closer, "topdown_skill_higher": skill_higher,
                       "topdown": {k: td.get(k) for k in VERDICT_FIELDS} | {"seeds": td.get("seeds", 1)},
                       "imageplane": {k: ip.get(k) for k in VERDICT_FIELDS} | {"seeds": ip.get("seeds", 1)}}
        word = {True: "**yes**", False: "**no, the reverse**", None: "**not distinguishable** (intervals overlap)"}
        lines.append(
            f"- Same map, {region}: top-down {td['score']:.3f} vs image-plane {ip['score']:.3f} (gap "
            f"{d_score:+.3f}); their ceilings {td['ceiling']:.3f} vs {ip['ceiling']:.3f} (gap {d_ceiling:+.3f}). "
            f"Gap to ceiling: top-down {td['gap_to_ceiling']:.3f}{_ci(td.get('gap_to_ceiling_interval'))}, "
            f"image-plane {ip['gap_to_ceiling']:.3f}{_ci(ip.get('gap_to_ceiling_interval'))}. Top-down beats "
            f"image-plane beyond the ceiling difference: {word[closer]}. Skill {_f(td.get('skill'))}"
            f"{_ci(td.get('skill_interval'))} vs {_f(ip.get('skill'))}{_ci(ip.get('skill_interval'))}: higher "
            f"for top-down: {word[skill_higher]}.")
    if len(lines) == 3:
        return [], out
    return lines, out
