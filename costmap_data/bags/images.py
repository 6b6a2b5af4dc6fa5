"""Camera frames: keep CompressedImage bytes exactly, convert raw Image to a lossless PNG.

- :func:`inspect_compressed` reads the format and size from the bytes themselves (JPEG SOF marker, PNG IHDR
  chunk) without decoding, checks the structure (start/end markers, a scan after the frame header) and, with
  ``decode=True``, decodes once (:func:`check_decodes`): JPEG strictly with libjpeg-turbo (simplejpeg) at 1/8
  scale, so any libjpeg warning ("Corrupt JPEG data: …", which OpenCV prints and then returns an image anyway)
  rejects the frame; the entropy-coded data is still read in full. Tables no encoder writes are rejected too, and
  the decode's per-MCU DC planes are kept for the neighbour test of :mod:`costmap_data.bags.jpegcheck` (damage
  that libjpeg decodes without a warning). PNG with OpenCV (libpng's CRC checks).
- :func:`raw_to_png` converts a ``sensor_msgs/Image`` buffer (row stride ``step``, either byte order) to PNG:
  rgb8/bgr8/rgba8/bgra8/mono8/mono16 (and their ``8UC*``/``16UC1`` aliases) and the four ``bayer_*8`` mosaics
  (debayered to BGR). PNG is lossless; mono16 stays 16-bit.

Both raise :class:`FrameError` with a short reason code (``FrameError.reason``) used in the extract report.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from costmap_data.imaging import ImageHeaderError, image_format, jpeg_size, png_size

BAYER_TO_CV2: dict[str, int] = {
    "bayer_rggb8": cv2.COLOR_BayerBG2BGR,
    "bayer_bggr8": cv2.COLOR_BayerRG2BGR,
    "bayer_gbrg8": cv2.COLOR_BayerGR2BGR,
    "bayer_grbg8": cv2.COLOR_BayerGB2BGR,
}
"""ROS Bayer encodings (named by the top-left 2×2 block, row by row) -> OpenCV codes. OpenCV's classic names
describe the 2nd and 3rd pixel of the *second* row, so ROS ``rggb`` is OpenCV ``BayerBG`` (checked in the tests
against mosaics of known colours)."""

_ALIASES = {"8UC1": "mono8", "8UC3": "bgr8", "8UC4": "bgra8", "16UC1": "mono16"}
_LAYOUT: dict[str, tuple[int, str]] = {  # encoding -> (channels, dtype)
    "mono8": (1, "u1"), "mono16": (1, "u2"), "bgr8": (3, "u1"), "rgb8": (3, "u1"),
    "bgra8": (4, "u1"), "rgba8": (4, "u1"), **{k: (1, "u1") for k in BAYER_TO_CV2},
}
SUPPORTED_ENCODINGS = tuple(sorted([*_LAYOUT, *_ALIASES]))


class FrameError(ValueError):
    """One frame cannot be kept; ``reason`` is a short code (``corrupt_image``, ``unsupported_encoding`` …).

    ``warn``: the frame decoded but a test found it corrupt, so the frame sink warns about it by index and stamp
    (as for the neighbour test) instead of only counting it.
    """

    def __init__(self, reason: str, detail: str, *, warn: bool = False) -> None:
        self.reason = reason
        self.detail = detail
        self.warn = warn
        super().__init__(f"{reason}: {detail}")


@dataclass(frozen=True)
class FrameInfo:
    """What the image bytes say about themselves."""

    image_format: str  # "jpeg" | "png"
    width: int
    height: int
    dc: np.ndarray | None = field(default=None, compare=False, repr=False)
    """JPEG: per-MCU DC planes for the neighbour test (:mod:`costmap_data.bags.jpegcheck`); None otherwise."""


def inspect_compressed(data: bytes | memoryview, *, decode: bool = True, full: bool = False) -> FrameInfo:
    """Format and size of CompressedImage bytes (JPEG or PNG, recognised by their magic, not the format field).

    With ``decode`` the bytes are also decoded once, strictly (:func:`check_decodes`); with ``full`` too (the
    ``full`` image check), a JPEG is also decoded at full resolution for the garbage-block test.
    """
    fmt = image_format(data)
    if fmt is None:
        raise FrameError("unsupported_format", "bytes are neither JPEG nor PNG (e.g. compressedDepth or raw)")
    try:
        width, height = jpeg_size(data) if fmt == "jpeg" else png_size(data)
    except ImageHeaderError as err:
        raise FrameError("corrupt_image", str(err)) from err
    info = FrameInfo(fmt, width, height)
    if decode:
        return FrameInfo(fmt, width, height, check_decodes(data, info, full=full))
    return info


def check_decodes(data: bytes | memoryview, info: FrameInfo, *, full: bool = False) -> np.ndarray | None:
    """Decode ``data`` once and raise ``FrameError("corrupt_image")`` on any decoder error *or warning*.

    JPEG: the Huffman and quantisation tables must be ones an encoder writes
    (:func:`~costmap_data.bags.jpegheader.jpeg_layout`), the entropy-coded data must not hold a run of zero bytes
    that those tables decode to blocks no encoder writes (:func:`~costmap_data.bags.jpegheader.find_zero_run`);
    then libjpeg-turbo via simplejpeg with ``strict=True`` (a recoverable error such as "Corrupt JPEG data:
    premature end of data segment" raises instead of yielding a half-grey image), at 1/8 scale (Huffman decoding
    of every MCU, no full IDCT: cheaper than OpenCV's reduced decode), in colour for a 3-component JPEG. Returns
    the per-MCU DC planes of that decode for the neighbour test (:func:`~costmap_data.bags.jpegcheck.dc_planes`).
    With ``full``, a JPEG is decoded a second time, strictly, at full resolution in grey (libjpeg then skips the
    chroma IDCT; cheaper than one full-resolution colour decode from which the DC planes would be computed), and
    a block of garbage (:func:`~costmap_data.bags.jpegblocks.garbage_block`) rejects the frame.
    PNG: OpenCV (libpng rejects a bad CRC); returns None. The
    decoded size must match the header's.
    """
    planes = None
    if info.image_format == "jpeg":
        import simplejpeg

        from costmap_data.bags.jpegcheck import dc_planes
        from costmap_data.bags.jpegheader import TableError, find_zero_run, jpeg_layout

        try:
            layout = jpeg_layout(data)
        except TableError as err:
            raise FrameError("corrupt_image", str(err)) from err
        at = find_zero_run(data, layout)
        if at >= 0:
            raise FrameError("corrupt_image", f"JPEG data holds {layout.zero_run} or more zero bytes in a row at byte "
                             f"{at}, which its Huffman tables decode to blocks no encoder writes: zeroed data")
        try:
            img = simplejpeg.decode_jpeg(data, "RGB" if layout.components == 3 else "GRAY", min_height=1,
                                         min_width=1, min_factor=8, strict=True)
        except ValueError as err:
            raise FrameError("corrupt_image", f"JPEG does not decode cleanly ({str(err).strip()})") from err
        scale = 8
        planes = dc_planes(img, layout)
        if full:
            _check_blocks(data, info)
    else:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise FrameError("corrupt_image", f"{info.image_format.upper()} does not decode")
        scale = 1
    expect = (-(-info.height // scale), -(-info.width // scale))
    if img.shape[:2] != expect:
        got, want = f"{img.shape[1]}x{img.shape[0]}", f"{expect[1]}x{expect[0]}"
        raise FrameError("corrupt_image", f"decoded size {got} does not match the header ({want} at 1/{scale})")
    return planes


def _check_blocks(data: bytes | memoryview, info: FrameInfo) -> None:
    """The ``full`` image check: a strict full-resolution grey decode and the garbage-block test."""
    import simplejpeg

    from costmap_data.bags.jpegblocks import describe, garbage_block

    try:
        y = simplejpeg.decode_jpeg(data, "GRAY", strict=True)
    except ValueError as err:  # pragma: no cover - the 1/8-scale decode reads the same entropy-coded data
        raise FrameError("corrupt_image", f"JPEG does not decode cleanly ({str(err).strip()})") from err
    if y.shape[:2] != (info.height, info.width):
        raise FrameError("corrupt_image", f"decoded size {y.shape[1]}x{y.shape[0]} does not match the header "
                         f"({info.width}x{info.height})")
    hit = garbage_block(y[..., 0])
    if hit is not None:
        raise FrameError("corrupt_image", describe(hit), warn=True)


def raw_to_array(
    encoding: str, width: int, height: int, step: int, is_bigendian: bool, data: bytes | memoryview
) -> np.ndarray:
    """A raw ``sensor_msgs/Image`` as the array OpenCV writes: BGR / BGRA ``uint8``, mono ``uint8``/``uint16``.

    Bayer mosaics are debayered to BGR (H, W, 3); rgb/rgba are reordered to BGR/BGRA.
    """
    enc = _ALIASES.get(encoding, encoding.lower() if encoding.lower() in _LAYOUT else encoding)
    if enc not in _LAYOUT:
        raise FrameError("unsupported_encoding", f"encoding {encoding!r} (supported: {', '.join(SUPPORTED_ENCODINGS)})")
    channels, dtype = _LAYOUT[enc]
    itemsize = 2 if dtype == "u2" else 1
    row = width * channels * itemsize
    if width <= 0 or height <= 0 or step < row or len(data) < step * (height - 1) + row:
        raise FrameError(
            "corrupt_image", f"{width}x{height} {encoding} with step {step} does not fit in {len(data)} bytes"
        )
    buf = np.frombuffer(data, np.uint8)
    rows = np.lib.stride_tricks.as_strided(buf, shape=(height, row), strides=(step, 1))
    if dtype == "u2":
        arr = np.ascontiguousarray(rows).view(">u2" if is_bigendian else "<u2").astype(np.uint16)
    else:
        arr = np.ascontiguousarray(rows)
    arr = arr.reshape(height, width, channels) if channels > 1 else arr.reshape(height, width)
    if enc in BAYER_TO_CV2:
        return cv2.cvtColor(arr, BAYER_TO_CV2[enc])
    if enc == "rgb8":
        return cv2.cvtColor(arr, cv2.COLOR_RGB2BGR)
    if enc == "rgba8":
        return cv2.cvtColor(arr, cv2.COLOR_RGBA2BGRA)
    return arr


def encode_png(arr: np.ndarray, level: int = 1) -> bytes:
    """Lossless PNG of an OpenCV-ordered array (level 1: fast, still lossless)."""
    ok, buf = cv2.imencode(".png", arr, [cv2.IMWRITE_PNG_COMPRESSION, level])
    if not ok:  # pragma: no cover - OpenCV fails only on unsupported arrays
        raise FrameError("encode_failed", f"OpenCV could not encode a {arr.shape} {arr.dtype} array as PNG")
    return buf.tobytes()


def raw_to_png(
    encoding: str, width: int, height: int, step: int, is_bigendian: bool, data: bytes | memoryview
) -> tuple[bytes, FrameInfo]:
    """PNG bytes and info for a raw ``sensor_msgs/Image`` (see :func:`raw_to_array`)."""
    arr = raw_to_array(encoding, width, height, step, is_bigendian, data)
    return encode_png(arr), FrameInfo("png", width, height)
