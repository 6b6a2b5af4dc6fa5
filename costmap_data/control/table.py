"""Outputs of closed-loop driving: ``laps.csv``, ``summary.json``, the trajectory PNG, and the paper's Table 1.

Table 1 of Drews et al. (2017) gives, per method and target speed, the average lap time and the top speed in
each direction, or "failure" where the method could not complete its laps without intervention.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.io import atomic_path, atomic_write_json, atomic_write_text

PAPER_TABLE1 = {
    ("TD", 5.0): ((16.98, 4.37), (18.09, 4.99)),
    ("TD", 6.0): ((12.19, 6.38), None),
    ("TD", 7.0): ((10.84, 6.91), (11.27, 6.51)),
    ("TD", 8.0): ((10.13, 7.47), None),
    ("IP", 6.0): ((14.48, 5.67), None),
}
"""(method, target speed) -> ((ccw avg lap s, top speed), (cw ...) or None for 'failure') from the paper."""


def write_outputs(result: Any, out_dir: Path, track: Any, config: Any) -> list[Path]:
    """Write laps.csv, summary.json, drive_config.json and trajectory.png into ``out_dir``."""
    out_dir = Path(out_dir)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["lap", "time_s", "top_speed_mps", "min_track_cost", "max_track_cost", "failure"])
    for lap in result.laps:
        w.writerow([lap.lap, f"{lap.time_s:.3f}", f"{lap.top_speed_mps:.3f}", f"{lap.min_track_cost:.4f}",
                    f"{lap.max_track_cost:.4f}", lap.failure])
    atomic_write_text(out_dir / "laps.csv", buf.getvalue())
    atomic_write_json(out_dir / "summary.json", result.summary)
    config.save(out_dir / "drive_config.json")
    png = plot_trajectory(out_dir / "trajectory.png", result, track)
    return [out_dir / "laps.csv", out_dir / "summary.json", png]


def plot_trajectory(path: Path, result: Any, track: Any) -> Path:
    """The driven trajectory over the surveyed track, coloured by speed, failures marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    for line in (track.inner, track.outer):
        closed = np.vstack([line, line[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="0.2", lw=1.5)
    traj = result.trajectory
    if len(traj):
        sc = ax.scatter(traj[:, 0], traj[:, 1], c=traj[:, 2], s=1.5, cmap="viridis")
        fig.colorbar(sc, ax=ax, label="speed (m/s)")
    if result.failures_xy:
        f = np.array(result.failures_xy)
        ax.scatter(f[:, 0], f[:, 1], marker="x", color="red", s=60, label="failure (intervention)")
        ax.legend(loc="upper right")
    s = result.summary
    avg = s.get("avg_lap_s")
    ax.set_title(f"{s.get('costmap')} ({s.get('target')}) {s.get('direction')} @ {s.get('target_speed')} m/s: "
                 f"{s.get('laps_completed')}/{s.get('laps_attempted')} laps, "
                 f"avg {avg:.2f} s" if avg else f"{s.get('costmap')} {s.get('direction')}: no lap completed")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def _cell(s: Mapping[str, Any] | None) -> tuple[str, str]:
    if s is None:
        return "–", "–"
    if s.get("failures", 0) or not s.get("laps_completed"):
        done = f"{s.get('laps_completed', 0)}/{s.get('laps_attempted', 0)}"
        return f"failure ({done} laps)", f"{s['top_speed_mps']:.2f}"
    return f"{s['avg_lap_s']:.2f}", f"{s['top_speed_mps']:.2f}"


def table1(summaries: Sequence[Mapping[str, Any]]) -> str:
    """The paper's Table 1 as Markdown from drive summaries (method = truth / TD / IP), with the paper's values."""
    names = {"truth": "ground truth", "topdown": "TD", "imageplane": "IP"}
    rows: dict[tuple[str, float], dict[str, Mapping[str, Any]]] = {}
    for s in summaries:
        rows.setdefault((names.get(str(s["target"]), str(s["target"])), float(s["target_speed"])), {})[
            str(s["direction"])] = s
    lines = ["| method | target speed | CCW avg lap (s) | CCW top speed (m/s) | CW avg lap (s) | CW top speed (m/s) |"
             " paper CCW | paper CW |", "|---|---|---|---|---|---|---|---|"]
    order = {"ground truth": 0, "TD": 1, "IP": 2}
    for (method, speed), by_dir in sorted(rows.items(), key=lambda kv: (order.get(kv[0][0], 9), kv[0][1])):
        ccw, cw = _cell(by_dir.get("ccw")), _cell(by_dir.get("cw"))
        paper = PAPER_TABLE1.get((method, speed))
        pc = "–" if paper is None else f"{paper[0][0]:.2f} / {paper[0][1]:.2f}"
        pw = "–" if paper is None else ("failure" if paper[1] is None else f"{paper[1][0]:.2f} / {paper[1][1]:.2f}")
        lines.append(f"| {method} | {speed:g} m/s | {ccw[0]} | {ccw[1]} | {cw[0]} | {cw[1]} | {pc} | {pw} |")
    # Lap time lost against ground truth at the same speed and direction (the paper: TD 17 %, IP 29 %).
    losses = []
    for (method, speed), by_dir in rows.items():
        truth = rows.get(("ground truth", speed), {})
        for d, s in by_dir.items():
            t = truth.get(d)
            if method != "ground truth" and t and t.get("avg_lap_s") and s.get("avg_lap_s"):
                losses.append(f"{method} {speed:g} m/s {d}: {100 * (s['avg_lap_s'] / t['avg_lap_s'] - 1):+.0f} %")
    if losses:
        lines += ["", "Lap time relative to ground truth (paper: top-down +17 %, image-plane +29 % at best): "
                  + "; ".join(sorted(losses)) + "."]
    return "\n".join(lines) + "\n"


def write_table(path: Path, summaries: Sequence[Mapping[str, Any]]) -> Path:
    """Write Table 1 as Markdown to ``path``."""
    atomic_write_text(path, table1(summaries))
    return path


def write_sweep_summary(path: Path, summaries: Sequence[Mapping[str, Any]]) -> None:
    """All summaries of a sweep as one JSON list."""
    atomic_write_json(path, list(summaries))
