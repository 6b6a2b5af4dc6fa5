"""Deterministic damage for the fault-injection suite: tiny logs from the project's synth writer, then bytes
overwritten, cut or zeroed at computed places (every case is a pure function of its seed).

The logs are one 3 s synth run (96x64 camera at 8 Hz) in each of the three formats; the ROS1 one is rewritten
with 8 KiB LZ4 chunks so that a damaged chunk leaves others to read.
"""

from __future__ import annotations

import hashlib
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CHUNK_BYTES = 8 << 10


def make_logs(root: Path, image_size: tuple[int, int] = (96, 64)) -> dict[str, Path]:
    """``{"ros1": .bag, "ros2": folder, "mcap": folder}``: one tiny synth run per format under ``root``."""
    from costmap_data.sim.synth import SynthConfig, synth

    out: dict[str, Path] = {}
    for fmt in ("ros1", "ros2", "mcap"):
        result = synth(root / fmt, SynthConfig(runs=1, duration_s=3.0, camera_hz=8.0, image_size=image_size,
                                               workers=1, format=fmt))
        out[fmt] = root / fmt / result.runs[0].bag
    out["ros1"] = rechunk(out["ros1"], root / "ros1-chunked" / "log.bag")
    return out


def rechunk(src: Path, dst: Path, chunk_bytes: int = CHUNK_BYTES) -> Path:
    """The same messages as ``src`` in a ROS1 bag of small LZ4 chunks."""
    from rosbags.rosbag1 import Reader, Writer

    dst.parent.mkdir(parents=True, exist_ok=True)
    writer = Writer(dst)
    writer.set_compression(Writer.CompressionFormat.LZ4)
    writer.chunk_threshold = chunk_bytes
    with Reader(src) as reader, writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest,
                                             callerid=c.ext.callerid) for c in reader.connections}
        for conn, stamp, data in reader.messages():
            writer.write(conns[conn.id], stamp, data)
    return dst


@dataclass(frozen=True)
class Case:
    """One damaged copy: ``kind`` (random_bytes | truncate | zero_index | zero_connection), where and how much."""

    fmt: str
    kind: str
    fraction: float
    size: int
    seed: int

    @property
    def name(self) -> str:
        return f"{self.fmt}-{self.kind}-{int(self.fraction * 100):02d}-{self.size}-{self.seed}"


def storage_file(log: Path) -> Path:
    """The file holding the messages: the .bag itself, or a rosbag2 folder's .db3 / .mcap."""
    if log.is_file():
        return log
    return next(p for p in sorted(log.iterdir()) if p.suffix in (".db3", ".mcap"))


def damage(log: Path, case: Case, dest: Path) -> Path:
    """A copy of ``log`` under ``dest`` with ``case``'s damage in its storage file; returns the copy."""
    dest.mkdir(parents=True, exist_ok=True)
    copy = dest / (f"{case.name}.bag" if log.is_file() else case.name)
    if log.is_file():
        shutil.copyfile(log, copy)
    else:
        shutil.copytree(log, copy)
        storage = storage_file(log)
        (copy / storage.name).rename(copy / f"{case.name}{storage.suffix}")
        meta = copy / "metadata.yaml"
        meta.write_text(meta.read_text().replace(storage.stem, case.name))
    target = storage_file(copy)
    data = bytearray(target.read_bytes())
    rng = np.random.default_rng(case.seed)
    at = int(len(data) * case.fraction)
    if case.kind == "random_bytes":
        n = min(case.size, len(data) - at)
        data[at:at + n] = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    elif case.kind == "truncate":
        del data[at:]
    elif case.kind in ("zero_index", "zero_connection"):
        at = _record_offset(bytes(data), case.kind, rng)
        data[at:at + case.size] = bytes(min(case.size, len(data) - at))
    else:  # pragma: no cover - a typo in the case table
        raise ValueError(case.kind)
    target.write_bytes(bytes(data))
    return copy


