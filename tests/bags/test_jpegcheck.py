"""JPEG damage that libjpeg decodes without a warning: impossible tables, and the DC offset over a raster suffix
that the neighbour test (:class:`OffsetCheck`) catches, while clean frames (motion, exposure steps, a flash, a
passing shadow) are kept."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from costmap_data.bags.images import FrameError, check_decodes, inspect_compressed
from costmap_data.bags.jpegcheck import LAST_GATE, LAST_ROW, THRESHOLDS, OffsetCheck, last_row_scores, staircase_scores
from costmap_data.bags.jpegheader import find_zero_run, jpeg_layout, zero_run_bytes
from tests.reliability.damage import clean_decoding_damage

H, W = 128, 192


def _texture() -> np.ndarray:
    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.normal(0, 40, (H, W + 800)).astype(np.float32), (0, 0), 2.0)
    return np.clip(tex, -60, 60)


TEXTURE = _texture()


def scene(t: int, shift: int = 2, gain: float = 1.0, add: float = 0.0, shadow_from: int | None = None) -> bytes:
    """Frame ``t`` of a small driving-like scene (static sky and buildings, textured ground moving ``shift`` px
    per frame), as a quality-90 JPEG like the synth camera's."""
    y = np.arange(H, dtype=np.float32)[:, None]
    sky = np.broadcast_to(210 - 0.4 * y, (H, W)).copy()
    sky[20:48, 30:70] = 90
    sky[28:48, 120:150] = 140
    ground = 120 + TEXTURE[:, t * shift:t * shift + W] + 0.3 * (y - 48)
    lum = np.where(y < 48, sky, ground) * gain + add
    if shadow_from is not None:
        lum[shadow_from:] -= 35
    tint = np.where(y < 48, np.array([1.15, 1.0, 0.85])[:, None, None], np.array([0.8, 0.95, 1.1])[:, None, None])
    bgr = np.clip(lum[None] * tint, 0, 255).astype(np.uint8).transpose(1, 2, 0)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    return buf.tobytes()


def verdicts(frames: list[bytes]) -> list[str | None]:
    """OffsetCheck's decision for every frame, in order."""
    check = OffsetCheck()
    out: list[tuple[int, str | None]] = []
    for i, data in enumerate(frames):
        out += check.push(inspect_compressed(data).dc, i)
    out += check.finish()
    assert [i for i, _ in out] == list(range(len(frames)))
    return [why for _, why in out]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_clean_decoding_damage_is_caught_by_its_neighbours(seed: int) -> None:
    frames = [scene(t) for t in range(10)]
    frames[5] = clean_decoding_damage(frames[5], seed, min_offset=8)
    check_decodes(frames[5], inspect_compressed(frames[5], decode=False))  # the strict decode sees nothing
    got = verdicts(frames)
    assert got[5] is not None and "offset from the frames before and after it" in got[5]
    assert got[:5] == [None] * 5 and got[6:] == [None] * 4  # the neighbours of the corrupt frame are kept
    scores, _, _ = staircase_scores(inspect_compressed(frames[5]).dc, [inspect_compressed(frames[4]).dc,
                                                                   inspect_compressed(frames[6]).dc])
    assert (scores > THRESHOLDS).any()


@pytest.mark.parametrize("seed", [1, 2])
def test_damage_starting_in_the_last_mcu_row_is_caught_by_the_within_row_tests(seed: int) -> None:
    frames = [scene(t) for t in range(8)]
    frames[4] = clean_decoding_damage(frames[4], seed, min_offset=25, last_row=True)
    planes = [inspect_compressed(f).dc for f in frames]
    assert planes[4] is not None and planes[3] is not None and planes[5] is not None
    scores, _, gate = staircase_scores(planes[4], [planes[3], planes[5]])
    assert not (scores > THRESHOLDS).any()  # no row below it: the tests over rows do not see it
    assert (gate > LAST_GATE).any()  # but they see part of it in the row above: the last-row tests run
    last, _ = last_row_scores(planes[4], [planes[3], planes[5]])
    assert (last > LAST_ROW).any()
    got = verdicts(frames)
    assert got[4] is not None and f"from row {H // 16 - 1}," in got[4]
    assert got[:4] == [None] * 4 and got[5:] == [None] * 3
    clean = [p for p in planes if p is not None]
    assert all((last_row_scores(clean[i], [clean[i - 1], clean[i + 1]])[0] <= LAST_ROW).all()
               for i in (1, 2, 5, 6))


