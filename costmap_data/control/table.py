"""Outputs of closed-loop driving: ``laps.csv``, ``summary.json``, the trajectory PNG, and the paper's Table 1.

Table 1 of Drews et al. (2017) gives, per method and target speed, the average lap time and the top speed in
each direction, or "failure" where the method could not complete its laps without intervention.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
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
    """Two panels over the surveyed track: the laps told apart (one colour each, the start and the direction of
    travel marked, failures crossed) and the speed along the trajectory (colour bar in m/s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_laps, ax_speed) = plt.subplots(1, 2, figsize=(13, 6), dpi=110)
    for ax in (ax_laps, ax_speed):
        for line in (track.inner, track.outer):
            closed = np.vstack([line, line[:1]])
            ax.plot(closed[:, 0], closed[:, 1], color="0.25", lw=1.2)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    traj = result.trajectory
    laps = list(getattr(result, "laps", []))
    ends = list(getattr(result, "lap_ends", [])) or [len(traj)]
    if len(traj):
        colours = plt.get_cmap("tab10")
        start = 0
        for k, end in enumerate([*ends, len(traj)] if ends[-1] < len(traj) else ends):
            seg = traj[start:end]
            if len(seg) > 1:
                lap = laps[k] if k < len(laps) else None
                what = "unfinished" if lap is None else (f"failed ({lap.failure})" if lap.failure
                                                          else f"{lap.time_s:.2f} s")
                ax_laps.plot(seg[:, 0], seg[:, 1], color=colours(k % 10), lw=2.2 - 0.3 * (k % 4),
                             ls=("-", "--", "-.", ":")[k % 4], label=f"lap {k + 1}: {what}")
            start = end
        ahead = min(len(traj) - 1, 40)
        ax_laps.plot(*traj[0, :2], marker="*", ms=16, color="gold", mec="black", ls="none", label="start", zorder=5)
        ax_laps.annotate("", xy=traj[ahead, :2], xytext=traj[0, :2],
                         arrowprops={"arrowstyle": "->", "lw": 2, "color": "black"}, zorder=6)
        sc = ax_speed.scatter(traj[:, 0], traj[:, 1], c=traj[:, 2], s=1.5, cmap="viridis")
        fig.colorbar(sc, ax=ax_speed, label="speed (m/s)", shrink=0.85)
    if result.failures_xy:
        f = np.array(result.failures_xy)
        for ax in (ax_laps, ax_speed):
            ax.scatter(f[:, 0], f[:, 1], marker="x", color="red", s=70, zorder=7, label="failure (put back)")
    ax_laps.legend(loc="upper right", fontsize=8, framealpha=0.9, ncol=2 if len(ends) > 6 else 1)
    ax_laps.set_title("laps")
    ax_speed.set_title("speed")
    fig.suptitle(_trajectory_title(result.summary))
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def _trajectory_title(s: Mapping[str, Any]) -> str:
    """E.g. "top-down network map, ccw, target 6 m/s: 3/3 laps, mean lap 12.41 s"."""
    costmap, target = str(s.get("costmap")), str(s.get("target"))
    if costmap == "truth" or target == "truth":
        method = "ground-truth cost map"
    else:
        method = f"{target.replace('imageplane', 'image-plane').replace('topdown', 'top-down')} map ({costmap})"
    avg = s.get("avg_lap_s")
    laps = f"{s.get('laps_completed')}/{s.get('laps_attempted')} laps"
    tail = f"{laps}, mean lap {avg:.2f} s" if avg else f"{laps}: no lap completed"
    return f"{method}, {s.get('direction')}, target {s.get('target_speed')} m/s: {tail}"


T95 = (12.71, 4.30, 3.18, 2.78, 2.57, 2.45, 2.36, 2.31, 2.26, 2.23, 2.20, 2.18, 2.16, 2.14, 2.13, 2.12, 2.11, 2.10,
       2.09, 2.09, 2.08, 2.07, 2.07, 2.06, 2.06, 2.06, 2.05, 2.05, 2.05, 2.04)
"""Two-sided 95 % Student t quantiles for 1..30 degrees of freedom (1.96 beyond)."""

METHODS = {"truth": "ground truth", "topdown": "TD", "imageplane": "IP", "oracle-topdown": "oracle TD",
           "oracle-imageplane": "oracle IP"}
ORDER = {"ground truth": 0, "oracle TD": 1, "TD": 2, "oracle IP": 3, "IP": 4}


@dataclass
class Cell:
    """The laps of one method, target speed and direction, pooled over seeds."""

    laps: list[float]
    attempted: int
    failures: int
    top_speed: float

    @property
    def mean(self) -> float | None:
        return float(np.mean(self.laps)) if self.laps else None

    @property
    def half_width(self) -> float | None:
        """Half width of the 95 % confidence interval of the mean lap time (t distribution)."""
        n = len(self.laps)
        if n < 2:
            return None
        t = T95[n - 2] if n - 1 <= len(T95) else 1.96
        return float(t * np.std(self.laps, ddof=1) / np.sqrt(n))

    @property
    def failures_per_10(self) -> float:
        return 10.0 * self.failures / self.attempted if self.attempted else float("nan")


