"""The per-run sync figure ``sync.png``: trajectory over the surveyed track, sync quality over time, flags.

Drawn with OpenCV (:mod:`costmap_data.sync.chart`): a few ms per run. matplotlib took ~0.2 CPU-s per run and ~0.3 s
to import in every sync process, about a third of the stage's CPU on make demo's world.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from costmap_data.sync.chart import BLUE, GREY, ORANGE, RED, Panel, limits, text
from costmap_data.sync.flags import REASONS
from costmap_data.types import F64

SIZE = (1440, 468)
"""Width, height of the figure in pixels."""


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
    """Write a 3-panel PNG to ``path`` atomically.

    ``rings``: track boundaries (K, 2) in map; ``t_s`` (N,) frame times; ``position`` (N, 3) map; ``reason``
    (N,) codes; ``gap_ms``/``nearest_ms`` (N,) interpolation quality; optional GPS fixes for reference.
    """
    import cv2

    from costmap_data.io import atomic_path

    img = np.full((SIZE[1], SIZE[0], 3), 255, np.uint8)
    top, height = (58 if title_extra else 40), SIZE[1] - (58 if title_extra else 40) - 62
    if title_extra:
        text(img, (SIZE[0] / 2, 20), title_extra, scale=0.42, anchor="centre")
    _trajectory(Panel(img, (70, top, 400, height), (0, 1), (0, 1)), run, rings, position, reason, gps_xy)
    quality = Panel(img, (580, top, 330, height), limits([t_s]), limits([gap_ms, nearest_ms]))
    quality.axes("interpolation support per frame", "time since first frame (s)", "ms")
    quality.line(t_s, gap_ms, BLUE, "bracketing gap")
    quality.line(t_s, nearest_ms, ORANGE, "to nearest pose sample")
    quality.legend()
    codes = sorted(REASONS)
    flags = Panel(img, (1090, top, 330, height), limits([t_s]), (min(codes) - 0.5, max(codes) + 0.5))
    n_bad = int((reason != 0).sum())
    flags.axes(f"flags: {n_bad} of {len(reason)} frames not usable", "time since first frame (s)", "",
               yticks=[(c, REASONS[c]) for c in codes])
    ok = reason == 0
    flags.dots(t_s[ok], reason[ok].astype(np.float64), BLUE, radius=1)
    flags.dots(t_s[~ok], reason[~ok].astype(np.float64), RED, radius=1)
    with atomic_path(Path(path)) as tmp:
        if not cv2.imwrite(str(tmp) + ".png", img):
            raise OSError(f"could not write {tmp}")
        Path(str(tmp) + ".png").replace(tmp)


def _trajectory(panel: Panel, run: str, rings: Sequence[F64], position: F64, reason: NDArray[np.uint8],
                gps_xy: F64 | None) -> None:
    ok = reason == 0
    bad = ~ok & np.isfinite(position[:, 0])
    xs = [np.asarray(r)[:, 0] for r in rings] + [position[:, 0]]
    ys = [np.asarray(r)[:, 1] for r in rings] + [position[:, 1]]
    panel.xlim, panel.ylim = limits(xs), limits(ys)
    panel.equal_aspect()
    panel.axes(f"{run}: trajectory over the survey", "map x east (m)", "map y north (m)")
    for ring in rings:
        r = np.asarray(ring)
        panel.line(np.r_[r[:, 0], r[:1, 0]], np.r_[r[:, 1], r[:1, 1]], GREY)
    if gps_xy is not None and len(gps_xy):
        panel.dots(gps_xy[:, 0], gps_xy[:, 1], ORANGE, radius=0, label="GPS fixes")
    panel.dots(position[ok, 0], position[ok, 1], BLUE, radius=1, label="usable frames")
    if bad.any():
        panel.dots(position[bad, 0], position[bad, 1], RED, radius=1, label="flagged frames", cross=True)
    panel.legend()
