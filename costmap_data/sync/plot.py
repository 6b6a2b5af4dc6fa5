"""The per-run sync figure ``sync.png``: trajectory over the surveyed track, sync quality over time, flags."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from costmap_data.sync.flags import REASONS
from costmap_data.types import F64


def plot_run(
    path: Path,
    *,
    run: str,
    rings: Sequence[F64],
    t_s: F64,
    position: F64,
    reason: NDArray[np.uint8],
    gap_ms: F64,
    nearest_ms: F64,
    gps_t_s: F64 | None = None,
    gps_xy: F64 | None = None,
    title_extra: str = "",
) -> None:
    """Write a 3-panel PNG to ``path`` atomically (matplotlib's Agg canvas, no pyplot; no display needed).

    ``rings``: track boundaries (K, 2) in map; ``t_s`` (N,) frame times; ``position`` (N, 3) map; ``reason``
    (N,) codes; ``gap_ms``/``nearest_ms`` (N,) interpolation quality; optional GPS fixes for reference.
    The panels sit at fixed places (``tight_layout`` measured every label's extent and was a third of the
    plot's time; the flag names on the third panel's y axis get a fixed 0.09 of the width).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from costmap_data.io import atomic_path

    fig = Figure(figsize=(16, 5.2))
    FigureCanvasAgg(fig)
    top = 0.9 if title_extra else 0.93
    axes = [fig.add_axes((left, 0.1, width, top - 0.1)) for left, width in ((0.04, 0.3), (0.39, 0.25), (0.74, 0.25))]
    ax = axes[0]
    for ring in rings:
        r = np.asarray(ring)
        ax.plot(np.r_[r[:, 0], r[:1, 0]], np.r_[r[:, 1], r[:1, 1]], color="0.45", lw=1.0)
    if gps_xy is not None and len(gps_xy):
        ax.plot(gps_xy[:, 0], gps_xy[:, 1], ".", ms=1.5, color="tab:orange", alpha=0.5, label="GPS fixes")
    ok = reason == 0
    ax.plot(position[ok, 0], position[ok, 1], ".", ms=2, color="tab:blue", label="usable frames")
    bad = ~ok & np.isfinite(position[:, 0])
    if bad.any():
        ax.plot(position[bad, 0], position[bad, 1], "x", ms=3, color="tab:red", label="flagged frames")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("map x east (m)")
    ax.set_ylabel("map y north (m)")
    ax.set_title(f"{run}: trajectory over the survey")
    ax.legend(loc="best", fontsize=8)

    ax = axes[1]
    ax.plot(t_s, gap_ms, lw=0.8, label="bracketing gap")
    ax.plot(t_s, nearest_ms, lw=0.8, label="to nearest pose sample")
    ax.set_xlabel("time since first frame (s)")
    ax.set_ylabel("ms")
    ax.set_title("interpolation support per frame")
    ax.legend(loc="best", fontsize=8)

    ax = axes[2]
    codes = sorted(REASONS)
    ax.scatter(t_s, reason, s=4, c=np.where(reason == 0, "tab:blue", "tab:red"))
    ax.set_yticks(codes, [REASONS[c] for c in codes])
    ax.set_xlabel("time since first frame (s)")
    n_bad = int((reason != 0).sum())
    ax.set_title(f"flags: {n_bad} of {len(reason)} frames not usable")
    if title_extra:
        fig.suptitle(title_extra, fontsize=9)
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
