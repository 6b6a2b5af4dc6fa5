"""Figure text and keys: captions fit their panel (shrunk, then wrapped), colour bars, legends, metre scales."""

from __future__ import annotations

import numpy as np

from costmap_data.drawing import BAR, caption, colorbar, legend, scale_bar, text_width


def test_caption_is_a_solid_bar_and_long_text_wraps_instead_of_being_cut() -> None:
    img = np.full((256, 320, 3), 255, np.uint8)
    caption(img, "worst: run-2 #0, score 0.619")
    assert (img[1, :] == BAR).all()  # a solid bar across the whole width
    bar_rows = int((img[:, 300] == BAR).all(axis=1).sum())
    assert 18 <= bar_rows <= 30
    text = "worst: alpha_autorally0_2016-05-11-13-53-07 #12345, score 0.619 on the held-out test split"
    assert text_width(text) > 320
    tall = np.full((256, 320, 3), 255, np.uint8)
    caption(tall, text)
    assert int((tall[:, 318] == BAR).all(axis=1).sum()) > 2 * 16  # two or more lines
    assert (tall[100:] == 255).all()  # the panel below the caption is untouched


def test_colorbar_legend_and_scale() -> None:
    bar = colorbar(256, "inferno", ["|error|", "(cost)"])
    assert bar.shape == (256, 96, 3)
    column = bar[60:240, 16].astype(int)
    assert column[0].sum() > column[-1].sum() + 300  # bright (1) on top, dark (0) at the bottom
    img = np.full((200, 300, 3), 255, np.uint8)
    legend(img, [((0, 0, 255), "surveyed boundaries"), ((0, 255, 0), "centreline")])
    box = img[150:196, 4:30]
    assert ((box == (0, 0, 255)).all(axis=2)).any() and ((box == (0, 255, 0)).all(axis=2)).any()
    img = np.zeros((256, 320, 3), np.uint8)
    scale_bar(img, 0.05)  # 320 px = 16 m: a quarter is 4 m -> a 2 m bar of 40 px
    white = (img == 255).all(axis=2)
    widest = max(int(np.ptp(np.flatnonzero(r))) if r.any() else 0 for r in white)
    assert 40 <= widest <= 44
