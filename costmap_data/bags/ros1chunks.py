"""ROS1 messages read chunk by chunk, so that one damaged chunk costs its messages and not the whole log.

rosbags' ``Reader.messages`` stops at the first chunk that does not decompress (``LZ4F_decompress failed``) or
whose records do not parse (an ``AssertionError`` on a message's time, a ``ReaderError`` on a header). Here the
same index (the bag's chunk-info and index-data records, read by rosbags when it opened the bag) is walked in
time order, each chunk decompressed once when first needed; a chunk that fails is recorded as a
:class:`Damage` with its byte range, its time range and the number of wanted messages it held, and every
message of it is skipped. A single message record that does not parse inside a readable chunk is a one-message
damage of that chunk. Damaged chunks are recorded once each (merged per chunk), in file order.
"""

from __future__ import annotations

import heapq
import os
from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from io import BytesIO
from typing import Any


@dataclass
class Damage:
    """Messages lost to one damaged part of a log: ``byte_range`` [first, end) in the file, ``time_range_ns``
    [first, last] log time of the lost messages, ``messages`` lost per topic, and the first error."""

    path: str
    byte_range: tuple[int, int]
    time_range_ns: tuple[int, int]
    messages: Counter[str]
    error: str
    where: str = ""
    """Where the damage is, when not a byte range (e.g. the rowids of a sqlite3 file)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON form for the extract report (``time_range_ns`` null and ``messages`` empty when unknown)."""
        known = bool(self.messages)
        return {"file": self.path, "byte_range": None if self.where else list(self.byte_range),
                **({"where": self.where} if self.where else {}),
                "time_range_ns": list(self.time_range_ns) if known else None,
                "messages": dict(sorted(self.messages.items())), "error": self.error}

    def describe(self) -> str:
        """One line for a warning."""
        where = self.where or f"bytes {self.byte_range[0]}-{self.byte_range[1]} of {self.path}"
        if not self.messages:  # found by walking the file: what the part held is not known
            return f"an unreadable part at {where} was skipped (its messages are lost, how many is unknown): " \
                   f"{self.error}"
        n = sum(self.messages.values())
        return (f"{n} message(s) lost in a damaged chunk at {where} "
                f"(log time {self.time_range_ns[0]}..{self.time_range_ns[1]} ns): {self.error}")


def _error_text(err: BaseException) -> str:
    text = " ".join(str(a) for a in err.args) if err.args else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def iterate_ros1(reader: Any, connections: Collection[Any], damage: list[Damage]) -> Iterator[tuple[Any, int, bytes]]:
    """(connection, log time ns, raw bytes) of ``connections`` in one rosbags ROS1 ``Reader``, in time order.

    Damaged chunks and message records are appended to ``damage`` (see the module docstring) instead of raising.
    """
    from rosbags.rosbag1.reader import Header, RecordType, read_bytes, read_uint32

    bio = reader.bio
    connmap = {c.id: c for c in reader.connections}
    wanted = {c.id: c for c in connections}
    bad: dict[int, Damage] = {}
    dead: set[int] = set()  # chunks that do not decompress
    cache: tuple[int, BytesIO | None] = (-1, None)

    def lose(entry: Any, conn: Any, err: BaseException | None) -> None:
        pos = entry.chunk_pos
        hit = bad.get(pos)
        if hit is None:
            head = reader.chunks[pos]
            hit = bad[pos] = Damage(str(reader.path), (pos, head.datapos + head.datasize),
                                    (entry.time, entry.time), Counter(), _error_text(err) if err else "")
            damage.append(hit)
        hit.messages[conn.topic] += 1
        hit.time_range_ns = (min(hit.time_range_ns[0], entry.time), max(hit.time_range_ns[1], entry.time))

    merged = heapq.merge(*[[(e, cid) for e in reader.indexes[cid]] for cid in wanted], key=lambda x: x[0].time)
    for entry, cid in merged:
        conn = wanted[cid]
        pos = entry.chunk_pos
        if pos in dead:
            lose(entry, conn, None)  # the chunk did not decompress: all of its messages are lost
            continue
        try:
            if cache[0] != pos:
                head = reader.chunks[pos]
                bio.seek(head.datapos)
                try:
                    cache = (pos, BytesIO(head.decompressor(read_bytes(bio, head.datasize))))
                except Exception:
                    dead.add(pos)
                    raise
            chunk = cache[1]
            assert chunk is not None
            chunk.seek(entry.offset)
            while True:
                header = Header.read(chunk)
                op = header.get_uint8("op")
                if op != RecordType.CONNECTION:
                    break
                chunk.seek(read_uint32(chunk), os.SEEK_CUR)
            if op != RecordType.MSGDATA:
                raise ValueError("expected a message data record at the indexed offset")
            data = read_bytes(chunk, read_uint32(chunk))
            if connmap.get(header.get_uint32("conn")) is not conn or header.get_time("time") != entry.time:
                raise ValueError("the message record does not match the bag's index (connection or time)")
        except Exception as err:  # noqa: BLE001 - any failure of one chunk or record is that chunk's damage
            lose(entry, conn, err)
            continue
        yield conn, entry.time, data
