"""JPEG damage that libjpeg decodes without a complaint: impossible header tables, and a DC offset over a raster
suffix of the image that its neighbouring frames do not have.

Random bytes in a JPEG's entropy-coded data usually make libjpeg warn (``check_decodes`` drops those frames). About
one damaged frame in eight (64 random bytes; measured on synth frames) decodes cleanly: the Huffman decoder
resynchronises with the right block count, so only the DC predictors are off and every MCU after the damaged ones,
in raster order, is shifted by a constant per colour component. This module catches what can be caught cheaply:

- :mod:`costmap_data.bags.jpegheader` checks the tables a decoder uses without validating them (no encoder writes
  repeated or impossible Huffman symbols or zero quantisation steps) and runs of zero bytes in the scan that the
  file's own tables decode to blocks no encoder writes; it returns the MCU layout of the scan.
- :func:`dc_planes` turns the 1/8-scale decode that the strict check makes anyway into per-MCU means of Y, Cb and
  Cr (the DC coefficients, unclipped where the image is not saturated).
- :class:`OffsetCheck` compares each frame with the frames before and after it on the same topic (the frames that
  decoded, in log order): a corrupt frame differs from *both* by the same constant over the same raster suffix,
  starting mid-row (the staircase of :func:`staircase_scores`; in the last MCU row the within-row tests of
  :func:`last_row_scores`). Camera motion between frames is the noise; the thresholds were set above every clean
  frame measured (BENCHMARKS.md, reliability). Not caught: offsets small against the motion between frames, damage
  in the first MCU row or within two MCUs of a row's end, frames whose neighbours are missing or differ in size,
  images under 3x4 MCUs; JPEGs with restart intervals or progressive scans are not tested (their DC predictors
  reset or are refined, so the offset looks different).

Output is a pure function of the sequence of frames, so it does not depend on threads, workers or chunking.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from costmap_data.bags.jpegheader import Layout

THRESHOLDS = np.array([5.5, 4.5, 4.5], np.float32)
"""Score (a robust z: the weakest of the ten tests against both neighbours) above which a frame is corrupt, for Y,
Cb, Cr. The highest scores of clean frames were 4.1 / 2.9 / 3.2 (28,664 frames judged: synth at 8 and 40 Hz, and
40 Hz taken every 5th frame; built-in and randomised worlds; 640x512, 320x256, 96x64; 1280x1024 binned: 3.8 / 2.1
/ 2.3 of 2,852; BENCHMARKS.md, reliability); corrupt frames reach hundreds."""
ONE_SIDED = np.array([15.0, 8.5, 11.0], np.float32)
"""The same for the first and last frame of a topic, judged against the two frames on its one side (clean maxima
11.4 / 6.4 / 8.6 over the same frames, each judged so)."""
LAST_ROW = np.array([8.0, 12.0, 11.0], np.float32)
"""The same for an offset that starts in the last MCU row, judged against the frames before and after it by the
within-row tests alone (:func:`last_row_scores`): clean maxima 5.4 / 7.9 / 7.2 over the same frames (1.5x)."""
LAST_GATE = 3.0
"""Those tests run only where the row tests of the row above the last (which see part of such an offset) score
over this in some channel: 2-5 % of clean frames, so the cost stays small."""
MIN_SEGMENT = 2
"""MCUs on each side of a candidate split within a row."""
RATIO = 3.0
"""The estimates of one offset (five tests against each neighbour) may differ by this factor at most."""
MAX_COLUMNS = 40
"""Wider grids of MCUs are binned (:func:`dc_planes`)."""
_YCC = np.array([[0.299, 0.587, 0.114], [-0.168736, -0.331264, 0.5], [0.5, -0.418688, -0.081312]], np.float32)


def dc_planes(img: np.ndarray, layout: Layout) -> np.ndarray | None:
    """Per-MCU means (float32, shape (channels, rows, cols)) of Y or Y/Cb/Cr of a 1/8-scale decode; None when the
    layout is not testable or the image is smaller than 3x4 MCUs.

    Images over MAX_COLUMNS MCUs wide are binned by whole squares of MCUs to at most that many columns, so every
    image size is judged on a grid like the one the thresholds were measured on (640x512: 40x32 MCUs); an offset
    starting inside a bin then shows as part of it (the tests allow estimates a factor RATIO apart).
    """
    if not layout.testable:
        return None
    h, w = img.shape[:2]
    mh, mw = layout.mcu_h, layout.mcu_w
    rows, cols = h // mh, w // mw  # a partial MCU at the edge is left out
    if rows < 3 or cols < 2 * MIN_SEGMENT:
        return None
    import cv2

    f = max(1, cols // MAX_COLUMNS)
    rows, cols = rows // f, cols // f
    crop = np.ascontiguousarray(img[:rows * mh * f, :cols * mw * f], np.float32)
    px = cv2.resize(crop, (cols, rows), interpolation=cv2.INTER_AREA)  # exact means of whole blocks
    if px.ndim == 3 and px.shape[2] == 3:
        return np.ascontiguousarray(cv2.transform(px, _YCC).transpose(2, 0, 1))
    return px.reshape(1, rows, cols)


def staircase_z(field: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """z-scores and values of the five tests of a raster-suffix offset starting at MCU (r, c), every candidate.

    ``field`` (channels, R, C) is a difference of two frames' DC planes. With the offset d from MCU (r, c) on:
    A = mean(F[r, c:]) - mean(F[r-1, c:]), B = mean(F[r+1, :c]) - mean(F[r, :c]), C = mean(F[r, c:]) -
    mean(F[r, :c]) are all ~d, while a horizontal band of change (a moving horizon) gives A and B of opposite
    signs; G and T (:func:`_rows_tests`) test that the rows below, down to the bottom of the image, carry it too
    (a moving object or a passing shadow changes a part of the image only). Values are winsorised at 4 sigma
    outside their row's 10-90 % range (one garbage MCU cannot dominate, a row holding both levels keeps them);
    sigma per row is a robust scale of horizontal neighbour differences (the offset adds to one of those per row
    at most). Both arrays are (channels, 5, R-2, C-2*MIN_SEGMENT+1), for r = 1..R-2 and c = MIN_SEGMENT..
    C-MIN_SEGMENT.
    """
    pre, suf, sig, cs = _segments(field)
    cols = field.shape[2]
    s0, s1, s2 = sig[:, :-2, None] ** 2, sig[:, 1:-1, None] ** 2, sig[:, 2:, None] ** 2
    a = suf[:, 1:-1] - suf[:, :-2]
    b = pre[:, 2:] - pre[:, 1:-1]
    c = suf[:, 1:-1] - pre[:, 1:-1]
    za = a / np.sqrt((s0 + s1) / (cols - cs))
    zb = b / np.sqrt((s1 + s2) / cs)
    zc = c / np.sqrt(s1 * (1 / cs + 1 / (cols - cs)))
    rows_z, rows_v = _rows_tests(field)
    shape = a.shape
    z = np.stack([za, zb, zc, *(np.broadcast_to(v[..., None], shape) for v in rows_z)], axis=1)
    v = np.stack([a, b, c, *(np.broadcast_to(v[..., None], shape) for v in rows_v)], axis=1)
    return z, v


def _segments(field: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per row of ``field`` (channels, R, C), winsorised as :func:`staircase_z` says: the means of the prefix
    [:c] and of the suffix [c:] for c = MIN_SEGMENT..C-MIN_SEGMENT, the row's robust sigma, and those c."""
    cols = field.shape[2]
    k10, k90 = cols // 10, cols - 1 - cols // 10
    part = np.partition(field, (k10, k90), axis=2)
    lo, hi = part[:, :, k10:k10 + 1], part[:, :, k90:k90 + 1]
    half = (cols - 1) // 2
    sig = _MAD * np.partition(np.abs(np.diff(field, axis=2)), half, axis=2)[:, :, half] + 0.25
    clipped = np.clip(field, lo - 4 * sig[..., None], hi + 4 * sig[..., None])
    cum = np.cumsum(clipped, axis=2)
    cs = np.arange(MIN_SEGMENT, cols - MIN_SEGMENT + 1)
    pre = cum[:, :, cs - 1] / cs
    suf = (cum[:, :, -1:] - cum[:, :, cs - 1]) / (cols - cs)
    return pre, suf, sig, cs