def test_damage_in_the_first_frame_is_judged_against_the_two_after_it() -> None:
    frames = [scene(t) for t in range(6)]
    frames[0] = clean_decoding_damage(frames[0], 4, min_offset=20)
    got = verdicts(frames)
    assert got[0] is not None and "the two frames after it" in got[0]
    assert got[1:] == [None] * 5


@pytest.mark.parametrize("kind", ["slow", "fast", "exposure_step", "flash", "shadow", "shadow_one_frame"])
def test_clean_frames_are_kept(kind: str) -> None:
    frames = []
    for t in range(12):
        if kind == "fast":
            frames.append(scene(t, shift=9))
        elif kind == "exposure_step":
            frames.append(scene(t, gain=1.35 if t >= 6 else 1.0))
        elif kind == "flash":
            frames.append(scene(t, add=45.0 if t == 6 else 0.0))
        elif kind == "shadow":  # a shadow edge moving up through the image
            frames.append(scene(t, shadow_from=H - 8 * t))
        elif kind == "shadow_one_frame":  # the lower part darker in one frame only, its edge mid-MCU-row
            frames.append(scene(t, shadow_from=72 if t == 6 else None))
        else:
            frames.append(scene(t))
    assert verdicts(frames) == [None] * 12


def test_a_lone_frame_or_a_pair_is_not_judged() -> None:
    bad = clean_decoding_damage(scene(0), 1, min_offset=8)
    assert verdicts([bad]) == [None]
    assert verdicts([bad, scene(1)]) == [None, None]


def test_impossible_huffman_symbols_and_zero_quant_steps_are_corrupt() -> None:
    good = scene(0)
    assert jpeg_layout(good).testable and (jpeg_layout(good).mcu_h, jpeg_layout(good).mcu_w) == (2, 2)
    dht = good.index(b"\xff\xc4")
    count = sum(good[dht + 5:dht + 21])
    symbols = dht + 21
    dup = bytearray(good)
    dup[symbols + count - 1] = dup[symbols]  # the table's last symbol repeats its first
    with pytest.raises(FrameError, match="lists a symbol twice") as err:
        inspect_compressed(bytes(dup))
    assert err.value.reason == "corrupt_image"
    ac = good.index(b"\xff\xc4\x00\xb5\x10")  # the luminance AC table of libjpeg's standard set
    impossible = bytearray(good)
    impossible[ac + 21 + 161] = 0x3B  # run 3, size 11: no 8-bit coefficient has that size
    with pytest.raises(FrameError, match="impossible symbol 0x3b"):
        inspect_compressed(bytes(impossible))
    dqt = good.index(b"\xff\xdb")
    zero = bytearray(good)
    zero[dqt + 5 + 10] = 0
    with pytest.raises(FrameError, match="zero step"):
        inspect_compressed(bytes(zero))


def test_layouts_the_offset_test_skips_or_adapts_to() -> None:
    img = cv2.imdecode(np.frombuffer(scene(0), np.uint8), cv2.IMREAD_COLOR)
    grey = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))[1].tobytes()
    assert jpeg_layout(grey) == jpeg_layout(grey) and jpeg_layout(grey).components == 1
    assert inspect_compressed(grey).dc.shape == (1, H // 8, W // 8)  # type: ignore[union-attr]
    full = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444])
    assert inspect_compressed(full[1].tobytes()).dc.shape == (3, H // 8, W // 8)  # type: ignore[union-attr]
    restart = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_RST_INTERVAL, 4])[1].tobytes()
    progressive = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1].tobytes()
    for data in (restart, progressive):  # DC predictors reset at restarts / refined in passes: not modelled
        assert not jpeg_layout(data).testable and inspect_compressed(data).dc is None


def test_wide_images_are_binned_to_the_measured_grid() -> None:
    """Over 40 MCUs wide, whole squares of MCUs are averaged (the thresholds were measured on 40x32 MCUs)."""
    wide = cv2.imencode(".jpg", np.full((256, 1280, 3), 90, np.uint8))[1].tobytes()  # 80x16 MCUs of 16x16
    assert inspect_compressed(wide).dc.shape == (3, 8, 40)  # type: ignore[union-attr]
    narrow = cv2.imencode(".jpg", np.full((256, 1264, 3), 90, np.uint8))[1].tobytes()  # 79 MCUs: not binned
    assert inspect_compressed(narrow).dc.shape == (3, 16, 79)  # type: ignore[union-attr]


