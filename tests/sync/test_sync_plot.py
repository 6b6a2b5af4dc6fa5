"""sync.png without matplotlib: the chart helpers' ticks and mapping, and what the figure shows."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from costmap_data.sync.chart import BLUE, ORANGE, RED, Panel, limits, nice_ticks, tick_label
from costmap_data.sync.plot import SIZE, plot_run


def test_nice_ticks_and_labels() -> None:
    assert np.allclose(nice_ticks(0.0, 30.0), [0, 5, 10, 15, 20, 25, 30])
    assert np.allclose(nice_ticks(-13.2, 12.9), [-10, -5, 0, 5, 10])
    assert np.allclose(nice_ticks(2.0, 20.0), [5, 10, 15, 20])
    assert np.allclose(nice_ticks(2.0, 9.0), [2, 4, 6, 8])
    assert np.allclose(nice_ticks(0.0, 14.0), [0, 2.5, 5, 7.5, 10, 12.5])
    assert np.allclose(nice_ticks(0.001, 0.0042), [0.001, 0.002, 0.003, 0.004])
    assert tick_label(7.5, 2.5) == "7.5" and tick_label(10.0, 5.0) == "10" and tick_label(0.0015, 0.0005) == "0.0015"
    assert len(nice_ticks(1.0, 1.0)) == 1 and len(nice_ticks(float("nan"), 1.0)) == 0
    assert limits([np.array([np.nan, 2.0])]) == (1.5, 2.5) and limits([np.array([np.nan])]) == (0.0, 1.0)


def test_panel_maps_data_to_pixels_and_breaks_lines_at_nan() -> None:
    img = np.full((120, 220, 3), 255, np.uint8)
    panel = Panel(img, (10, 10, 200, 100), (0.0, 10.0), (0.0, 5.0))
    px, py = panel.to_px(np.array([0.0, 10.0, 5.0]), np.array([0.0, 5.0, 2.5]))
    assert np.allclose(px, [10, 210, 110]) and np.allclose(py, [110, 10, 60])
    panel.line(np.array([0.0, 4.0, np.nan, 6.0, 10.0]), np.full(5, 2.5), BLUE)
    row = img[60]
    blue = (row == BLUE).all(axis=1) | ((row[:, 0] > 120) & (row[:, 2] < 120))
    assert blue[20:80].all() and not blue[100:120].any() and blue[140:200].all()  # the NaN breaks the line
    panel.equal_aspect()
    assert np.isclose((panel.xlim[1] - panel.xlim[0]) / 200, (panel.ylim[1] - panel.ylim[0]) / 100)


def test_plot_run_draws_the_three_panels(tmp_path: Path) -> None:
    n = 400
    t = np.arange(n) / 40.0
    angle = t / t[-1] * 2 * np.pi
    position = np.c_[10 * np.cos(angle), 5 * np.sin(angle), np.zeros(n)]
    reason = np.zeros(n, np.uint8)
    reason[300:] = 4  # time_jump
    position[350:] = np.nan
    rings = [np.c_[8 * np.cos(angle), 3 * np.sin(angle)], np.c_[12 * np.cos(angle), 7 * np.sin(angle)]]
    gap = np.where(reason == 0, 20.0, np.nan)
    out = tmp_path / "sync.png"
    plot_run(out, run="run-x", rings=rings, t_s=t, position=position, reason=reason, gap_ms=gap,
             nearest_ms=np.full(n, 5.0), gps_xy=position[::4, :2], title_extra="pose source odom")
    img = cv2.imread(str(out))
    assert img is not None and img.shape == (SIZE[1], SIZE[0], 3)
    assert not list(tmp_path.glob("*.tmp*"))  # written atomically, nothing left beside it

    def has(colour: tuple[int, int, int], x0: int, x1: int) -> bool:
        return bool((img[:, x0:x1] == colour).all(axis=2).any())

    assert has(BLUE, 70, 470) and has(RED, 70, 470)  # usable frames; flagged frames with a position
    assert has(ORANGE, 580, 910)  # the nearest-sample line
    assert has(BLUE, 1090, 1420) and has(RED, 1090, 1420)  # ok and time_jump flags over time