def pool(summaries: Sequence[Mapping[str, Any]]) -> dict[tuple[str, float, str], Cell]:
    """(method, target speed, direction) -> :class:`Cell`, all seeds together."""
    cells: dict[tuple[str, float, str], Cell] = {}
    for s in summaries:
        key = (METHODS.get(str(s["target"]), str(s["target"])), float(s["target_speed"]), str(s["direction"]))
        laps = s.get("lap_times_s")
        if laps is None:  # summaries written before lap times were recorded: the average stands for each lap
            laps = [s["avg_lap_s"]] * int(s.get("laps_completed", 0)) if s.get("avg_lap_s") else []
        cell = cells.setdefault(key, Cell([], 0, 0, 0.0))
        cell.laps += [float(v) for v in laps]
        cell.attempted += int(s.get("laps_attempted", 0))
        cell.failures += int(s.get("failures", 0))
        cell.top_speed = max(cell.top_speed, float(s.get("top_speed_mps", 0.0)))
    return cells


def _fmt(cell: Cell | None, truth: Cell | None) -> list[str]:
    if cell is None:
        return ["–"] * 4
    if cell.mean is None:
        lap = "failure (0 laps)"
    else:
        hw = cell.half_width
        lap = f"{cell.mean:.2f}" + (f" ± {hw:.2f}" if hw is not None else "") + f" (n={len(cell.laps)})"
    vs = "–"
    if truth is not None and truth.mean and cell.mean is not None and cell is not truth:
        vs = f"{100 * (cell.mean / truth.mean - 1):+.1f} %"
    return [lap, f"{cell.top_speed:.2f}", f"{cell.failures_per_10:.1f}", vs]


def _setup_line(summaries: Sequence[Mapping[str, Any]]) -> str:
    def values(get: Any) -> str:
        return ", ".join(sorted({str(get(s)) for s in summaries}))

    return ("Controller model: " + values(lambda s: (s.get("controller") or {}).get("model", "bicycle-nominal"))
            + "; rollouts x horizon: " + values(lambda s: f"{s['mppi']['rollouts']} x {s['mppi']['horizon']}")
            + "; seeds: " + values(lambda s: s.get("seed", 0))
            + "; map latency (ms): " + values(lambda s: f"{s.get('map_latency_ms', 0.0):.0f}")
            + "; real-time factor: " + values(lambda s: f"{s['real_time_factor']:.1f}" if s.get("real_time_factor")
                                               else "?") + ".")


def table1(summaries: Sequence[Mapping[str, Any]]) -> str:
    """The paper's Table 1 as Markdown from drive summaries, pooled over seeds, with the paper's values.

    Per method, target speed and direction: mean lap time ± the 95 % interval of the mean (n completed laps), top
    speed, failures (interventions) per 10 laps, lap time against ground truth at the same speed and direction.
    """
    cells = pool(summaries)
    head = ("| method | target speed | CCW lap (s) | CCW top (m/s) | CCW fail/10 | CCW vs truth | CW lap (s) "
            "| CW top (m/s) | CW fail/10 | CW vs truth | paper CCW | paper CW |")
    lines = [head, "|" + "---|" * 12]
    rows = sorted({(m, v) for m, v, _ in cells}, key=lambda mv: (ORDER.get(mv[0], 9), mv[1]))
    for method, speed in rows:
        parts = []
        for d in ("ccw", "cw"):
            parts += _fmt(cells.get((method, speed, d)), cells.get(("ground truth", speed, d)))
        paper = PAPER_TABLE1.get((method, speed))
        pc = "–" if paper is None else f"{paper[0][0]:.2f} / {paper[0][1]:.2f}"
        pw = "–" if paper is None else ("failure" if paper[1] is None else f"{paper[1][0]:.2f} / {paper[1][1]:.2f}")
        lines.append(f"| {method} | {speed:g} m/s | " + " | ".join(parts) + f" | {pc} | {pw} |")
    lines += ["", _setup_line(summaries),
              "Paper (real car): lap time against the GPS/map controller +17 % top-down, +29 % image-plane."]
    return "\n".join(lines) + "\n"


def write_table(path: Path, summaries: Sequence[Mapping[str, Any]]) -> Path:
    """Write Table 1 as Markdown to ``path``."""
    atomic_write_text(path, table1(summaries))
    return path


def write_sweep_summary(path: Path, summaries: Sequence[Mapping[str, Any]]) -> None:
    """All summaries of a sweep as one JSON list."""
    atomic_write_json(path, list(summaries))