def test_zero_run_bound_follows_the_files_own_huffman_tables() -> None:
    """libjpeg's standard tables map the all-zero code to DC category 0 and to AC symbol 0x01 (one coefficient
    of -1) for luminance, end-of-block for chrominance: 2 + 63 * 3 = 191 zero bits make a whole luminance block
    of 63 coefficients of -1. The bound allows the run to start anywhere: 31 bits to finish a symbol, the rest of
    a luminance block (189), two flat chroma blocks (4 + 4), one whole luminance block (191): 419 bits, 53 bytes,
    plus one for a stuffed zero."""
    assert zero_run_bytes([((2, 0), (2, 0x01))] * 4 + [((2, 0), (2, 0x00))] * 2) == 54
    assert jpeg_layout(scene(0)).zero_run == 54
    img = cv2.imdecode(np.frombuffer(scene(0), np.uint8), cv2.IMREAD_COLOR)
    grey = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))[1].tobytes()
    assert jpeg_layout(grey).zero_run == -(-(31 + 189 + 191) // 8) + 1 == 53
    assert zero_run_bytes([((2, 0), (2, 0xF0))]) == -(-(31 + 8 + 10) // 8) + 1  # sixteen zeros, four times
    assert zero_run_bytes([((2, 0), (2, 0x00))] * 3) == 0  # zeros are flat blocks: encoders write those
    progressive = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1].tobytes()
    assert jpeg_layout(progressive).zero_run == 0  # end-of-band runs: not bounded here


def test_optimised_tables_that_map_zeros_to_end_of_block_keep_long_zero_runs() -> None:
    """A flat image with optimised tables is hundreds of zero bytes long in its scan, legitimately."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.full((256, 320, 3), 120, np.uint8)).save(buf, "JPEG", quality=90, optimize=True)
    flat = buf.getvalue()
    layout = jpeg_layout(flat)
    assert layout.zero_run == 0 and flat.find(bytes(400), layout.scan_start) > 0
    check_decodes(flat, inspect_compressed(flat, decode=False))  # kept


def _zeroed_cleanly(data: bytes, n: int) -> bytes:
    """``data`` with ``n`` zero bytes at the first place in its scan after which it still decodes strictly."""
    import simplejpeg

    start = jpeg_layout(data).scan_start
    for at in range(start + (len(data) - start) // 3, len(data) - n - 2):
        bad = data[:at] + bytes(n) + data[at + n:]
        try:
            simplejpeg.decode_jpeg(bad, "RGB", min_height=1, min_width=1, min_factor=8, strict=True)
        except ValueError:
            continue
        return bad
    raise AssertionError("no clean-decoding zeroed copy")  # pragma: no cover


def test_zeroed_bytes_in_the_scan_are_corrupt_although_libjpeg_decodes_them() -> None:
    good = scene(3)
    layout = jpeg_layout(good)
    assert find_zero_run(good, layout) == -1
    bad = _zeroed_cleanly(good, 64)
    assert find_zero_run(bad, layout) > layout.scan_start
    with pytest.raises(FrameError, match="54 or more zero bytes in a row") as err:
        inspect_compressed(bad)
    assert err.value.reason == "corrupt_image"
    shorter = _zeroed_cleanly(good, layout.zero_run - 1)  # under the bound: not this check's to refuse
    assert find_zero_run(shorter, layout) == -1
    padded = good + bytes(256)  # zero padding after the end-of-image marker is not scan data
    assert find_zero_run(padded, layout) == -1


def test_zero_run_search_finds_every_run_of_the_bound_wherever_it_lies() -> None:
    """The search samples the scan before it looks closely: a run exactly as long as the bound is found at every
    offset, one byte shorter nowhere."""
    good = scene(0)
    layout = jpeg_layout(good)
    body = good.replace(b"\x00", b"\x01")  # no zero bytes at all
    for at in range(layout.scan_start + 100, layout.scan_start + 100 + layout.zero_run):
        for n, want in ((layout.zero_run, at), (layout.zero_run - 1, -1)):
            data = body[:at] + bytes(n) + body[at + n:]
            assert find_zero_run(data, layout) == want
