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

import os
import struct
from collections import Counter
from collections.abc import Callable, Collection, Iterator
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


_U32 = struct.Struct("<L")
_TIME = struct.Struct("<LL")
_MSGDATA, _CONNECTION = b"\x02", b"\x07"


def _fields(chunk: memoryview, pos: int) -> tuple[dict[bytes, memoryview], int] | None:
    """The header record at ``pos`` as ``{name: value}`` and the position after it, or ``None`` when it does not
    parse cleanly (the caller then takes rosbags' path, which raises its own error or agrees)."""
    end = len(chunk)
    if pos + 4 > end:
        return None
    stop = pos + 4 + _U32.unpack_from(chunk, pos)[0]
    if stop > end:
        return None
    out: dict[bytes, memoryview] = {}
    pos += 4
    while pos < stop:
        if pos + 4 > stop:
            return None
        size = _U32.unpack_from(chunk, pos)[0]
        pos += 4
        field = chunk[pos:pos + size]
        if pos + size > stop:
            return None
        eq = bytes(field[:8]).find(b"=")  # op / conn / time: short names; a longer one goes the slow way
        name = bytes(field[:eq])
        if eq < 0 or not name.isascii():  # rosbags decodes every name: a non-ASCII one goes the slow way
            return None
        out[name] = field[eq + 1:]
        pos += size
    return out, stop


_FIELDS: dict[str, tuple[str, int, tuple[Any, ...]]] = {
    "op": ("L3sc", 3, (4, b"op=", _MSGDATA)), "conn": ("L5sL", 3, (9, b"conn=")), "time": ("L5sLL", 4, (13, b"time=")),
}
"""Header field -> (struct codes of its size, name and value; their item count; the constant items)."""


def _layouts() -> dict[bytes, list[tuple[struct.Struct, Callable[[tuple[Any, ...]], Any], tuple[Any, ...],
                                          Callable[[tuple[Any, ...]], Any]]]]:
    """The message data record headers of exactly ``op``, ``conn`` and ``time`` (length 38) in each of the six
    field orders (rosbags and rospy write op, conn, time; C++ rosbag conn, op, time; others time, conn, op), as
    ``{first two name bytes: [(struct of header + data length, getter of the constant items, their values,
    getter of conn, sec, nsec, data length)]}``."""
    from itertools import permutations
    from operator import itemgetter

    out: dict[bytes, list[Any]] = {}
    for order in permutations(_FIELDS):
        fmt, at, where = "<L", 1, {}
        consts: list[int] = [0]
        values: list[Any] = [38]
        for name in order:
            code, items, fixed = _FIELDS[name]
            fmt += code
            consts += range(at, at + len(fixed))
            values += fixed
            where[name] = at + len(fixed)
            at += items
        picks = itemgetter(where["conn"], where["time"], where["time"] + 1, at)
        out.setdefault(order[0][:2].encode(), []).append(
            (struct.Struct(fmt + "L"), itemgetter(*consts), tuple(values), picks))
    return out


_LAYOUTS = _layouts()
_HEAD = 46
"""Bytes of such a header, its length field and the data length field."""


def _fast_record(chunk: memoryview, offset: int, hint: list[Any]) -> tuple[int, int, memoryview] | None:
    """(conn id, time ns, data) of the message data record at ``offset`` (connection records before it
    skipped), or ``None`` for anything but a plain layout. ``hint`` holds the layout that matched last (a bag's
    records share one): it is tried first."""
    end = len(chunk)
    if offset + _HEAD > end:
        return _general_record(chunk, offset)
    if hint:
        layout, consts, values, picks = hint[0]
        v = layout.unpack_from(chunk, offset)
        if consts(v) != values:
            v = None
    else:
        v = None
    if v is None:
        for layout, consts, values, picks in _LAYOUTS.get(chunk[offset + 8:offset + 10].tobytes(), ()):
            v = layout.unpack_from(chunk, offset)
            if consts(v) == values:
                hint[:] = [(layout, consts, values, picks)]
                break
        else:
            return _general_record(chunk, offset)
    conn, sec, nsec, size = picks(v)
    start = offset + _HEAD
    if start + size > end:
        return None
    return conn, sec * 1_000_000_000 + nsec, chunk[start:start + size]


def _general_record(chunk: memoryview, offset: int) -> tuple[int, int, memoryview] | None:
    """:func:`_fast_record` for any order of header fields, extra fields and connection records before it."""
    pos = offset
    while True:
        got = _fields(chunk, pos)
        if got is None:
            return None
        head, pos = got
        op = head.get(b"op")
        if op is None or len(op) != 1:
            return None
        if pos + 4 > len(chunk):
            return None
        size = _U32.unpack_from(chunk, pos)[0]
        pos += 4
        if op != _CONNECTION:
            break
        pos += size
    if op != _MSGDATA or pos + size > len(chunk):
        return None
    conn, when = head.get(b"conn"), head.get(b"time")
    if conn is None or when is None or len(conn) != 4 or len(when) != 8:
        return None
    sec, nsec = _TIME.unpack(when)
    return _U32.unpack(conn)[0], sec * 1_000_000_000 + nsec, chunk[pos:pos + size]


