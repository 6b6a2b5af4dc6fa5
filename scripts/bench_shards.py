"""Benchmark the shard layouts: write and random-read throughput of real JPEG bytes and 160x128 targets.

Every figure is printed next to the floors measured in the same run: uncompressed h5py (same chunking, no
filter) and plain numpy ``.npy`` files (``np.save``; reads through ``np.load(mmap_mode="r")``). Data:

* images: JPEG bytes (quality 90) of natural-looking 1280x1024 frames synthesised with cv2 (sky and ground
  gradients, multi-scale texture, a track with edges, blur), each frame a shifted view with its own sensor noise;
* targets: 160x128 top-down cost maps (float16, smooth: 0 on a curved centreline, 1 off the track) and their
  uint8 masks, as the label stage writes them.

Random reads open a fresh file and read single frames at random indices (what a shuffled DataLoader does). The
files sit in the page cache, so reads measure decode + HDF5 overhead, not the disk. Times are the best of
``--repeat`` runs (the machine is shared). Usage::

    .venv/bin/python scripts/bench_shards.py            # default sizes (~1 min on 2 cores)
    .venv/bin/python scripts/bench_shards.py --frames 128 --images 48 --repeat 1   # quick look
"""

from __future__ import annotations

import argparse
import hashlib
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import h5py
import hdf5plugin
import numpy as np

from costmap_data.shards.layout import LABELED, SHARD, StoragePolicy
from costmap_data.shards.reader import open_shard
from costmap_data.shards.validate import dataset_digest
from costmap_data.shards.writer import ShardSetWriter