def last_row_scores(frame: np.ndarray, others: list[np.ndarray]) -> tuple[np.ndarray, int]:
    """Per channel, the best candidate in the last MCU row: the weakest of A and C of :func:`staircase_z` (no
    row below to test) against every one of ``others``, as :func:`staircase_scores` combines them; and the
    column of the best candidate of the channel scoring highest over LAST_ROW."""
    n_ch, _, cols = frame.shape
    fields = frame[None, :, -2:] - np.stack([o[:, -2:] for o in others])  # (others, channels, 2, C)
    pre, suf, sig, cs = _segments(fields.reshape(-1, 2, cols))
    a, c = suf[:, 1] - suf[:, 0], suf[:, 1] - pre[:, 1]
    za = a / np.sqrt((sig[:, :1] ** 2 + sig[:, 1:] ** 2) / (cols - cs))
    zc = c / np.sqrt(sig[:, 1:] ** 2 * (1 / cs + 1 / (cols - cs)))
    shape = (len(others), n_ch, cs.size)
    z = np.concatenate([za.reshape(shape), zc.reshape(shape)]).transpose(1, 0, 2)  # (channels, tests, C')
    v = np.concatenate([a.reshape(shape), c.reshape(shape)]).transpose(1, 0, 2)
    weakest = _weakest(z, v)
    scores = weakest.max(axis=1)
    ch = int(np.argmax(scores / LAST_ROW[:n_ch]))
    return scores, int(np.argmax(weakest[ch])) + MIN_SEGMENT


