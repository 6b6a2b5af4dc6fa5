"""The report's evidence section: every score family with its interval, floors, skill, ceiling and false track."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

HOW_TO_READ = [
    "**Baselines** are predictions that never look at the image, fitted on the train split: the best single "
    "constant (the median target, optimal for this L1 score) and the per-pixel median (the \"average road\"). "
    "A score is only worth what it adds above the stronger of them.",
    "**Skill** = (score − baseline) / (1 − baseline): 0 means no better than the image-blind floor, 1 means "
    "perfect; compare networks by skill, not by score, because the floors differ between frames and targets.",
    "**Ceiling** is the score of the truth itself passed through the network's representation (down-sampled to "
    "its native output and back up; an image-plane map also projected to the top-down map). A gap between two "
    "networks that their ceilings already show is the representation's, not the perception's.",
]


def _f(v: Any) -> str:
    return "–" if v is None else f"{v:.3f}"


def _ci(v: Any) -> str:
    return "" if not v else f" [{v[0]:.3f}, {v[1]:.3f}]"


def evidence_rows(title: str, groups: Mapping[str, Any]) -> list[str]:
    """One Markdown table: a row per group of a family."""
    rows = {k: v for k, v in groups.items() if v}
    if not rows:
        return []
    lines = [f"| {title} | frames | score [95 %] | constant | per-pixel | skill [95 %] | ceiling | share of "
             "ceiling | drivable IoU [95 %] | false drivable [95 %] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in rows.items():
        ft = s.get("false_track") or {}
        lines.append(
            f"| {name} | {s['frames']} | {_f(s['score'])}{_ci(s.get('interval'))} | {_f(s.get('constant'))} | "
            f"{_f(s.get('per_pixel'))} | {_f(s.get('skill'))}{_ci(s.get('skill_interval'))} | "
            f"{_f(s.get('ceiling'))} | {_f(s.get('share_of_ceiling'))} | "
            f"{_f(ft.get('iou'))}{_ci(ft.get('iou_interval'))} | "
            f"{_f(ft.get('false_drivable'))}{_ci(ft.get('false_drivable_interval'))} |")
    return lines + [""]


def evidence_markdown(ev: Mapping[str, Any]) -> list[str]:
    """The section's Markdown lines from ``scores.json``'s ``evidence``."""
    boot, ft, base = ev["bootstrap"], ev["false_track"], ev["baselines"]
    const = ", ".join(f"{k} {v:.3f}" for k, v in base["constant"].items())
    lines = ["## Evidence: floors, ceilings, skill, false track, intervals", ""]
    ck = ev.get("checkpoint") or {}
    if ck:
        warn = (" **The checkpoint was chosen on the split scored here: these scores flatter it; retrain on a "
                "manifest with a val split.**" if ck.get("chosen_on_the_scored_split") else "")
        lines += [f"- Checkpoint: `best.pt` (step {ck.get('best_step')}) chosen on {ck.get('chosen_on')}"
                  + (f" ({', '.join(ck['val_runs'])})" if ck.get("val_runs") else "") + "." + warn]
    lines += [f"- {t}" for t in HOW_TO_READ]
    lines += [
        f"- Baselines fitted on the train split ({', '.join(base['train_runs'])}); best constants: {const}.",
        f"- Intervals: 95 % block bootstrap, blocks of {boot['block_frames']} consecutive scored frames within a "
        f"run, {boot['reps']} resamples, seed {boot['seed']}.",
        f"- False track: drivable = cost below the closed loop's crash threshold {ft['crash_threshold']:g}, over "
        f"known pixels {ft['range_m'][0]:g}–{ft['range_m'][1]:g} m ahead on the top-down map; false drivable = "
        "share of truly non-drivable pixels predicted drivable (track that is not there).",
        "",
        "## Evidence on the own frame (the paper's score)", "",
    ]
    own, td = ev["own_frame"], ev["topdown_frame"]
    lines += evidence_rows("own frame", {"overall": own["overall"]})
    for key, title in (("per_run", "run"), ("by_speed", "speed"), ("by_curvature", "curvature"),
                       ("by_distance_ahead", "ground seen, ahead")):
        lines += evidence_rows(title, own.get(key) or {})
    lines += ["## Evidence on the same top-down map in front of the car", ""]
    lines += evidence_rows("top-down map", {"all track": td["all_track"], "inside camera FOV": td["in_camera_fov"],
                                            "beyond camera FOV": td["beyond_camera_fov"]})
    for key, title in (("by_distance_ahead", "distance ahead"), ("per_run", "run"), ("by_speed", "speed"),
                       ("by_curvature", "curvature")):
        lines += evidence_rows(title, td[key])
    return lines
