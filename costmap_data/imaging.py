"""Image decoding shared by the stages: encoded bytes -> BGR uint8 at a requested size."""

from __future__ import annotations

import cv2
import numpy as np

from costmap_data.errors import InputError

_REDUCED = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
            8: cv2.IMREAD_REDUCED_COLOR_8}


def decode_at_size(data: bytes | np.ndarray, size: tuple[int, int] | None = None,
                   source_size: tuple[int, int] | None = None) -> np.ndarray:
    """Decode JPEG/PNG bytes to BGR uint8 (H, W, 3), resized to ``size`` = (width, height) when given.

    When ``source_size`` is known and ``size`` is an exact 1/2, 1/4 or 1/8 of it, OpenCV's reduced decode does
    the downsampling inside the JPEG decoder (several times faster); otherwise the image is decoded and resized
    with INTER_AREA. Raises :class:`InputError` when the bytes do not decode.
    """
    buf = np.frombuffer(data, np.uint8) if isinstance(data, (bytes, bytearray, memoryview)) else data
    flag = cv2.IMREAD_COLOR
    if size is not None and source_size is not None:
        fx, fy = source_size[0] / size[0], source_size[1] / size[1]
        if fx == fy and int(fx) == fx and int(fx) in _REDUCED:
            flag = _REDUCED[int(fx)]
    img = cv2.imdecode(buf, flag)
    if img is None:
        raise InputError("image bytes do not decode (corrupt JPEG/PNG)")
    if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
        img = cv2.resize(img, tuple(size), interpolation=cv2.INTER_AREA)
    return img
