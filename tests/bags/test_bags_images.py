"""Image checks and raw Image conversions against OpenCV's own conversions."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from costmap_data.bags.images import FrameError, inspect_compressed, raw_to_array, raw_to_png


def _img(h: int = 37, w: int = 53) -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_jpeg_and_png_size_from_header_and_decode() -> None:
    ok, jpg = cv2.imencode(".jpg", _img())
    info = inspect_compressed(jpg.tobytes())
    assert (info.image_format, info.width, info.height) == ("jpeg", 53, 37)
    ok, png = cv2.imencode(".png", _img(20, 30))
    info = inspect_compressed(png.tobytes(), decode=False)
    assert (info.image_format, info.width, info.height) == ("png", 30, 20)


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "png_truncate", "depth"])
def test_corrupt_images_rejected_with_reason(damage: str) -> None:
    jpg = cv2.imencode(".jpg", _img())[1].tobytes()
    png = cv2.imencode(".png", _img())[1].tobytes()
    data = {"truncate": jpg[: len(jpg) // 2], "garbage": b"\xff\xd8" + bytes(range(256)) * 4, "empty": b"",
            "png_truncate": png[:-20], "depth": b"\x00" * 12 + png}[damage]
    with pytest.raises(FrameError) as err:
        inspect_compressed(data)
    assert err.value.reason == ("unsupported_format" if damage in ("empty", "depth") else "corrupt_image")


def test_damaged_tables_caught_only_by_decode() -> None:
    jpg = bytearray(cv2.imencode(".jpg", _img(64, 64))[1].tobytes())
    dht = jpg.index(b"\xff\xc4")
    jpg[dht + 5: dht + 21] = b"\xff" * 16  # marker structure intact, Huffman table invalid
    assert inspect_compressed(bytes(jpg), decode=False).width == 64
    with pytest.raises(FrameError, match="header is damaged .Huffman table class 0 id 0 with 4080 symbols"):
        inspect_compressed(bytes(jpg), decode=True)  # the table check (bags/jpegcheck.py) before libjpeg's


@pytest.mark.parametrize("encoding,code", [
    ("rgb8", cv2.COLOR_RGB2BGR), ("bgr8", None), ("rgba8", cv2.COLOR_RGBA2BGRA), ("bgra8", None),
    ("mono8", None), ("8UC3", None),
])
def test_raw_8bit_round_trip(encoding: str, code: int | None) -> None:
    ch = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8UC3": 3}[encoding]
    rng = np.random.default_rng(2)
    src = rng.integers(0, 256, (5, 7, ch) if ch > 1 else (5, 7), dtype=np.uint8)
    step = 7 * ch + 3  # padded rows
    buf = np.zeros((5, step), np.uint8)
    buf[:, : 7 * ch] = src.reshape(5, -1)
    png, info = raw_to_png(encoding, 7, 5, step, False, buf.tobytes())
    expect = cv2.cvtColor(src, code) if code is not None else src
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED), expect)
    assert (info.width, info.height, info.image_format) == (7, 5, "png")


@pytest.mark.parametrize("bigendian", [False, True])
def test_mono16_round_trip_16bit_png(bigendian: bool) -> None:
    src = (np.arange(30, dtype=np.uint16).reshape(5, 6) * 2111).astype(np.uint16)
    data = src.astype(">u2" if bigendian else "<u2").tobytes()
    png, _ = raw_to_png("mono16", 6, 5, 12, bigendian, data)
    back = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, src)


# ROS names a Bayer pattern by its top-left 2x2 block read row by row.
PATTERNS = {"rggb": ("R", "G", "G", "B"), "bggr": ("B", "G", "G", "R"), "gbrg": ("G", "B", "R", "G"),
            "grbg": ("G", "R", "B", "G")}


@pytest.mark.parametrize("pattern", sorted(PATTERNS))
def test_bayer_matches_ros_naming(pattern: str) -> None:
    bgr = np.zeros((16, 16, 3), np.uint8)
    yy, xx = np.mgrid[0:16, 0:16]
    bgr[..., 0] = 20 + 3 * xx
    bgr[..., 1] = 90 + 2 * yy
    bgr[..., 2] = 200 - 4 * xx
    mosaic = np.zeros((16, 16), np.uint8)
    chan = {"B": 0, "G": 1, "R": 2}
    for k, (dy, dx) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        mosaic[dy::2, dx::2] = bgr[dy::2, dx::2, chan[PATTERNS[pattern][k]]]
    out = raw_to_array(f"bayer_{pattern}8", 16, 16, 16, False, mosaic.tobytes())
    inner = (slice(2, -2), slice(2, -2))
    assert np.abs(out[inner].astype(int) - bgr[inner].astype(int)).max() <= 6  # smooth image: near exact
    # a uniform colour must come back exactly (any other OpenCV code swaps red and blue or mixes green in)
    flat = np.zeros((8, 8), np.uint8)
    colour = {"B": 10, "G": 100, "R": 200}
    for k, (dy, dx) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        flat[dy::2, dx::2] = colour[PATTERNS[pattern][k]]
    assert raw_to_array(f"bayer_{pattern}8", 8, 8, 8, False, flat.tobytes())[4, 4].tolist() == [10, 100, 200]


def test_unsupported_encoding_and_short_buffer() -> None:
    with pytest.raises(FrameError, match="unsupported_encoding"):
        raw_to_png("yuv422", 4, 4, 8, False, bytes(32))
    with pytest.raises(FrameError, match="corrupt_image"):
        raw_to_png("rgb8", 4, 4, 12, False, bytes(20))


@pytest.mark.parametrize("ros1", [True, False])
@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "left_camera"])
@pytest.mark.parametrize("fmt", ["jpeg", "rgb8; jpeg compressed bgr8"])
def test_compressed_fast_path_equals_deserialisation(ros1: bool, frame_id: str, fmt: str) -> None:
    from costmap_data.bags.frames import parse_compressed
    from costmap_data.bags.reader import make_typestore
    from tests.bags.bagfixtures import build, stamp

    store = make_typestore("ros1_noetic" if ros1 else "ros2_humble")
    data = cv2.imencode(".jpg", _img())[1].tobytes()[:-1] + b"\xd9"
    msg = build(store, "sensor_msgs/msg/CompressedImage", {
        **stamp(1_700_000_000_123_456_789), "header.frame_id": frame_id, "format": fmt,
        "data": np.frombuffer(data + b"x" * len(frame_id), np.uint8)})
    raw = (store.serialize_ros1 if ros1 else store.serialize_cdr)(msg, "sensor_msgs/msg/CompressedImage")
    view = parse_compressed(raw, ros1)
    assert view.header_ns == 1_700_000_000_123_456_789 and view.frame_id == frame_id
    assert view.data.tobytes() == msg.data.tobytes()
    with pytest.raises(ValueError):
        parse_compressed(raw[:-1] if ros1 else raw[:-5], ros1)


def test_jpeg_padding_after_eoi_tolerated_progressive_ok() -> None:
    jpg = cv2.imencode(".jpg", _img())[1].tobytes()
    assert inspect_compressed(jpg + b"\x00\x00\xff").width == 53
    prog = cv2.imencode(".jpg", _img(), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1].tobytes()
    assert (inspect_compressed(prog).width, inspect_compressed(prog).height) == (53, 37)


def _smooth_jpeg(h: int = 96, w: int = 128) -> bytes:
    rng = np.random.default_rng(3)
    small = cv2.GaussianBlur(rng.integers(0, 256, (h // 8, w // 8, 3), dtype=np.uint8), (3, 3), 0)
    return cv2.imencode(".jpg", cv2.resize(small, (w, h)), [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()


def test_corrupt_jpeg_warning_rejected_although_opencv_returns_an_image() -> None:
    """libjpeg's recoverable "Corrupt JPEG data" (OpenCV prints it and still returns an image) drops the frame."""
    jpg = _smooth_jpeg()
    sos = jpg.index(b"\xff\xda")
    bad = jpg[: sos + 40] + jpg[sos + 40 + 200:]  # 200 bytes of the scan gone, EOI intact
    assert cv2.imdecode(np.frombuffer(bad, np.uint8), cv2.IMREAD_REDUCED_GRAYSCALE_8) is not None
    assert inspect_compressed(bad, decode=False).width == 128
    with pytest.raises(FrameError, match="Corrupt JPEG data") as err:
        inspect_compressed(bad)
    assert err.value.reason == "corrupt_image"
    assert inspect_compressed(jpg).width == 128  # the intact image passes


def test_random_bytes_in_scan_mostly_caught() -> None:
    """64 B - 1 KiB of random bytes inside the scan: the strict decode rejects 95 of 100 (those it
    keeps decode without any libjpeg complaint: the Huffman code resynchronised)."""
    jpg = _smooth_jpeg(240, 320)
    sos = jpg.index(b"\xff\xda") + 20
    caught = 0
    for seed in range(100):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(64, 1024))
        off = int(rng.integers(sos, len(jpg) - n - 8))
        bad = jpg[:off] + rng.integers(0, 256, n, dtype=np.uint8).tobytes() + jpg[off + n:]
        try:
            inspect_compressed(bad)
        except FrameError:
            caught += 1
    assert caught >= 90