def _record(chunk: memoryview, entry: Any, conn: Any, connmap: dict[int, Any], hint: list[Any]) -> memoryview:
    """The bytes of ``entry``'s message record: :func:`_fast_record` when it accepts the record and it matches
    the index, else :func:`_slow_record` (which raises what rosbags raises, or agrees)."""
    fast = _fast_record(chunk, entry.offset, hint)
    if fast is not None and connmap.get(fast[0]) is conn and fast[1] == entry.time:
        return fast[2]
    return memoryview(_slow_record(chunk, entry, conn, connmap))


def _slow_record(chunk: bytes | memoryview, entry: Any, conn: Any, connmap: dict[int, Any]) -> bytes:
    """The message data record of ``entry`` read the way rosbags reads it (its errors and checks)."""
    from rosbags.rosbag1.reader import Header, RecordType, read_bytes, read_uint32

    bio = BytesIO(chunk)
    bio.seek(entry.offset)
    while True:
        header = Header.read(bio)
        op = header.get_uint8("op")
        if op != RecordType.CONNECTION:
            break
        bio.seek(read_uint32(bio), os.SEEK_CUR)
    if op != RecordType.MSGDATA:
        raise ValueError("expected a message data record at the indexed offset")
    data = read_bytes(bio, read_uint32(bio))
    if connmap.get(header.get_uint32("conn")) is not conn or header.get_time("time") != entry.time:
        raise ValueError("the message record does not match the bag's index (connection or time)")
    return data


def _load_chunk(reader: Any, pos: int, mapped: memoryview | None) -> tuple[memoryview, bool]:
    """The decompressed bytes of the chunk at ``pos``, and whether they are a view of the mapped file (an
    uncompressed chunk of a mapped bag)."""
    from rosbags.rosbag1.reader import Compression, decompressors, read_bytes

    head = reader.chunks[pos]
    plain = head.decompressor is decompressors[Compression.NONE.value]
    if mapped is not None and head.datapos + head.datasize <= len(mapped):
        raw = mapped[head.datapos:head.datapos + head.datasize]
        return (raw, True) if plain else (memoryview(head.decompressor(raw.tobytes())), False)
    reader.bio.seek(head.datapos)
    return memoryview(head.decompressor(read_bytes(reader.bio, head.datasize))), False


def iterate_ros1(reader: Any, connections: Collection[Any], damage: list[Damage],
                 mapped: memoryview | None = None) -> Iterator[tuple[Any, int, bytes | memoryview]]:
    """(connection, log time ns, raw bytes) of ``connections`` in one rosbags ROS1 ``Reader``, in time order.

    ``mapped`` (the bag's bytes, memory-mapped read-only) lets the messages of uncompressed chunks be passed
    on as views of the file, without a copy; a message of a decompressed chunk is copied out as ``bytes``, so
    that what a caller keeps does not hold on to whole chunks in memory. Each record is parsed by
    :func:`_fast_record`, and by rosbags' own record reader when that does not accept it, so every check and
    error message is rosbags'. Damaged chunks and message records are appended to ``damage`` (see the module
    docstring) instead of raising.
    """
    connmap = {c.id: c for c in reader.connections}
    wanted = {c.id: c for c in connections}
    bad: dict[int, Damage] = {}
    dead: set[int] = set()  # chunks that do not decompress
    cache: tuple[int, memoryview | None, bool] = (-1, None, False)
    hint: list[Any] = []  # the record layout that matched last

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

    # rosbags keeps each connection's index sorted by time: a stable sort of them all is their merge (equal
    # times in connection order), and cheaper than heapq.merge item by item
    merged = sorted([(e, cid) for cid in wanted for e in reader.indexes[cid]], key=lambda x: x[0].time)
    for entry, cid in merged:
        conn = wanted[cid]
        pos = entry.chunk_pos
        if pos in dead:
            lose(entry, conn, None)  # the chunk did not decompress: all of its messages are lost
            continue
        try:
            if cache[0] != pos:
                try:
                    cache = (pos, *_load_chunk(reader, pos, mapped))
                except Exception:
                    dead.add(pos)
                    raise
            chunk = cache[1]
            assert chunk is not None
            data = _record(chunk, entry, conn, connmap, hint)
        except Exception as err:  # noqa: BLE001 - any failure of one chunk or record is that chunk's damage
            lose(entry, conn, err)
            continue
        yield conn, entry.time, data if cache[2] else data.tobytes()
