"""Camera frames of one log -> ``frames-*.h5`` (schema costmap-data/raw-frames), sorted by stamp, deduplicated.

Frames stream into the shard writer in log order, with image checks/conversions running in a thread pool
(OpenCV releases the GIL) and results taken in order, so the output does not depend on thread timing. A
duplicate of the previous stamp is dropped on the fly. Each JPEG that decodes is also compared with the frames
before and after it (:class:`~costmap_data.bags.jpegcheck.OffsetCheck`, one frame of delay), which drops frames
whose damage libjpeg decodes without a complaint. If the stamps turn out not to be increasing, the written
shards are moved aside and rewritten once in stamp order (of equal stamps the first logged is kept).
"""

from __future__ import annotations

import shutil
from collections import Counter, deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.bags.images import FrameError, FrameInfo, inspect_compressed, raw_to_png
from costmap_data.bags.jpegcheck import OffsetCheck
from costmap_data.bags.series import StampChooser, header_stamp_ns, order_stamps

COMPRESSED = "sensor_msgs/msg/CompressedImage"
BATCH = 32
"""Frames handed to the shard writer at once."""
IN_FLIGHT = 16
"""Image checks queued in the thread pool at most."""
Payload = bytes | memoryview
"""A frame's encoded bytes: ``bytes``, or a read-only view of the message inside the log (header check)."""
MAX_NOTES = 50
"""Frames dropped by the neighbour test that the report names one by one (the rest are counted)."""


@dataclass(frozen=True)
class CompressedView:
    """The fields of a serialised CompressedImage that extract needs, without decoding the message."""

    header_ns: int
    frame_id: str
    data: memoryview


def _string(buf: memoryview, pos: int, cdr: bool) -> tuple[str, int]:
    if cdr:
        pos = (pos + 3) & ~3
    n = int.from_bytes(buf[pos:pos + 4], "little")
    if n > len(buf) - pos - 4:
        raise ValueError("string runs past the end")
    text = bytes(buf[pos + 4:pos + 4 + n])
    return (text[:-1] if cdr and text.endswith(b"\0") else text).decode("utf-8"), pos + 4 + n


def parse_compressed(raw: bytes | memoryview, is_ros1: bool) -> CompressedView:
    """Read header stamp, frame_id and the image bytes of a serialised ``sensor_msgs/CompressedImage``.

    ROS1: ``seq u32, sec u32, nsec u32, frame_id, format, data``; CDR (little-endian only): 4-byte
    encapsulation header, ``sec i32, nanosec u32``, 4-aligned strings and sequence. The image bytes are a view
    into ``raw`` (no copy). Raises ValueError when the layout does not add up (the caller then deserialises).
    """
    buf = memoryview(raw).cast("B")
    if is_ros1:
        if len(buf) < 16:
            raise ValueError("too short")
        sec = int.from_bytes(buf[4:8], "little")
        nsec = int.from_bytes(buf[8:12], "little")
        frame_id, pos = _string(buf, 12, False)
        _fmt, pos = _string(buf, pos, False)
    else:
        if len(buf) < 16 or bytes(buf[:2]) != b"\x00\x01":
            raise ValueError("not little-endian CDR")
        buf = buf[4:]
        sec = int.from_bytes(buf[0:4], "little", signed=True)
        nsec = int.from_bytes(buf[4:8], "little")
        frame_id, pos = _string(buf, 8, True)
        _fmt, pos = _string(buf, pos, True)
        pos = (pos + 3) & ~3
    n = int.from_bytes(buf[pos:pos + 4], "little")
    start = pos + 4
    if start + n > len(buf) or len(buf) - (start + n) >= 4 or (is_ros1 and start + n != len(buf)):
        raise ValueError("data length does not match the message size")
    return CompressedView(sec * 1_000_000_000 + nsec, frame_id, buf[start:start + n])


