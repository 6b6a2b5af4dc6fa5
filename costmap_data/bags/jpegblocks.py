"""Garbage blocks at full resolution: the opt-in ``image_check: full`` test for JPEG damage that libjpeg decodes
without a complaint.

Random bytes in the entropy-coded data that the Huffman decoder gets through with the right block count decode
to 1-3 MCUs of garbage (large AC coefficients) and a DC offset over the rest of the raster
(:mod:`costmap_data.bags.jpegcheck` tests the offset against the neighbouring frames; the garbage is what this
module tests, on the frame alone). :func:`block_activity` is, per 8x8 block of the full-resolution luminance, the
mean absolute difference of horizontally neighbouring pixels plus that of vertically neighbouring pixels, both
inside the block (56 pairs each). A frame is corrupt when some block is over :data:`THRESHOLD` *and* over
:data:`RATIO` times the :data:`RANK`-th most active block of the frame (:func:`garbage_block`): garbage fills
1-3 MCUs (at most 12 luminance blocks of 4:2:0), while the texture of a real image that reaches such values is
spread over many blocks (a photograph, line drawings and text).

Evidence (BENCHMARKS.md, reliability): clean synth frames (all 20,880 frames of 32 logs: 96x64 to 1280x1024,
both worlds, 8 and 40 Hz) reach at most 80.0; JPEG files found on the machine and Pillow encodes of a photograph
reach 187 (class diagrams) and 139 (the photograph), but those blocks are at most 1.51x the frame's 24th most
active block, while every clean-decoding damaged synth frame measured with a block over 120 was over 2x too
(median 6.6-7.7). On the 10-seed fault corpus ``full`` keeps 1 / 0 / 0 corrupt frames (ROS1 / sqlite3 / MCAP, 237
damaged logs each) at 320x256 and 2 / 0 / 0 at 96x64, where ``decode`` keeps 5 / 5 / 0 and 10 / 0 / 0. The
full-resolution decode costs about 1.4 ms more per 640x512 frame, which is why it is not the default. Not caught:
garbage that stays within the frame's texture (small coefficients, or damage in a busy part of the image); a real
image with one small isolated patch of very fine texture (a distant checkerboard) could be taken for garbage.

Output depends on the frame's bytes only (no state), so it does not depend on threads or workers.
"""

from __future__ import annotations

import numpy as np

THRESHOLD = 120.0
"""Block activity above which a block may be garbage: 1.5x the highest block of every clean synth frame (80.0)."""
RATIO = 2.0
"""... and above this many times the frame's RANK-th most active block: real JPEGs with blocks over THRESHOLD
reach 1.51 (a photograph at quality 50-100), 1.11 (class diagrams), 1.09 (a line drawing)."""
RANK = 24
"""Twice the luminance blocks that 3 garbage MCUs of 4:2:0 hold."""
BLOCK = 8


def block_activity(y: np.ndarray) -> np.ndarray:
    """Per 8x8 block (float32, shape (rows // 8, cols // 8)) of a uint8 luminance image: the mean absolute
    difference of horizontal neighbours plus that of vertical neighbours, pairs inside the block only.

    Partial blocks at the right and bottom edge are left out. Computed in integers with one rounding (the block
    mean of 64 values, so values are exact to +-0.57); about 0.3 ms for 640x512.
    """
    import cv2

    rows, cols = y.shape[0] // BLOCK, y.shape[1] // BLOCK
    if rows == 0 or cols == 0:
        return np.zeros((rows, cols), np.float32)
    y = np.ascontiguousarray(y[:rows * BLOCK, :cols * BLOCK])
    dx = np.zeros_like(y)
    cv2.absdiff(y[:, 1:], y[:, :-1], dst=dx[:, :-1])
    dx[:, BLOCK - 1::BLOCK] = 0  # pairs across a block boundary
    dy = np.zeros_like(y)
    cv2.absdiff(y[1:], y[:-1], dst=dy[:-1])
    dy[BLOCK - 1::BLOCK] = 0
    total = cv2.add(dx, dy, dtype=cv2.CV_16U)
    mean = cv2.resize(total, (cols, rows), interpolation=cv2.INTER_AREA)  # block means of 64, rounded
    pairs = BLOCK * (BLOCK - 1)
    return mean.astype(np.float32) * np.float32(BLOCK * BLOCK / pairs)


def garbage_block(y: np.ndarray) -> tuple[int, int, float, float] | None:
    """(block row, block column, activity, the RANK-th highest activity) of the first block in raster order over
    THRESHOLD and over RATIO times the RANK-th most active block, or None."""
    act = block_activity(y)
    flat = act.ravel()
    if flat.size == 0 or flat.max() <= THRESHOLD:
        return None
    k = flat.size - min(RANK, flat.size)
    ref = float(np.partition(flat, k)[k])
    over = np.flatnonzero((flat > THRESHOLD) & (flat > RATIO * ref))
    if over.size == 0:
        return None
    r, c = divmod(int(over[0]), act.shape[1])
    return r, c, float(act[r, c]), ref


def describe(hit: tuple[int, int, float, float]) -> str:
    """The warning's reason for a :func:`garbage_block` hit."""
    r, c, value, ref = hit
    return (f"8x8 block (row {r}, column {c}) at full resolution holds garbage: neighbour-pixel activity {value:.0f} "
            f"over {THRESHOLD:.0f} and {value / max(ref, 1e-6):.1f}x the frame's {RANK}th most active block "
            f"(over {RATIO:.0f}x)")