# ------------------------------------------------------------------------------------------------ data
def natural_scene(w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    """A large BGR scene: sky gradient, textured ground, a track with edges, trees; float32 0..255."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    horizon = 0.38 * h
    sky = np.stack([235 - 60 * yy / horizon, 200 - 40 * yy / horizon, 150 - 30 * yy / horizon], -1)
    ground = np.stack([60 + 30 * (yy / h), 110 + 40 * (yy / h), 90 + 30 * (yy / h)], -1)
    img = np.where((yy < horizon)[..., None], sky, ground)
    tex = np.zeros((h, w), np.float32)
    for scale, amp in ((3, 10.0), (11, 14.0), (41, 18.0), (151, 12.0)):
        n = rng.normal(0, 1, (h // scale + 2, w // scale + 2)).astype(np.float32)
        tex += amp * cv2.resize(n, (w, h), interpolation=cv2.INTER_CUBIC)
    img += (tex * (yy >= horizon))[..., None]
    centre = w / 2 + 0.25 * w * np.sin(yy / h * 3.0)
    half = 20 + 0.45 * w * np.clip((yy - horizon) / (h - horizon), 0, 1)
    d = np.abs(xx - centre)
    track = (d < half) & (yy >= horizon)
    img[track] = (img[track] * 0.3 + np.array([120, 120, 125], np.float32) * 0.7) + tex[track, None] * 0.3
    edge = (np.abs(d - half) < 3 + 0.01 * yy) & (yy >= horizon)
    img[edge] = (230, 230, 230)
    for _ in range(25):  # trees along the horizon
        cx, r = int(rng.uniform(0, w)), int(rng.uniform(15, 60))
        cv2.circle(img, (cx, int(horizon)), r, tuple(float(c) for c in rng.uniform(20, 70, 3)), -1)
    return cv2.GaussianBlur(img, (0, 0), 1.2)


def jpeg_frames(n: int, w: int = 1280, h: int = 1024, seed: int = 0) -> list[bytes]:
    """``n`` JPEG-encoded views of one scene, shifted frame to frame, each with its own sensor noise."""
    rng = np.random.default_rng(seed)
    scene = natural_scene(w + 4 * n + 8, h + 8, rng)
    out = []
    for i in range(n):
        view = scene[4 : 4 + h, 4 * i : 4 * i + w] + rng.normal(0, 2.5, (h, w, 3)).astype(np.float32)
        ok, buf = cv2.imencode(".jpg", np.clip(view, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 90])
        if not ok:
            raise RuntimeError("cv2.imencode failed")
        out.append(buf.tobytes())
    return out


def targets(n: int, h: int = 128, w: int = 160, seed: int = 1) -> dict[str, np.ndarray]:
    """Top-down cost maps (float16) and masks (uint8) of a curving track, shape ``(n, h, w)``."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float32)
    x = (h - 1 - rows) * 0.1
    y = ((w - 1) / 2 - cols) * 0.1
    cost, known = np.empty((n, h, w), np.float16), np.ones((n, h, w), np.uint8)
    for i in range(n):
        k, off, half = rng.uniform(-0.04, 0.04), rng.uniform(-1.0, 1.0), rng.uniform(1.6, 2.4)
        d = np.abs(y - (off + k * x**2))
        cost[i] = np.clip((d / half) ** 2, 0, 1.5).clip(0, 1)
        known[i, : int(rng.integers(0, 12))] = 0
    score = (cost < 1).astype(np.uint8)
    loss = np.stack([cv2.dilate(s, np.ones((21, 21), np.uint8)) for s in score])
    return {"topdown": cost, "topdown_loss_mask": loss, "topdown_score_mask": score, "topdown_known": known}


# ------------------------------------------------------------------------------------------------ timing
def best(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return min(times), result


def h5_filters(codec: str, level: int, shuffle: bool) -> dict[str, Any]:
    if codec == "none":
        return {}
    kw: dict[str, Any] = {"shuffle": shuffle}
    if codec == "zstd":
        kw.update(hdf5plugin.Zstd(clevel=level))
    elif codec == "lz4":
        kw.update(hdf5plugin.LZ4())
    elif codec == "gzip":
        kw.update(compression="gzip", compression_opts=level)
    return kw


def write_h5_targets(path: Path, data: dict[str, np.ndarray], codec: str, level: int, shuffle: bool, cf: int) -> int:
    with h5py.File(path, "w") as f:
        for name, arr in data.items():
            f.create_dataset(name, data=arr, chunks=(cf,) + arr.shape[1:], **h5_filters(codec, level, shuffle))
    return path.stat().st_size


def read_h5_random(path: Path, names: list[str], idx: np.ndarray, cache: int) -> float:
    total = 0.0
    with h5py.File(path, "r", rdcc_nbytes=cache, rdcc_nslots=10007) as f:
        dss = [f[n] for n in names]
        for i in idx:
            for ds in dss:
                total += float(ds[int(i)].flat[0])
    return total


def write_npy(folder: Path, data: dict[str, np.ndarray]) -> int:
    size = 0
    for name, arr in data.items():
        np.save(folder / f"{name}.npy", arr)
        size += (folder / f"{name}.npy").stat().st_size
    return size


def read_npy_random(folder: Path, names: list[str], idx: np.ndarray) -> float:
    arrs = [np.load(folder / f"{n}.npy", mmap_mode="r") for n in names]
    total = 0.0
    for i in idx:
        for a in arrs:
            total += float(np.array(a[int(i)]).flat[0])
    return total


# ------------------------------------------------------------------------------------------------ suites
def bench_targets(tmp: Path, n: int, reads: int, repeat: int) -> None:
    data = targets(n)
    names = list(data)
    payload = sum(a.nbytes for a in data.values())
    idx = np.random.default_rng(2).integers(0, n, reads)
    print(f"\n## targets: {n} frames x {names} (160x128; payload {payload / 1e6:.1f} MB), {reads} random reads")
    npy_dir = tmp / "npy"
    npy_dir.mkdir()
    t_w_npy, size_npy = best(lambda: write_npy(npy_dir, data), repeat)
    t_r_npy, _ = best(lambda: read_npy_random(npy_dir, names, idx), repeat)
    floor = tmp / "floor.h5"
    write_h5_targets(floor, data, "none", 0, False, 1)  # warm-up (page cache, allocator)
    t_w_raw, size_raw = best(lambda: write_h5_targets(floor, data, "none", 0, False, 1), repeat)
    t_r_raw, _ = best(lambda: read_h5_random(floor, names, idx, 1 << 20), repeat)
    print(f"floors: npy write {payload / t_w_npy / 1e6:.0f} MB/s, read {reads / t_r_npy:.0f} frames/s; "
          f"h5py uncompressed write {payload / t_w_raw / 1e6:.0f} MB/s, "
          f"read {reads / t_r_raw:.0f} frames/s")  # fmt: skip
    print(f"{'layout':34s} {'ratio':>6s} {'write MB/s':>10s} {'w/h5raw':>7s} {'w/npy':>6s} "
          f"{'read fr/s':>9s} {'r/h5raw':>7s} {'r/npy':>6s}")  # fmt: skip
    configs = [
        ("lz4", 0, False, 1, 1 << 20),
        ("lz4", 0, True, 1, 1 << 20),
        ("zstd", 1, False, 1, 1 << 20),
        ("zstd", 1, True, 1, 1 << 20),
        ("zstd", 3, True, 1, 1 << 20),
        ("zstd", 9, True, 1, 1 << 20),
        ("gzip", 4, True, 1, 1 << 20),
        ("zstd", 3, True, 8, 1 << 20),
        ("zstd", 3, True, 8, 16 << 20),
        ("zstd", 3, True, 32, 1 << 20),
        ("zstd", 3, True, 32, 16 << 20),
    ]
    for codec, level, shuffle, cf, cache in configs:
        p = tmp / f"t-{codec}{level}{shuffle}{cf}.h5"
        t_w, size = best(lambda: write_h5_targets(p, data, codec, level, shuffle, cf), repeat)  # noqa: B023
        t_r, _ = best(lambda: read_h5_random(p, names, idx, cache), repeat)  # noqa: B023
        label = f"{codec}{level if codec in ('zstd', 'gzip') else ''}{'+shuf' if shuffle else ''} chunk={cf}"
        label += f" cache={cache >> 20}M"
        print(f"{label:34s} {payload / size:6.1f} {payload / t_w / 1e6:10.0f} "
              f"{t_w_raw / t_w:7.2f} {t_w_npy / t_w:6.2f} "
              f"{reads / t_r:9.0f} {t_r_raw / t_r:7.2f} {t_r_npy / t_r:6.2f}")  # fmt: skip
    print(f"(npy on disk: ratio {payload / size_npy:.2f}; h5py uncompressed: {payload / size_raw:.2f})")


def bench_images(tmp: Path, n: int, reads: int, repeat: int) -> None:
    t0 = time.perf_counter()
    jpegs = jpeg_frames(n)
    gen = time.perf_counter() - t0
    payload = sum(len(j) for j in jpegs)
    idx = np.random.default_rng(3).integers(0, n, reads)
    print(f"\n## images: {n} JPEG frames 1280x1024 q90, mean {payload / n / 1e3:.0f} KB (made in {gen:.1f} s), "
          f"{reads} random reads")  # fmt: skip
    # decoded pixels under the best lossless codec, for the record of "keep the JPEG bytes"
    pix = np.stack([cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_COLOR) for j in jpegs[:8]])
    with h5py.File(tmp / "pix.h5", "w") as f:
        f.create_dataset("p", data=pix, chunks=(1,) + pix.shape[1:], **hdf5plugin.Zstd(clevel=9))
    pix_size = (tmp / "pix.h5").stat().st_size
    jpeg8 = sum(len(j) for j in jpegs[:8])
    print(f"decoded pixels, zstd9: {pix_size / 8 / 1e3:.0f} KB/frame = {pix_size / jpeg8:.1f}x "
          f"the JPEG bytes; pixels/JPEG raw = {pix.nbytes / jpeg8:.0f}x")  # fmt: skip

    cat = np.frombuffer(b"".join(jpegs), np.uint8)
    offsets = np.cumsum([0] + [len(j) for j in jpegs]).astype(np.int64)

    def w_npy() -> None:
        np.save(tmp / "img.npy", cat)
        np.save(tmp / "off.npy", offsets)

    def r_npy() -> int:
        a, o = np.load(tmp / "img.npy", mmap_mode="r"), np.load(tmp / "off.npy")
        return sum(len(bytes(a[o[i] : o[i + 1]])) for i in idx)

    def w_vlen(chunk: int) -> None:
        with h5py.File(tmp / "vlen.h5", "w") as f:
            vlen = h5py.vlen_dtype(np.uint8)
            ds = f.create_dataset("image", shape=(n,), maxshape=(None,), dtype=vlen, chunks=(chunk,))
            arr = np.empty(n, dtype=ds.dtype)
            for i, j in enumerate(jpegs):
                arr[i] = np.frombuffer(j, np.uint8)
            ds.write_direct(arr)

    def r_vlen() -> int:
        with h5py.File(tmp / "vlen.h5", "r") as f:
            ds = f["image"]
            return sum(len(ds[int(i)].tobytes()) for i in idx)

    def w_concat() -> None:
        with h5py.File(tmp / "cat.h5", "w") as f:
            f.create_dataset("bytes", data=cat, chunks=(1 << 20,))
            f.create_dataset("offsets", data=offsets)

    def r_concat() -> int:
        with h5py.File(tmp / "cat.h5", "r", rdcc_nbytes=4 << 20) as f:
            b, o = f["bytes"], f["offsets"][...]
            return sum(len(b[o[i] : o[i + 1]].tobytes()) for i in idx)

    def w_writer() -> None:
        with ShardSetWriter(tmp / "set", SHARD, LABELED, config={}, inputs=[]) as w:
            w.append_batch({"image": jpegs})

    def r_reader() -> int:
        with open_shard(tmp / "set" / "shard-00000.h5") as s:
            return sum(len(s.read("image", int(i))) for i in idx)

    t_w_npy, _ = best(w_npy, repeat)
    t_r_npy, _ = best(r_npy, repeat)
    rows = [("npy concat + offsets (floor)", t_w_npy, t_r_npy)]
    for label, w, r in (
        ("h5py vlen uint8 chunk=64", lambda: w_vlen(64), r_vlen),
        ("h5py vlen uint8 chunk=1024", lambda: w_vlen(1024), r_vlen),
        ("h5py concat uint8 + offsets", w_concat, r_concat),
        ("ShardSetWriter/Shard.read (packed)", w_writer, r_reader),
    ):
        t_w, _ = best(w, repeat)
        t_r, _ = best(r, repeat)
        rows.append((label, t_w, t_r))
    t_raw_w, t_raw_r = rows[1][1], rows[1][2]
    print(
        f"{'layout':40s} {'write MB/s':>10s} {'w/vlen':>6s} {'w/npy':>6s} "
        f"{'read fr/s':>9s} {'r/vlen':>6s} {'r/npy':>6s}"
    )
    for label, t_w, t_r in rows:
        print(f"{label:40s} {payload / t_w / 1e6:10.0f} {t_raw_w / t_w:6.2f} {t_w_npy / t_w:6.2f} "
              f"{reads / t_r:9.0f} {t_raw_r / t_r:6.2f} {t_r_npy / t_r:6.2f}")  # fmt: skip


def bench_writer(tmp: Path, n: int, repeat: int) -> None:
    """Cost of the shard contract (per-dataset sha256 while writing, attrs, rename) and of validate."""
    data = targets(n)
    payload = sum(a.nbytes for a in data.values())
    policy = StoragePolicy()
    print(f"\n## contract overhead: {n} frames of targets, default policy {policy.codec.value}{policy.level}"
          f"{'+shuffle' if policy.shuffle else ''}, chunk_bytes={policy.chunk_bytes >> 10} KB")  # fmt: skip
    cf = policy.chunk_frames(128 * 160 * 2)
    t_raw, _ = best(
        lambda: write_h5_targets(tmp / "raw.h5", data, policy.codec.value, policy.level, policy.shuffle, cf), repeat
    )

    def w_set(batch: bool) -> None:
        with ShardSetWriter(tmp / "w", SHARD, LABELED, config={}, inputs=[], policy=policy) as w:
            if batch:
                w.append_batch(data)
            else:
                for i in range(n):
                    w.append({k: v[i] for k, v in data.items()})

    t_batch, _ = best(lambda: w_set(True), repeat)
    t_frame, _ = best(lambda: w_set(False), repeat)

    def validate() -> None:
        with h5py.File(tmp / "w" / "shard-00000.h5", "r") as f:
            for name in data:
                dataset_digest(f[name])

    t_val, _ = best(validate, repeat)
    t_sha, _ = best(lambda: [hashlib.sha256(a.tobytes()).digest() for a in data.values()], repeat)
    print(f"h5py alone, same codec/chunks: {payload / t_raw / 1e6:.0f} MB/s")
    print(f"ShardSetWriter.append_batch:   {payload / t_batch / 1e6:.0f} MB/s = {t_raw / t_batch:.2f}x h5py alone")
    print(f"ShardSetWriter.append/frame:   {payload / t_frame / 1e6:.0f} MB/s = {t_raw / t_frame:.2f}x h5py alone")
    print(
        f"validate (read back + sha256): {payload / t_val / 1e6:.0f} MB/s; "
        f"sha256 alone {payload / t_sha / 1e6:.0f} MB/s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=512, help="target frames (160x128)")
    ap.add_argument("--images", type=int, default=96, help="JPEG frames (1280x1024)")
    ap.add_argument("--reads", type=int, default=400, help="random single-frame reads per layout")
    ap.add_argument("--repeat", type=int, default=3, help="runs per figure (best is kept)")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPU(s); h5py {h5py.__version__}, HDF5 {h5py.version.hdf5_version}, "
          f"hdf5plugin {hdf5plugin.version}, numpy {np.__version__}")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench_shards_") as d:
        tmp = Path(d)
        for sub, fn in (
            ("t", lambda p: bench_targets(p, args.frames, args.reads, args.repeat)),
            ("i", lambda p: bench_images(p, args.images, args.reads, args.repeat)),
            ("w", lambda p: bench_writer(p, args.frames, args.repeat)),
        ):
            (tmp / sub).mkdir()
            fn(tmp / sub)


if __name__ == "__main__":
    main()
