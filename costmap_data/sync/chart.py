"""Minimal line / scatter charts drawn with OpenCV on a BGR canvas (the sync figure), no matplotlib.

A :class:`Panel` is a rectangle of the canvas with data limits: it maps data to pixels, draws its frame, "nice"
ticks with labels, axis labels, a title, polylines (broken at NaN), dot and cross markers and a legend. Text is
OpenCV's Hershey sans-serif, anti-aliased. Drawing one 3-panel figure of a 1,200-frame run takes a few ms, where
matplotlib took ~0.2 s plus ~0.3 s to import in every sync process.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX
TEXT = (30, 30, 30)
GRID = (232, 232, 232)
FRAME = (90, 90, 90)
BLUE, ORANGE, RED, GREY = (180, 119, 31), (14, 127, 255), (40, 39, 214), (115, 115, 115)
"""matplotlib's tab:blue, tab:orange, tab:red and 0.45 grey, in BGR."""

Colour = tuple[int, int, int]


def text(img: np.ndarray, xy: tuple[float, float], s: str, scale: float = 0.45, colour: Colour = TEXT,
         anchor: str = "left") -> None:
    """Draw ``s`` with its baseline's left end (``anchor="left"``), centre or right end at ``xy``."""
    (w, _), _ = cv2.getTextSize(s, FONT, scale, 1)
    dx = {"left": 0, "centre": -w / 2, "right": -w}[anchor]
    cv2.putText(img, s, (int(round(xy[0] + dx)), int(round(xy[1]))), FONT, scale, colour, 1, cv2.LINE_AA)


def vertical_text(img: np.ndarray, centre: tuple[int, int], s: str, scale: float = 0.45) -> None:
    """Draw ``s`` rotated a quarter turn anticlockwise (a y-axis label) centred at ``centre``."""
    (w, h), base = cv2.getTextSize(s, FONT, scale, 1)
    flat = np.full((h + base + 2, w + 2, 3), 255, np.uint8)
    cv2.putText(flat, s, (1, h + 1), FONT, scale, TEXT, 1, cv2.LINE_AA)
    tile = np.asarray(cv2.rotate(flat, cv2.ROTATE_90_COUNTERCLOCKWISE))
    y0, x0 = centre[1] - tile.shape[0] // 2, centre[0] - tile.shape[1] // 2
    if y0 >= 0 and x0 >= 0 and y0 + tile.shape[0] <= img.shape[0] and x0 + tile.shape[1] <= img.shape[1]:
        img[y0:y0 + tile.shape[0], x0:x0 + tile.shape[1]] = np.minimum(img[y0:y0 + tile.shape[0],
                                                                           x0:x0 + tile.shape[1]], tile)


