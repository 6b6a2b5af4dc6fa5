"""JPEG damage that libjpeg decodes without a complaint: impossible header tables, and a DC offset over a raster
suffix of the image that its neighbouring frames do not have.

Random bytes in a JPEG's entropy-coded data usually make libjpeg warn (``check_decodes`` drops those frames). About
one damaged frame in eight (64 random bytes; measured on synth frames) decodes cleanly: the Huffman decoder
resynchronises with the right block count, so only the DC predictors are off and every MCU after the damaged ones,
in raster order, is shifted by a constant per colour component. This module catches what can be caught cheaply:

- :func:`jpeg_layout` checks the tables a decoder uses without validating them: Huffman tables with repeated or
  impossible symbols (libjpeg accepts any AC symbol) and zero quantisation steps. No encoder writes those, so the
  check is sound; and it returns the MCU layout of the scan, with the shortest run of zero bytes in the scan that
  proves damage (:func:`zero_run_bytes`; :func:`find_zero_run` looks for it).
- :func:`dc_planes` turns the 1/8-scale decode that the strict check makes anyway into per-MCU means of Y, Cb and
  Cr (the DC coefficients, unclipped where the image is not saturated).
- :class:`OffsetCheck` compares each frame with the frames before and after it on the same topic (the frames that
  decoded, in log order): a corrupt frame differs from *both* by the same constant over the same raster suffix,
  starting mid-row (the staircase of :func:`staircase_scores`). Camera motion between frames is the noise; the
  thresholds were set above every clean frame measured (BENCHMARKS.md, reliability). Not caught: offsets small
  against the motion between frames, damage in the first or last MCU row or within two MCUs of a row's end, frames
  whose neighbours are missing or differ in size, images under 3x4 MCUs; JPEGs with restart intervals or
  progressive scans are not tested (their DC predictors reset or are refined, so the offset looks different).

Output is a pure function of the sequence of frames, so it does not depend on threads, workers or chunking.
"""

from __future__ import annotations