def process_image(msgtype: str, msg: Any, decode: bool, full: bool = False) -> tuple[Payload, FrameInfo]:
    """Encoded bytes to keep and their info: CompressedImage bytes as logged, raw Image as PNG (``decode`` and
    ``full``: :func:`~costmap_data.bags.images.inspect_compressed`).

    Raises :class:`FrameError` for a frame that cannot be kept (OpenCV's own errors included).
    """
    import cv2

    try:
        if isinstance(msg, CompressedView):  # header check: the view itself is kept (the writer copies it once)
            data = msg.data if not decode and msg.data.readonly else msg.data.tobytes()
            return data, inspect_compressed(data, decode=decode, full=full)
        if msgtype == COMPRESSED:
            data = msg.data.tobytes() if isinstance(msg.data, np.ndarray) else bytes(msg.data)
            return data, inspect_compressed(data, decode=decode, full=full)
        return raw_to_png(str(msg.encoding), int(msg.width), int(msg.height), int(msg.step),
                          bool(msg.is_bigendian), msg.data)
    except cv2.error as err:
        raise FrameError("corrupt_image", f"OpenCV: {str(err).strip().splitlines()[-1]}") from err


@dataclass
class FrameSink:
    """Receives the camera topic's decoded messages and writes the raw-frames shard set into ``folder``."""

    folder: Path
    topic: str
    msgtype: str
    use_log_time: bool
    decode: bool
    make_writer: Callable[[Path, dict[str, Any]], Any]
    threads: int = 2
    ready: Callable[[], bool] = lambda: True
    max_buffer_bytes: int = 256 << 20
    full: bool = False  # the ``full`` image check: also the garbage-block test at full resolution
    dropped: Counter[str] = field(default_factory=Counter)
    first_error: dict[str, str] = field(default_factory=dict)
    out_of_order: int = 0
    duplicates: int = 0
    kept: int = 0
    frame_id: str = ""
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.chooser = StampChooser(self.topic, self.use_log_time)
        self.pool = ThreadPoolExecutor(max_workers=max(1, self.threads)) if self.threads > 1 else None
        self.queue: deque[tuple[Future[tuple[Payload, FrameInfo]] | tuple[Payload, FrameInfo] | FrameError,
                                int, int, int, int]] = deque()
        self.batch: list[tuple[int, int, int, Payload, FrameInfo]] = []
        self.buffered = 0
        self.stamps: list[int] = []
        self.writer: Any = None
        self.last: int | None = None
        self.sorted = True
        self.seen = 0
        self.offsets = OffsetCheck()

    def add(self, msg: Any, log_ns: int) -> None:
        """Queue one camera message (decoded, or a :class:`CompressedView`)."""
        header = msg.header_ns if isinstance(msg, CompressedView) else (header_stamp_ns(msg) or 0)
        stamp = self.chooser.choose(header, log_ns)
        if stamp is None:
            self.dropped["zero_header_stamp"] += 1
            return
        if not self.frame_id:
            self.frame_id = msg.frame_id if isinstance(msg, CompressedView) else str(msg.header.frame_id)
        job: Future[tuple[Payload, FrameInfo]] | tuple[Payload, FrameInfo] | FrameError
        if self.pool is not None:
            job = self.pool.submit(process_image, self.msgtype, msg, self.decode, self.full)
        else:
            try:
                job = process_image(self.msgtype, msg, self.decode, self.full)
            except FrameError as err:
                job = err
        self.queue.append((job, stamp, header, log_ns, self.seen))
        self.seen += 1
        while len(self.queue) > IN_FLIGHT:
            self._take()

    def _take(self) -> None:
        job, stamp, header, log_ns, index = self.queue.popleft()
        try:
            if isinstance(job, FrameError):
                raise job
            data, info = job.result() if isinstance(job, Future) else job
        except FrameError as err:
            if err.warn:
                self._corrupt(index, stamp, err.detail)
            else:
                self._drop(err.reason, err.detail)
            return
        if not self.decode:  # nothing decoded, no DC planes: the neighbour test has nothing to judge
            self._judged((stamp, header, log_ns, data, info, index), None)
            return
        for item, reason in self.offsets.push(info.dc, (stamp, header, log_ns, data, info, index)):
            self._judged(item, reason)

    def _drop(self, reason: str, detail: str) -> None:
        self.dropped[reason] += 1
        self.first_error.setdefault(reason, detail)

    def _judged(self, item: tuple[int, int, int, Payload, FrameInfo, int], reason: str | None) -> None:
        stamp, header, log_ns, data, info, index = item
        if reason is not None:
            self._corrupt(index, stamp, reason)
            return
        self._accept(stamp, header, log_ns, data, info if info.dc is None else replace(info, dc=None))

    def _corrupt(self, index: int, stamp: int, reason: str) -> None:
        """Drop a frame that decoded but is corrupt (neighbour or garbage-block test), with a warning."""
        self._drop("corrupt_image", f"frame {index} (stamp {stamp}): {reason}")
        if len(self.notes) < MAX_NOTES:
            self.notes.append(f"{self.topic}: frame {index} (stamp {stamp} ns) dropped as corrupt_image: {reason}")

    def _accept(self, stamp: int, header: int, log_ns: int, data: Payload, info: FrameInfo) -> None:
        if self.sorted and self.last is not None and stamp <= self.last:
            if stamp == self.last:
                self.duplicates += 1
                self.dropped["duplicate_stamp"] += 1
                return
            self.sorted = False
        self.last = stamp if self.last is None else max(self.last, stamp)
        self.batch.append((stamp, header, log_ns, data, info))
        self.buffered += len(data)
        self.stamps.append(stamp)
        if len(self.batch) >= BATCH and (
            self.writer is not None or self.buffered > self.max_buffer_bytes or self.ready()
        ):
            self._flush()

    def _flush(self) -> None:
        if not self.batch:
            return
        if self.writer is None:
            self.writer = self.make_writer(self.folder, {"topic": self.topic, "msgtype": self.msgtype,
                                                         "frame_id": self.frame_id})
        rows = self.batch
        self.writer.append_batch({
            "stamp_ns": np.array([r[0] for r in rows], np.int64),
            "header_stamp_ns": np.array([r[1] for r in rows], np.int64),
            "log_time_ns": np.array([r[2] for r in rows], np.int64),
            "image": [r[3] for r in rows],
            "image_format": [r[4].image_format for r in rows],
            "width": np.array([r[4].width for r in rows], np.int32),
            "height": np.array([r[4].height for r in rows], np.int32),
        })
        self.batch = []
        self.buffered = 0

    def close(self) -> list[Path]:
        """Finish: write the last frames, re-sort if needed; returns the shard paths."""
        try:
            while self.queue:
                self._take()
            for item, reason in self.offsets.finish():
                self._judged(item, reason)
            self._flush()
        finally:
            if self.pool is not None:
                self.pool.shutdown(wait=True)
        if self.writer is None:
            return []
        paths = self.writer.close()
        if self.sorted:
            self.kept = len(self.stamps)
            return paths
        return self._resort(paths)

    def abort(self) -> None:
        """Drop everything (on an error)."""
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
        if self.writer is not None:
            self.writer.abort()

    def _resort(self, paths: list[Path]) -> list[Path]:
        from costmap_data.shards.reader import open_shard

        order = order_stamps(np.asarray(self.stamps, np.int64))
        self.out_of_order = order.out_of_order
        self.duplicates += order.duplicates
        if order.duplicates:
            self.dropped["duplicate_stamp"] += order.duplicates
        aside = self.folder / ".unsorted"
        aside.mkdir()
        moved = [p.rename(aside / p.name) for p in paths]
        shards = [open_shard(p) for p in moved]
        starts = np.cumsum([0] + [s.frames for s in shards])
        names = ("stamp_ns", "header_stamp_ns", "log_time_ns", "image", "image_format", "width", "height")
        writer = self.make_writer(self.folder, {"topic": self.topic, "msgtype": self.msgtype,
                                                "frame_id": self.frame_id})
        try:
            keep = order.keep
            for a in range(0, keep.size, BATCH):
                batch: dict[str, list[Any]] = {n: [] for n in names}
                for idx in keep[a:a + BATCH]:
                    k = int(np.searchsorted(starts, idx, side="right") - 1)
                    row = int(idx - starts[k])
                    for n in names:
                        batch[n].append(shards[k].read(n, row))
                writer.append_batch({
                    n: (batch[n] if n in ("image", "image_format") else np.asarray(batch[n])) for n in names
                })
            out = writer.close()
        except BaseException:
            writer.abort()
            raise
        finally:
            for s in shards:
                s.close()
            shutil.rmtree(aside, ignore_errors=True)
        self.kept = int(keep.size)
        return out
