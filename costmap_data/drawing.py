"""Text, colour bars, legends and metre scales on BGR uint8 panels (the PNG figures of show and evaluate).

One font everywhere: DejaVu Sans (shipped with matplotlib) rendered anti-aliased through Pillow, white on a solid
dark caption bar, so text reads the same on white, black and photographic panels. Captions shrink, then wrap, to fit
their panel: nothing is cut.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import cv2
import numpy as np

BAR = (32, 32, 32)
"""Caption bar and legend box colour (BGR)."""
TEXT = (255, 255, 255)
CAPTION_PX = 15
MIN_PX = 11


@lru_cache(maxsize=16)
def _font(size: int) -> Any:
    from matplotlib import font_manager
    from PIL import ImageFont

    return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)


def text_width(text: str, size: int = CAPTION_PX) -> int:
    """Width in pixels of ``text`` at ``size``."""
    return int(np.ceil(_font(size).getlength(text)))


def put_text(img: np.ndarray, xy: tuple[int, int], text: str, size: int = CAPTION_PX,
             colour: tuple[int, int, int] = TEXT) -> np.ndarray:
    """Draw ``text`` with its top-left corner at ``xy`` (in place; BGR colour) and return ``img``."""
    from PIL import Image, ImageDraw

    x, y = xy
    w, h = text_width(text, size) + 2, int(size * 1.35) + 2
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, img.shape[1]), min(y + h, img.shape[0])
    if x1 <= x0 or y1 <= y0:
        return img
    region = Image.fromarray(np.ascontiguousarray(img[y0:y1, x0:x1, ::-1]))
    ImageDraw.Draw(region).text((x - x0, y - y0), text, font=_font(size), fill=colour[::-1])
    img[y0:y1, x0:x1] = np.asarray(region)[:, :, ::-1]
    return img


def _wrap(text: str, width: int, size: int) -> list[str]:
    lines: list[str] = []
    for word in text.split(" "):
        if lines and text_width(lines[-1] + " " + word, size) <= width:
            lines[-1] += " " + word
        else:
            lines.append(word)
    return lines


def caption(img: np.ndarray, text: str, size: int | None = None) -> np.ndarray:
    """A solid dark bar across the top of ``img`` with ``text`` in white (in place), shrunk and then wrapped to fit
    the panel's width; returns ``img``. The default size grows with tall panels (15 px up to 256 rows)."""
    size = size or max(CAPTION_PX, round(img.shape[0] / 30))
    room = img.shape[1] - 10
    while size > MIN_PX and text_width(text, size) > room:
        size -= 1
    lines = _wrap(text, room, size) if text_width(text, size) > room else [text]
    line_h = int(size * 1.35)
    cv2.rectangle(img, (0, 0), (img.shape[1] - 1, 6 + line_h * len(lines)), BAR, -1)
    for k, line in enumerate(lines):
        put_text(img, (5, 3 + k * line_h), line, size)
    return img


def colorbar(height: int, kind: str, title: Sequence[str], ticks: Sequence[tuple[float, str]] = ((1.0, "1"),
             (0.5, "0.5"), (0.0, "0")), width: int = 96) -> np.ndarray:
    """A vertical colour-bar panel (``height`` x ``width``): ``kind`` is ``grey`` (cost: 0 black, 1 white) or
    ``inferno`` (error); ``title`` lines on top (name, unit); ``ticks`` (value in [0, 1], text)."""
    panel = np.full((height, width, 3), BAR, np.uint8)
    top = 8 + int(CAPTION_PX * 1.35) * len(title)
    bottom = height - 12
    for k, line in enumerate(title):
        size = CAPTION_PX if text_width(line) <= width - 8 else MIN_PX
        put_text(panel, (4, 4 + k * int(CAPTION_PX * 1.35)), line, size)
    if bottom - top < 10:
        return panel
    ramp = np.linspace(1.0, 0.0, bottom - top)[:, None].repeat(18, axis=1)
    grey = (ramp * 255).astype(np.uint8)
    strip = cv2.applyColorMap(grey, cv2.COLORMAP_INFERNO) if kind == "inferno" else \
        cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    panel[top:bottom, 8:26] = strip
    cv2.rectangle(panel, (7, top - 1), (26, bottom), (200, 200, 200), 1)
    for value, text in ticks:
        y = int(round(bottom - 1 - value * (bottom - top - 1)))
        cv2.line(panel, (26, y), (31, y), (220, 220, 220), 1)
        put_text(panel, (34, y - 8), text, 13)
    return panel


def legend(img: np.ndarray, entries: Sequence[tuple[tuple[int, int, int], str]], corner: str = "bottom-left",
           size: int = 13, swatch: str = "line") -> np.ndarray:
    """A dark box with a colour swatch (a ``line`` for drawn lines, a ``box`` for filled areas) and text per entry,
    in a corner of ``img`` (in place); returns ``img``."""
    line_h = int(size * 1.45)
    w = 30 + max(text_width(t, size) for _, t in entries) + 8
    h = 6 + line_h * len(entries)
    x0 = 4 if corner.endswith("left") else img.shape[1] - w - 4
    y0 = img.shape[0] - h - 4 if corner.startswith("bottom") else 4
    cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), BAR, -1)
    for k, (colour, text) in enumerate(entries):
        y = y0 + 4 + k * line_h
        if swatch == "box":
            cv2.rectangle(img, (x0 + 6, y + 3), (x0 + 24, y + line_h - 3), colour, -1)
            cv2.rectangle(img, (x0 + 6, y + 3), (x0 + 24, y + line_h - 3), (200, 200, 200), 1)
        else:
            cv2.line(img, (x0 + 6, y + line_h // 2), (x0 + 24, y + line_h // 2), colour, 3, cv2.LINE_AA)
        put_text(img, (x0 + 30, y), text, size)
    return img


def scale_bar(img: np.ndarray, metres_per_px: float, corner: str = "bottom-right") -> np.ndarray:
    """A metre scale (1, 2, 5, 10, 20 or 50 m, about a quarter of the width) on a top-down panel (in place)."""
    target = img.shape[1] / 4 * metres_per_px
    length = max((m for m in (1, 2, 5, 10, 20, 50) if m <= target), default=1)
    px = int(round(length / metres_per_px))
    label = f"{length} m"
    w = max(px, text_width(label, 13)) + 12
    h = 30
    x0 = img.shape[1] - w - 4 if corner.endswith("right") else 4
    y0 = img.shape[0] - h - 4
    cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), BAR, -1)
    put_text(img, (x0 + 6, y0 + 2), label, 13)
    y = y0 + h - 8
    cv2.line(img, (x0 + 6, y), (x0 + 6 + px, y), TEXT, 2)
    for x in (x0 + 6, x0 + 6 + px):
        cv2.line(img, (x, y - 4), (x, y + 3), TEXT, 2)
    return img
