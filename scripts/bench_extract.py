"""Benchmark of ``extract``: frames/s and MB/s against plain rosbags iteration of the same bag, in the same run.

Writes a synthetic ROS1 bag (rosbags' writer) with ``--frames`` camera frames of realistic 1280x1024 JPEGs
(~100-200 KB, a few distinct images cycled) plus IMU at 4x the camera rate, then measures:

- floor: ``AnyReader.messages()`` over every message (raw bytes, no deserialisation) — the library's limit;
- decoded: the same loop with ``reader.deserialize`` of every message (how rosbags is usually used);
- write / sha256: the floor plus writing the camera bytes to one file with fsync; one sha256 of the bag (the
  shards record their inputs' sha256) — what any extract that stores and fingerprints the bytes must also pay;
- extract with ``--image-check header`` (JPEG pass-through, structure parsed) and ``decode`` (default), 1 worker;
- two copies of the bag with ``--workers 1`` and ``--workers 2`` (speed-up of the process pool).

Single-process figures are CPU time of this process and its threads (``time.process_time``), so load from other
jobs on a shared machine slows the floor and extract alike; the 2-worker speed-up is wall time.
Prints ratios (extract / floor; 2 workers / 1 worker). Usage: ``python scripts/bench_extract.py [--frames N]
[--format ros1|ros2|mcap] [--only floor,header]`` (``--format``: the same messages as a rosbag2 folder, sqlite3 or
MCAP storage; ``--only``: just those measurements, e.g. for a same-run comparison of two trees on PYTHONPATH).
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np


def realistic_jpegs(n: int, rng: np.random.Generator) -> list[bytes]:
    """``n`` distinct 1280x1024 JPEGs of a textured scene, 100-200 KB each at quality 80."""
    out = []
    h, w = 1024, 1280
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for i in range(n):
        base = np.stack([(xx * 0.2 + i * 7) % 256, (yy * 0.25) % 256, ((xx + yy) * 0.1) % 256], -1)
        noise = cv2.GaussianBlur(rng.normal(0, 40, (h, w, 3)).astype(np.float32), (0, 0), 2.0)
        img = np.clip(base * 0.6 + noise + 60, 0, 255).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
        out.append(buf.tobytes())
    return out


def write_bag(path: Path, frames: int, jpegs: list[bytes], fmt: str = "ros1") -> int:
    """Write the log (``ros1``: a .bag; ``ros2`` / ``mcap``: a rosbag2 folder with sqlite3 / MCAP storage, CDR);
    returns the camera payload bytes."""
    from costmap_data.bags.reader import make_typestore

    store = make_typestore("ros1_noetic" if fmt == "ros1" else "ros2_humble")
    cim, imu_t = store.types["sensor_msgs/msg/CompressedImage"], store.types["sensor_msgs/msg/Imu"]
    header_t, time_t = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    vec, quat = store.types["geometry_msgs/msg/Vector3"], store.types["geometry_msgs/msg/Quaternion"]
    ros1 = fmt == "ros1"

    def header(seq: int, t: int, frame: str) -> Any:
        stamp = time_t(sec=t // 10**9, nanosec=t % 10**9)
        return header_t(seq=seq, stamp=stamp, frame_id=frame) if ros1 else header_t(stamp=stamp, frame_id=frame)

    def serialize(msg: Any) -> Any:
        return store.serialize_ros1(msg, msg.__msgtype__) if ros1 else store.serialize_cdr(msg, msg.__msgtype__)

    t0 = 1_700_000_000_000_000_000
    payload = 0
    if ros1:
        from rosbags.rosbag1 import Writer as Ros1Writer

        writer: Any = Ros1Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
    with writer as w:
        cam = w.add_connection("/left_camera/image_color/compressed", cim.__msgtype__, typestore=store)
        imu = w.add_connection("/imu/imu", imu_t.__msgtype__, typestore=store)
        for i in range(frames):
            t = t0 + i * 25_000_000
            data = jpegs[i % len(jpegs)]
            payload += len(data)
            msg = cim(header=header(i, t, "left_camera"), format="jpeg", data=np.frombuffer(data, np.uint8))
            w.write(cam, t + 1_000_000, serialize(msg))
            for k in range(4):
                ti = t + k * 6_250_000
                m = imu_t(header=header(i, ti, "imu"), orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0),
                          orientation_covariance=np.zeros(9), angular_velocity=vec(x=0.0, y=0.0, z=0.1),
                          angular_velocity_covariance=np.zeros(9), linear_acceleration=vec(x=0.0, y=0.0, z=9.8),
                          linear_acceleration_covariance=np.zeros(9))
                w.write(imu, ti + 500_000, serialize(m))
    return payload


def log_size(path: Path) -> int:
    """Bytes of a .bag, or of a rosbag2 folder's files."""
    return path.stat().st_size if path.is_file() else sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def floor(path: Path) -> float:
    """Seconds to iterate every message of ``path`` with rosbags (raw bytes)."""
    from rosbags.highlevel import AnyReader

    t = time.process_time()
    n = 0
    with AnyReader([path]) as r:
        for _conn, _t, data in r.messages():
            n += len(data)
    return time.process_time() - t