import functools
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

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
LAST_GATE = 2.0
"""Those tests run only where the row tests of the row above the last (which see part of such an offset) score
over this in some channel: 8-13 % of clean frames, so the cost stays small."""
MIN_SEGMENT = 2
"""MCUs on each side of a candidate split within a row."""
RATIO = 3.0
"""The estimates of one offset (five tests against each neighbour) may differ by this factor at most."""
MAX_COLUMNS = 40
"""Wider grids of MCUs are binned (:func:`dc_planes`)."""
_SOF_BASELINE = frozenset({0xC0, 0xC1})
_SOF_OTHER = frozenset({0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_DC_SYMBOLS = (frozenset(range(12)), frozenset(range(16)))
"""DC symbols (difference magnitude categories) a table may hold: 8-bit, 12-bit precision."""
_AC_SYMBOLS = tuple(frozenset({0x00, 0xF0} | {run << 4 | size for run in range(16) for size in range(1, top)})
                    for top in (11, 15))
"""AC symbols (run << 4 | size): end of block, sixteen zeros, sizes 1-10 (8-bit) or 1-14 (12-bit)."""
_AC_PROGRESSIVE = tuple(a | {run << 4 for run in range(15)} for a in _AC_SYMBOLS)
"""Progressive scans add end-of-band runs (size 0, any run)."""
_YCC = np.array([[0.299, 0.587, 0.114], [-0.168736, -0.331264, 0.5], [0.5, -0.418688, -0.081312]], np.float32)


@dataclass(frozen=True)
class Layout:
    """What the offset test needs from a JPEG header: components and MCU size in 1/8-scale pixels."""

    components: int
    mcu_h: int
    mcu_w: int
    testable: bool  # sequential Huffman, one interleaved scan, no restart intervals
    scan_start: int = 0  # offset of the entropy-coded data (the header's length)
    zero_run: int = 0  # zero bytes in a row that no encoder writes under these tables (0: no such bound)


class TableError(ValueError):
    """A Huffman or quantisation table that no encoder writes (the message says which and why)."""


def _corrupt(detail: str) -> TableError:
    return TableError(f"JPEG header is damaged ({detail})")


def _check_dht(seg: bytes, progressive: bool, precision: int, zero_codes: dict[tuple[int, int], tuple[int, int]]
               ) -> None:
    """Refuse impossible tables; record each table's all-zero code as (class, id) -> (length in bits, symbol)."""
    pos = 0
    while pos < len(seg):
        if pos + 17 > len(seg):
            raise _corrupt("Huffman table runs past its segment")
        tc, th = seg[pos] >> 4, seg[pos] & 15
        counts = seg[pos + 1:pos + 17]
        n = sum(counts)
        symbols = seg[pos + 17:pos + 17 + n]
        if tc > 1 or th > 3 or len(symbols) != n:
            raise _corrupt(f"Huffman table class {tc} id {th} with {n} symbols")
        if len(set(symbols)) != n:
            raise _corrupt(f"Huffman table class {tc} id {th} lists a symbol twice")
        allowed = (_DC_SYMBOLS if tc == 0 else _AC_PROGRESSIVE if progressive else _AC_SYMBOLS)[precision > 8]
        if not allowed.issuperset(symbols):
            s = min(set(symbols) - allowed)
            raise _corrupt(f"Huffman table class {tc} id {th} holds the impossible symbol 0x{s:02x}")
        if n:  # canonical codes: the first symbol of the shortest length has the code 0...0
            zero_codes[(tc, th)] = (next(i for i, c in enumerate(counts) if c) + 1, symbols[0])
        pos += 17 + n


def _check_dqt(seg: bytes) -> None:
    pos = 0
    while pos < len(seg):
        wide = seg[pos] >> 4
        size = 128 if wide else 64
        values = seg[pos + 1:pos + 1 + size]
        if wide > 1 or len(values) != size:
            raise _corrupt("quantisation table runs past its segment")
        steps = np.frombuffer(values, ">u2" if wide else "u1")
        if not steps.all():
            raise _corrupt(f"quantisation table {seg[pos] & 15} has a zero step")
        pos += 1 + size


def jpeg_layout(data: bytes | memoryview) -> Layout:
    """Check the Huffman and quantisation tables up to the first scan; return the MCU layout.

    Raises :class:`TableError` for a table no encoder writes. The caller has checked the marker structure
    already (:func:`costmap_data.imaging.jpeg_size`). The frames of one camera share their header, so the answer
    is cached by the header's bytes.
    """
    mv = memoryview(data)
    pos, n = 2, len(mv)
    while pos + 4 <= n and mv[pos] == 0xFF:
        marker = mv[pos + 1]
        if marker == 0xFF or 0xD0 <= marker <= 0xD8 or marker == 0x01:
            pos += 1 if marker == 0xFF else 2
            continue
        pos += 2 + ((mv[pos + 2] << 8) | mv[pos + 3])
        if marker == 0xDA:
            break
    return _header_layout(bytes(mv[:pos]))


@functools.lru_cache(maxsize=64)
def _header_layout(header: bytes) -> Layout:
    pos, n = 2, len(header)
    dht: list[bytes] = []
    sof: bytes | None = None
    sos = b""
    progressive = restart = False
    while pos + 4 <= n and header[pos] == 0xFF:
        marker = header[pos + 1]
        if marker == 0xFF or 0xD0 <= marker <= 0xD8 or marker == 0x01:
            pos += 1 if marker == 0xFF else 2
            continue
        length = (header[pos + 2] << 8) | header[pos + 3]
        seg = header[pos + 4:pos + 2 + length]
        if marker == 0xC4:
            dht.append(seg)
        elif marker == 0xDB:
            _check_dqt(seg)
        elif marker == 0xDD:
            restart = len(seg) >= 2 and (seg[0] << 8 | seg[1]) > 0
        elif marker == 0xDA:
            sos = seg
        elif marker in _SOF_BASELINE or marker in _SOF_OTHER:
            sof, progressive = seg, marker not in _SOF_BASELINE
        pos += 2 + length
    precision = sof[0] if sof else 8
    zero_codes: dict[tuple[int, int], tuple[int, int]] = {}
    for seg in dht:
        _check_dht(seg, progressive, precision, zero_codes)
    if sof is None or len(sof) < 6 + 3 * sof[5]:
        return Layout(0, 1, 1, False, n)
    comps = sof[5]
    factors = [(sof[7 + 3 * i] >> 4, sof[7 + 3 * i] & 15) for i in range(comps)]
    h = max(f[0] for f in factors) if comps > 1 else 1
    v = max(f[1] for f in factors) if comps > 1 else 1
    testable = not progressive and not restart and comps in (1, 3) and 0 < h <= 4 and 0 < v <= 4
    zero_run = 0
    if sof is not None and not progressive and sos and len(sos) >= 1 + 2 * sos[0] and sos[0] == comps:
        ids = [sof[6 + 3 * i] for i in range(comps)]
        blocks = []  # (DC table, AC table) of every block of an MCU, in decoding order
        for i in range(comps):
            cid, tables = sos[1 + 2 * i], sos[2 + 2 * i]
            if cid not in ids:
                break
            hv = factors[ids.index(cid)]
            blocks += [(zero_codes.get((0, tables >> 4)), zero_codes.get((1, tables & 15)))] * (
                hv[0] * hv[1] if comps > 1 else 1)
        else:
            zero_run = zero_run_bytes(blocks)
    return Layout(comps, v, h, testable, n, zero_run)


_MAX_SYMBOL_BITS = 16 + 15
"""The longest Huffman code (16 bits) and the most value bits a symbol carries (15, 12-bit DC)."""


def zero_run_bytes(blocks: list[tuple[tuple[int, int] | None, tuple[int, int] | None]]) -> int:
    """The number of zero bytes in a row (0: none) that decode, wherever they start, to at least one whole block
    from zero bits only, where the AC table's all-zero code is not end-of-block; ``blocks`` holds the all-zero
    (code length, symbol) of the DC and AC table of every block of an MCU, in decoding order.

    From zeros, such a block is a DC difference of the all-zero category and then that AC symbol over and over,
    with zero value bits, up to the block's end: for the standard luminance table (symbol 0x01) 63 coefficients
    of -1, for a zero-run symbol (0xF0) sixteen zeros four times past the end of the block. No encoder writes
    either: a run this long is damage (zeroed bytes). Where every AC table maps the all-zero code to
    end-of-block (optimised tables may), zero bits are flat blocks, which an encoder does write: no bound (0).
    """
    full, rest, flat = [], [], []
    for dc, ac in blocks:
        if dc is None or ac is None:
            return 0
        length, symbol = ac
        if symbol == 0x00:  # end of block: a flat block, which encoders write
            ac_bits = length
        elif symbol == 0xF0:
            ac_bits = 4 * length
        else:
            ac_bits = -(-63 // ((symbol >> 4) + 1)) * (length + (symbol & 15))
        full.append(dc[0] + dc[1] + ac_bits)
        rest.append(ac_bits)
        flat.append(symbol == 0x00)
    if all(flat):
        return 0
    n, worst = len(blocks), 0
    for i in range(n):  # the run starts inside block i; the next impossible block must fit in it whole
        bits, j = _MAX_SYMBOL_BITS + rest[i], (i + 1) % n
        while flat[j]:
            bits, j = bits + full[j], (j + 1) % n
        worst = max(worst, bits + full[j])
    return -(-worst // 8) + 1  # whole bytes, and one more for a stuffed 0x00 after 0xFF


def find_zero_run(data: bytes | memoryview, layout: Layout) -> int:
    """Offset of the first run of ``layout.zero_run`` zero bytes in the entropy-coded data (up to the last EOI
    marker: padding after it is not the scan's), or -1."""
    if not layout.zero_run:
        return -1
    raw = data if isinstance(data, bytes) else bytes(data)
    end = raw.rfind(b"\xff\xd9", layout.scan_start)
    return raw.find(_zeros(layout.zero_run), layout.scan_start, len(raw) if end < 0 else end)


@functools.lru_cache(maxsize=8)
def _zeros(n: int) -> bytes:
    return bytes(n)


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
