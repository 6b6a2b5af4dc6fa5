"""Image bytes shared by the stages: the size from the header, and decoding at a requested size."""

from __future__ import annotations

import struct

import numpy as np


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF or a PNG's IHDR header without decoding; None when not found."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return int(w), int(h)
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return int(w), int(h)
        i += 2 + length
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