def deserialize_floor(path: Path) -> float:
    """Seconds to iterate ``path`` and deserialise every message (the usual rosbags loop)."""
    from rosbags.highlevel import AnyReader

    t = time.process_time()
    with AnyReader([path]) as r:
        for conn, _t, data in r.messages():
            r.deserialize(data, conn.msgtype)
    return time.process_time() - t


def write_floor(path: Path, out: Path) -> float:
    """Seconds to iterate ``path`` with rosbags and write every camera payload to one file, then fsync."""
    from rosbags.highlevel import AnyReader

    t = time.process_time()
    with AnyReader([path]) as r, open(out, "wb") as fh:
        cams = [c for c in r.connections if c.msgtype.endswith("CompressedImage")]
        for _conn, _t, data in r.messages(connections=cams):
            fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    took = time.process_time() - t
    out.unlink()
    return took


def hash_floor(path: Path) -> float:
    """Seconds to sha256 the log once (what the shards' input records cost before they were BLAKE3)."""
    from costmap_data.io import sha256_tree

    t = time.process_time()
    sha256_tree(path)
    return time.process_time() - t


def run_extract(bags: list[Path], out: Path, check: str, workers: int) -> float:
    from costmap_data.bags.config import ExtractConfig
    from costmap_data.bags.extract import extract

    shutil.rmtree(out, ignore_errors=True)
    for bag in bags:  # a new mtime: no cached input hash from an earlier timing in this process
        for f in [bag] if bag.is_file() else [f for f in bag.rglob("*") if f.is_file()]:
            os.utime(f, ns=(time.time_ns(), time.time_ns()))
    t = time.process_time()
    result = extract(bags, out, ExtractConfig(image_check=check), workers=workers)
    took = time.process_time() - t
    if result.failed:
        raise SystemExit(f"extract failed: {result.failed}")
    return took


def _wall(fn: Any) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000, help="camera frames in the bag (>= 2000 for the record)")
    ap.add_argument("--distinct", type=int, default=8, help="distinct JPEGs cycled through the frames")
    ap.add_argument("--repeat", type=int, default=2, help="timings per measurement (the best is kept)")
    ap.add_argument("--format", choices=["ros1", "ros2", "mcap"], default="ros1",
                    help="ros1: a .bag (the record); ros2 / mcap: a rosbag2 folder, sqlite3 / MCAP storage")
    ap.add_argument("--only", default="", help="comma-separated measurements to run (e.g. floor,header; "
                    "default: all, and the 2-worker run)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory(prefix="bench-extract-") as tmp_name:
        tmp = Path(tmp_name)
        jpegs = realistic_jpegs(args.distinct, rng)
        bag = tmp / "bags" / ("a.bag" if args.format == "ros1" else "a")
        bag.parent.mkdir()
        payload = write_bag(bag, args.frames, jpegs, args.format)
        mb = payload / 1e6
        print(f"{args.format} log: {args.frames} frames, JPEG {np.mean([len(j) for j in jpegs]) / 1e3:.0f} KB mean, "
              f"{log_size(bag) / 1e6:.0f} MB on disk")
        only = [n for n in args.only.split(",") if n]
        runs = [
            ("floor", lambda: floor(bag)),
            ("decoded", lambda: deserialize_floor(bag)),
            ("write", lambda: write_floor(bag, tmp / "copy.bin")),
            ("sha256", lambda: hash_floor(bag)),
            ("header", lambda: run_extract([bag], tmp / "out", "header", 1)),
            ("decode", lambda: run_extract([bag], tmp / "out", "decode", 1)),
        ]
        best = {name: min(fn() for _ in range(args.repeat)) for name, fn in runs if not only or name in only}
        for name, s in best.items():
            ratio = "" if name == "floor" or "floor" not in best else f"  ratio to floor {best['floor'] / s:.2f}"
            if name in ("header", "decode") and "decoded" in best:
                ratio += f", to floor+deserialise {best['decoded'] / s:.2f}"
            print(f"{name:8s} {s:6.2f} s  {args.frames / s:7.0f} frames/s  {mb / s:7.0f} MB/s{ratio}")
        if only:
            return
        second = tmp / "bags" / ("b.bag" if args.format == "ros1" else "b")
        (shutil.copyfile if bag.is_file() else shutil.copytree)(bag, second)
        one = _wall(lambda: run_extract([bag, second], tmp / "out2", "header", 1))
        two = _wall(lambda: run_extract([bag, second], tmp / "out2", "header", 2))
        print(f"2 bags, header check: 1 worker {one:.2f} s, 2 workers {two:.2f} s, speed-up {one / two:.2f}x")


if __name__ == "__main__":
    main()
