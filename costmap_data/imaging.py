"""Image bytes shared by the stages: the one JPEG/PNG header parser (format and size without decoding; strict
for extract, lenient for decoding) and decoding at a requested size."""

from __future__ import annotations

import numpy as np

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SOI = b"\xff\xd8"
_SOF_MARKERS = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_STANDALONE = frozenset({0x01, *range(0xD0, 0xD8)})


class ImageHeaderError(ValueError):
    """JPEG/PNG bytes whose header (or, strictly, structure) is broken; the message says what is wrong."""


def jpeg_size(data: bytes | memoryview, *, strict: bool = True) -> tuple[int, int]:
    """(width, height) from a JPEG's SOF marker.

    ``strict`` also checks the marker structure up to a scan (SOS) after the frame header and an EOI at the end;
    without it the first frame header found is the answer. Raises :class:`ImageHeaderError`.
    """
    if bytes(data[:2]) != JPEG_SOI:
        raise ImageHeaderError("JPEG does not start with the SOI marker")
    mv = memoryview(data)
    n = len(mv)
    pos = 2
    size: tuple[int, int] | None = None
    while pos + 4 <= n:
        if mv[pos] != 0xFF:
            raise ImageHeaderError(f"JPEG marker expected at byte {pos}")
        marker = mv[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in _STANDALONE or marker == 0xD8:
            pos += 2
            continue
        length = (mv[pos + 2] << 8) | mv[pos + 3]
        if strict and (length < 2 or pos + 2 + length > n):
            raise ImageHeaderError(f"JPEG segment at byte {pos} runs past the end")
        if marker in _SOF_MARKERS:
            if length < 8 or pos + 9 > n:
                raise ImageHeaderError("JPEG frame header is too short")
            size = ((mv[pos + 7] << 8) | mv[pos + 8], (mv[pos + 5] << 8) | mv[pos + 6])
            if not strict:
                return size
        if marker == 0xDA:  # start of scan: entropy-coded data follows
            if size is None or size[0] == 0 or size[1] == 0:
                raise ImageHeaderError("JPEG has no frame size before its scan")
            # EOI near the end (a few padding bytes after it are tolerated). 0xFF 0xD9 cannot occur inside
            # entropy-coded data (a 0xFF there is always followed by 0x00 or a restart marker).
            if b"\xff\xd9" not in bytes(mv[max(pos, n - 64):]):
                raise ImageHeaderError("JPEG is truncated (no EOI marker at the end)")
            return size
        pos += 2 + length
    raise ImageHeaderError("JPEG ends before its image data")


def png_size(data: bytes | memoryview, *, strict: bool = True) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk; ``strict`` also checks a non-zero size and the final IEND chunk.

    Raises :class:`ImageHeaderError`.
    """
    head = bytes(data[:24])
    if len(head) < 24 or head[:8] != PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise ImageHeaderError("PNG signature or IHDR chunk missing")
    width = int.from_bytes(head[16:20], "big")
    height = int.from_bytes(head[20:24], "big")
    if strict and (width == 0 or height == 0):
        raise ImageHeaderError("PNG has a zero size")
    if strict and bytes(data[-12:])[4:8] != b"IEND":
        raise ImageHeaderError("PNG is truncated (no IEND chunk at the end)")
    return width, height


def image_format(data: bytes | memoryview) -> str | None:
    """``"jpeg"`` or ``"png"`` from the magic bytes; None for anything else."""
    head = bytes(data[:8])
    if head[:2] == JPEG_SOI:
        return "jpeg"
    return "png" if head == PNG_SIGNATURE else None


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF or a PNG's IHDR header without decoding; None when not found."""
    fmt = image_format(data)
    try:
        if fmt == "jpeg":
            return jpeg_size(data, strict=False)
        if fmt == "png":
            return png_size(data, strict=False)
    except ImageHeaderError:
        return None
    return None


def decode_image(data: bytes, size: tuple[int, int]) -> np.ndarray:
    """Decode JPEG/PNG bytes to uint8 BGR ``(h, w, 3)`` at ``size = (w, h)``.

    Uses ``IMREAD_REDUCED_COLOR_{2,4,8}`` when the source is exactly that multiple of ``size`` (checked on the
    decoded shape), else decodes in full and resizes with ``INTER_AREA``. Raises ``ValueError`` on bad bytes.
    """
    import cv2

    w, h = size
    flag = cv2.IMREAD_COLOR
    src = image_size(data)
    if src is not None:
        for factor, reduced in ((2, cv2.IMREAD_REDUCED_COLOR_2), (4, cv2.IMREAD_REDUCED_COLOR_4),
                                (8, cv2.IMREAD_REDUCED_COLOR_8)):
            if src == (w * factor, h * factor):
                flag = reduced
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if img is None:
        raise ValueError("image bytes could not be decoded")
    if img.shape[:2] != (h, w):
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    return img