def nice_ticks(lo: float, hi: float, target: int = 6) -> np.ndarray:
    """Ticks at multiples of 1, 2, 2.5 or 5 x 10^k inside ``[lo, hi]``, about ``target`` of them."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return np.array([lo]) if math.isfinite(lo) else np.zeros(0)
    raw = (hi - lo) / max(1, target)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = mag * min((m for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw), default=10.0)
    first = math.ceil(lo / step - 1e-9) * step
    return np.arange(first, hi + step * 1e-9, step)


def tick_label(v: float, step: float) -> str:
    """``v`` with as many decimals as the tick step needs."""
    decimals = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
    if step > 0 and abs(step * 10**decimals - round(step * 10**decimals)) > 1e-6:
        decimals += 1
    return f"{v:.{decimals}f}"


def limits(values: Sequence[np.ndarray], pad: float = 0.05) -> tuple[float, float]:
    """Finite min/max of ``values`` widened by ``pad`` of the range (±0.5 around a single value; 0..1 if none)."""
    finite = [v[np.isfinite(v)] for v in (np.asarray(a, np.float64).ravel() for a in values)]
    finite = [v for v in finite if v.size]
    if not finite:
        return 0.0, 1.0
    lo, hi = min(float(v.min()) for v in finite), max(float(v.max()) for v in finite)
    if hi - lo < 1e-12:
        return lo - 0.5, hi + 0.5
    return lo - pad * (hi - lo), hi + pad * (hi - lo)


@dataclass
class Panel:
    """Axes at pixel rectangle ``(left, top, width, height)`` of ``img`` showing ``xlim`` x ``ylim``."""

    img: np.ndarray
    rect: tuple[int, int, int, int]
    xlim: tuple[float, float]
    ylim: tuple[float, float]
    legend_entries: list[tuple[str, Colour, str]] = field(default_factory=list)

    def equal_aspect(self) -> None:
        """Widen the x or y limits so one metre is as long on both axes (the data stay centred)."""
        left, top, w, h = self.rect
        (x0, x1), (y0, y1) = self.xlim, self.ylim
        scale = max((x1 - x0) / w, (y1 - y0) / h)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        self.xlim, self.ylim = (cx - scale * w / 2, cx + scale * w / 2), (cy - scale * h / 2, cy + scale * h / 2)

    def to_px(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        left, top, w, h = self.rect
        (x0, x1), (y0, y1) = self.xlim, self.ylim
        px = left + (np.asarray(x, np.float64) - x0) / (x1 - x0) * w
        py = top + h - (np.asarray(y, np.float64) - y0) / (y1 - y0) * h
        return px, py

    def axes(self, title: str, xlabel: str, ylabel: str, yticks: Sequence[tuple[float, str]] | None = None) -> None:
        """Frame, grid, ticks with labels, axis labels and title."""
        left, top, w, h = self.rect
        xt = nice_ticks(*self.xlim)
        ticks_y = [(v, tick_label(v, _step(nice_ticks(*self.ylim)))) for v in nice_ticks(*self.ylim)] \
            if yticks is None else list(yticks)
        for v in xt:
            px = int(round(float(self.to_px(np.array([v]), np.array([self.ylim[0]]))[0][0])))
            cv2.line(self.img, (px, top), (px, top + h), GRID, 1)
            cv2.line(self.img, (px, top + h), (px, top + h + 4), FRAME, 1)
            text(self.img, (px, top + h + 18), tick_label(float(v), _step(xt)), anchor="centre")
        for v, label in ticks_y:
            py = int(round(float(self.to_px(np.array([self.xlim[0]]), np.array([v]))[1][0])))
            cv2.line(self.img, (left, py), (left + w, py), GRID, 1)
            cv2.line(self.img, (left - 4, py), (left, py), FRAME, 1)
            text(self.img, (left - 7, py + 5), label, anchor="right")
        cv2.rectangle(self.img, (left, top), (left + w, top + h), FRAME, 1)
        text(self.img, (left + w / 2, top + h + 38), xlabel, anchor="centre")
        if ylabel:
            vertical_text(self.img, (left - 48, top + h // 2), ylabel)
        text(self.img, (left + w / 2, top - 10), title, scale=0.55, anchor="centre")

    def line(self, x: np.ndarray, y: np.ndarray, colour: Colour, label: str = "") -> None:
        """A polyline through the finite points, broken where x or y is not finite."""
        px, py = self.to_px(x, y)
        ok = np.isfinite(px) & np.isfinite(py)
        pts = np.round(np.where(ok[:, None], np.stack([px, py], axis=-1), 0.0) * 16).astype(np.int64)  # 1/16 px
        edges = np.flatnonzero(np.diff(np.r_[False, ok, False].astype(np.int8)))
        runs = [pts[a:b].astype(np.int32).reshape(-1, 1, 2) for a, b in zip(edges[::2], edges[1::2], strict=True)]
        cv2.polylines(self.img, [r for r in runs if len(r) > 1], False, colour, 1, cv2.LINE_AA, shift=4)
        if label:
            self.legend_entries.append((label, colour, "line"))

    def dots(self, x: np.ndarray, y: np.ndarray, colour: Colour, radius: int = 1, label: str = "",
             cross: bool = False) -> None:
        """A filled square of side ``2 radius + 1`` (or an x) at every finite point."""
        px, py = self.to_px(x, y)
        ok = np.isfinite(px) & np.isfinite(py)
        cx, cy = np.round(px[ok]).astype(np.int64), np.round(py[ok]).astype(np.int64)
        height, width = self.img.shape[:2]
        offsets = [(d, d) for d in range(-radius - 1, radius + 2)] + [(d, -d) for d in range(-radius - 1, radius + 2)] \
            if cross else [(dx, dy) for dx in range(-radius, radius + 1) for dy in range(-radius, radius + 1)]
        for dx, dy in offsets:
            xx, yy = cx + dx, cy + dy
            inside = (xx >= 0) & (xx < width) & (yy >= 0) & (yy < height)
            self.img[yy[inside], xx[inside]] = colour
        if label:
            self.legend_entries.append((label, colour, "x" if cross else "dot"))

    def legend(self, corner: str = "top-right") -> None:
        """A boxed list of the labelled series in a corner of the panel."""
        if not self.legend_entries:
            return
        left, top, w, h = self.rect
        width = max(cv2.getTextSize(s, FONT, 0.4, 1)[0][0] for s, _, _ in self.legend_entries) + 40
        height = 18 * len(self.legend_entries) + 8
        x0 = left + w - width - 8 if corner.endswith("right") else left + 8
        y0 = top + 8 if corner.startswith("top") else top + h - height - 8
        cv2.rectangle(self.img, (x0, y0), (x0 + width, y0 + height), (255, 255, 255), -1)
        cv2.rectangle(self.img, (x0, y0), (x0 + width, y0 + height), (200, 200, 200), 1)
        for k, (s, colour, kind) in enumerate(self.legend_entries):
            y = y0 + 16 + 18 * k
            if kind == "line":
                cv2.line(self.img, (x0 + 6, y - 4), (x0 + 26, y - 4), colour, 2, cv2.LINE_AA)
            elif kind == "x":
                cv2.drawMarker(self.img, (x0 + 16, y - 4), colour, cv2.MARKER_TILTED_CROSS, 7, 1)
            else:
                cv2.rectangle(self.img, (x0 + 14, y - 6), (x0 + 18, y - 2), colour, -1)
            text(self.img, (x0 + 32, y), s, scale=0.4)


def _step(ticks: np.ndarray) -> float:
    return float(ticks[1] - ticks[0]) if len(ticks) > 1 else 1.0