def _record_offset(data: bytes, kind: str, rng: np.random.Generator) -> int:
    """Where a ROS1 index (chunk-info records) or connection record lies: found by their header fields."""
    needle = b"op=\x06" if kind == "zero_index" else b"op=\x07"
    hits = [i for i in range(len(data)) if data.startswith(needle, i)]
    if not hits:  # not ROS1: the summary section of an MCAP / the last quarter of a sqlite file
        return int(len(data) * (0.9 if kind == "zero_index" else 0.1))
    return max(0, hits[int(rng.integers(0, len(hits)))] - 8)


def sha256_tree(root: Path, skip: tuple[str, ...] = ()) -> dict[str, str]:
    """relative path -> sha256 of every file under ``root`` (names in ``skip`` left out)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name not in skip}


def frame_digests(run_dir: Path) -> list[str]:
    """sha256 of every kept image of one extracted run, in order."""
    from costmap_data.shards.reader import open_shard

    out = []
    for path in sorted(run_dir.glob("frames-*.h5")):
        with open_shard(path) as shard:
            out += [hashlib.sha256(bytes(shard.read("image", i))).hexdigest() for i in range(len(shard))]
    return out


@dataclass(frozen=True)
class Clean:
    """The undamaged log's extraction: its frames' digests and the messages extracted per topic."""

    frames: frozenset[str]
    extracted: dict[str, int]


def extract_clean(logs: dict[str, Path], out: Path) -> dict[str, Clean]:
    """Extract the undamaged logs once (the reference every damaged copy is compared with)."""
    import json

    from costmap_data.bags.config import ExtractConfig
    from costmap_data.bags.extract import extract

    result = extract(list(logs.values()), out, ExtractConfig(), workers=1)
    assert not result.failed, result.failed
    clean = {}
    for fmt, run in zip(logs, result.runs, strict=True):
        report = json.loads((Path(run.out_dir) / "extract_report.json").read_text())
        clean[fmt] = Clean(frozenset(frame_digests(Path(run.out_dir))),
                           {t: e["extracted"] for t, e in report["topics"].items()})
    return clean


def _scan_start(data: bytes) -> int:
    pos = 2
    while data[pos + 1] != 0xDA:
        pos += 2 + int.from_bytes(data[pos + 2:pos + 4], "big")
    return pos + 2 + int.from_bytes(data[pos + 2:pos + 4], "big")


def clean_decoding_damage(data: bytes, seed: int, min_offset: float, *, last_row: bool = False) -> bytes:
    """The first copy of ``data`` (a deterministic search from ``seed``) with 64 random bytes in its scan that
    decodes with strict libjpeg-turbo without a warning, while the bottom row of MCUs is offset by at least
    ``min_offset`` grey levels in Y, starting mid-row and above the last row of MCUs (``last_row``: in it): the
    damage the strict check cannot see, where the neighbour test can."""
    import simplejpeg

    from costmap_data.bags.images import FrameError, inspect_compressed
    from costmap_data.bags.jpegcheck import MIN_SEGMENT

    rng = np.random.default_rng(seed)
    start = _scan_start(data)
    ref = inspect_compressed(data).dc
    assert ref is not None
    first = len(data) - (len(data) - start) // 6 if last_row else start
    for _ in range(5000):
        at = int(rng.integers(first, len(data) - 66))
        bad = bytearray(data)
        bad[at:at + 64] = rng.integers(0, 256, 64, np.uint8).tobytes()
        try:
            simplejpeg.decode_jpeg(bytes(bad), "RGB", min_height=1, min_width=1, min_factor=8, strict=True)
            planes = inspect_compressed(bytes(bad)).dc
        except (ValueError, FrameError):
            continue
        assert planes is not None
        shift = np.median(planes[0, -1] - ref[0, -1])
        changed = np.argwhere(np.abs(planes[0] - ref[0]) > 0.5)
        rows, cols = planes.shape[1:]
        in_rows = changed.size and (changed[0][0] == rows - 1 if last_row else 1 <= changed[0][0] <= rows - 2)
        if abs(shift) >= min_offset and in_rows and (
                MIN_SEGMENT <= changed[0][1] <= cols - MIN_SEGMENT):
            return bytes(bad)
    raise AssertionError("no clean-decoding damage found")  # pragma: no cover - the seeds below find one