_MAD = 1.4826 / np.sqrt(2)
"""Robust sigma of a value from the median absolute difference of neighbours."""


@functools.lru_cache(maxsize=16)
def _row_weights(rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For r = 1..R-2: the rows above r, below r, the index before the lower half below r, its rows, and the
    z factors of G and T."""
    r = np.arange(1, rows - 1)
    low = np.maximum(r + 1, (r + 1 + rows) // 2)  # first row of the lower half below r
    return (r.astype(np.float32), (rows - 1 - r).astype(np.float32), low - 1, (rows - low).astype(np.float32),
            np.stack([np.sqrt(1 / r + 1 / (rows - 1 - r)), np.sqrt(1 / r + 1 / (rows - low))]).astype(np.float32))


def _rows_tests(field: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """For r = 1..R-2, on the row means of ``field`` (..., R, C): G = mean of the rows below r minus the rows above
    r, and T = the same with the lower half of the rows below r only; ([z_G, z_T], [G, T]), each (..., R-2). The
    scale is a robust one of the differences of neighbouring row means."""
    rm = field.mean(axis=-1)
    rows = rm.shape[-1]
    half = (rows - 1) // 2
    scale = _MAD * np.partition(np.abs(np.diff(rm, axis=-1)), half, axis=-1)[..., half:half + 1] + 0.25
    cum = np.cumsum(rm, axis=-1)
    n_above, n_below, low_end, n_low, k = _row_weights(rows)
    above = cum[..., :-2] / n_above
    total = cum[..., -1:]
    g = (total - cum[..., 1:-1]) / n_below - above
    t = (total - cum[..., low_end]) / n_low - above
    return [g / (scale * k[0]), t / (scale * k[1])], [g, t]


def _weakest(z: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The weakest test of each candidate (axis 1 holds the tests), 0 where signs or offset estimates disagree."""
    weakest = np.maximum(z.min(axis=1), (-z).min(axis=1))
    v = np.abs(v)
    return np.where(v.max(axis=1) <= RATIO * v.min(axis=1), weakest, 0.0)


def staircase_scores(frame: np.ndarray, others: list[np.ndarray], *,
                     full: bool = False) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
    """Per channel, the best candidate's weakest test of ``frame`` against every one of ``others`` (tests of
    opposite signs, or estimates of the offset more than RATIO apart, score 0); the (row, col) MCU of the best
    candidate of the channel scoring highest over its threshold; and per channel the bound below of the last
    row above the bottom one (the gate of :func:`last_row_scores`).

    The row tests G and T alone bound every candidate of a row from above, so the full tests run only where that
    bound is over the threshold (or with ``full``); otherwise the scores returned are those bounds.
    """
    fields = frame[None] - np.stack(others)  # (others, channels, R, C)
    rz, rv = _rows_tests(fields)
    n_ch = frame.shape[0]
    z = np.concatenate(rz, axis=0).transpose(1, 0, 2)  # (channels, tests, R-2)
    v = np.concatenate(rv, axis=0).transpose(1, 0, 2)
    bound = _weakest(z, v)  # (channels, R-2)
    scores = bound.max(axis=1)
    limits = THRESHOLDS[:n_ch]
    if not full and not (scores > limits).any():
        return scores, (int(np.argmax(bound.max(axis=0))) + 1, MIN_SEGMENT), bound[:, -1]
    tests = [staircase_z(f) for f in fields]
    weakest = _weakest(np.concatenate([t[0] for t in tests], axis=1), np.concatenate([t[1] for t in tests], axis=1))
    flat = weakest.reshape(n_ch, -1)
    scores = flat.max(axis=1)
    ch = int(np.argmax(scores / limits))
    r, c = np.unravel_index(int(np.argmax(flat[ch])), weakest.shape[1:])
    return scores, (int(r) + 1, int(c) + MIN_SEGMENT), bound[:, -1]


@dataclass
class _Entry:
    planes: np.ndarray | None
    item: Any


class OffsetCheck:
    """Decides frame by frame, in log order, whether a frame carries a DC offset its neighbours lack.

    :meth:`push` takes each frame that decoded (its :func:`dc_planes`, or None, and an opaque ``item``) and returns
    the ``(item, reason or None)`` pairs now decided, in order; :meth:`finish` returns the rest. A frame is judged
    against the frames immediately before and after it; the first and last against the two on their one side.
    """

    def __init__(self) -> None:
        self.window: deque[_Entry] = deque()
        self.index = 0  # index (among pushed frames) of window[0]
        self.prev: deque[np.ndarray | None] = deque(maxlen=2)  # planes of the frames before window[0]

    def push(self, planes: np.ndarray | None, item: Any) -> list[tuple[Any, str | None]]:
        self.window.append(_Entry(planes, item))
        out = []
        while len(self.window) >= 3 or (len(self.window) == 2 and self.index > 0):
            out.append(self._decide())
        return out

    def finish(self) -> list[tuple[Any, str | None]]:
        out = []
        while self.window:
            out.append(self._decide())
        return out

    def _decide(self) -> tuple[Any, str | None]:
        entry = self.window.popleft()
        after = [e.planes for e in list(self.window)[:2]]
        before = list(self.prev)[::-1]  # nearest first
        reason = _judge(entry.planes, before, after)
        self.prev.append(entry.planes)
        self.index += 1
        return entry.item, reason


def _compatible(p: np.ndarray | None, q: np.ndarray | None) -> bool:
    return p is not None and q is not None and p.shape == q.shape


def _judge(planes: np.ndarray | None, before: list[np.ndarray | None],
           after: list[np.ndarray | None]) -> str | None:
    if planes is None:
        return None
    prev = before[0] if before and _compatible(planes, before[0]) else None
    nxt = after[0] if after and _compatible(planes, after[0]) else None
    others: list[np.ndarray]
    if prev is not None and nxt is not None:
        others, limits, how = [prev, nxt], THRESHOLDS, "the frames before and after it"
    else:
        side = "before" if prev is not None else "after"
        others = [p for p in (before if prev is not None else after)[:2] if p is not None and _compatible(planes, p)]
        if len(others) < 2:
            return None
        limits, how = ONE_SIDED, f"the two frames {side} it"
    scores, (r, c), gate = staircase_scores(planes, others)
    over = scores > limits[:scores.size]
    if not over.any() and limits is THRESHOLDS and (gate > LAST_GATE).any():
        scores, c = last_row_scores(planes, others)
        r, limits = planes.shape[1] - 1, LAST_ROW
        over = scores > limits[:scores.size]
    if not over.any():
        return None
    names = ("Y", "Cb", "Cr")[:scores.size]
    worst = ", ".join(f"{names[i]} score {scores[i]:.0f}" for i in np.nonzero(over)[0])
    return (f"JPEG decodes without error, but from row {r}, column {c} of its {planes.shape[1]}x{planes.shape[2]} "
            f"grid of MCUs on it is offset from {how} "
            f"({worst}): damaged entropy-coded data")
