"""The header of a JPEG, checked for what a decoder takes without validating it, and its zeroed scan data.

- :func:`jpeg_layout` checks the Huffman and quantisation tables up to the first scan: Huffman tables with repeated
  or impossible symbols (libjpeg accepts any AC symbol) and zero quantisation steps. No encoder writes those, so the
  check is sound; and it returns the MCU layout of the scan (:class:`Layout`, for the neighbour test of
  :mod:`costmap_data.bags.jpegcheck`), with the shortest run of zero bytes in the scan that proves damage.
- :func:`zero_run_bytes` derives that run from the file's own tables: zero bits decode to each table's all-zero
  code, so where a luminance AC table maps it to a coefficient, not to end-of-block, a long enough run of zero
  bytes holds a whole block no encoder writes (63 coefficients of -1 with libjpeg's standard tables: 54 bytes).
  :func:`find_zero_run` looks for it in the entropy-coded data (damage that zeroes bytes, as a storage layer
  may, and that libjpeg decodes without a warning).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

_SOF_BASELINE = frozenset({0xC0, 0xC1})
_SOF_OTHER = frozenset({0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_DC_SYMBOLS = (frozenset(range(12)), frozenset(range(16)))
"""DC symbols (difference magnitude categories) a table may hold: 8-bit, 12-bit precision."""
_AC_SYMBOLS = tuple(frozenset({0x00, 0xF0} | {run << 4 | size for run in range(16) for size in range(1, top)})
                    for top in (11, 15))
"""AC symbols (run << 4 | size): end of block, sixteen zeros, sizes 1-10 (8-bit) or 1-14 (12-bit)."""
_AC_PROGRESSIVE = tuple(a | {run << 4 for run in range(15)} for a in _AC_SYMBOLS)
"""Progressive scans add end-of-band runs (size 0, any run)."""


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
    end = len(raw) if end < 0 else end
    step = layout.zero_run // 3  # such a run holds three consecutive samples taken this far apart
    if raw[layout.scan_start:end:step].find(b"\0\0\0") < 0:
        return -1
    return raw.find(_zeros(layout.zero_run), layout.scan_start, end)


@functools.lru_cache(maxsize=8)
def _zeros(n: int) -> bytes:
    return bytes(n)
