"""A ROS1 bag read without its index: the chunks are found by walking the file's records from the start.

A bag cut off while recording (or a truncated copy) has no index at its end, and a damaged index makes rosbags
refuse the whole file, although every chunk before the damage is intact. :func:`scan_ros1` walks the records
(``header_len, header, data_len, data``) from the bag header on, decompresses each chunk once and indexes its
connection and message records; damage (a chunk that does not decompress, records that do not parse, the file
ending inside a record) becomes a :class:`~costmap_data.bags.ros1chunks.Damage` and the walk resynchronises on
the next chunk header. :class:`ScannedBag` then yields the messages in log-time order, one chunk decompressed at
a time, like rosbags' reader. The same as ``rosbag reindex`` does, without writing a repaired copy.
"""

from __future__ import annotations

import bz2
import struct
from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from costmap_data.bags.ros1chunks import Damage

_U32 = struct.Struct("<I")
MAX_HEADER = 1 << 20
"""A record header longer than this is garbage (real ones are < 1 KiB, a connection's < 64 KiB)."""


@dataclass(frozen=True)
class ScannedConnection:
    """A connection record: id, topic, ROS1 type name, md5sum and message definition text."""

    cid: int
    topic: str
    msgtype: str
    md5sum: str
    msgdef: str


@dataclass
class ScannedBag:
    """What a walk over a ROS1 bag found: connections, per message (time, chunk position, offset, connection)."""

    path: Path
    connections: dict[int, ScannedConnection] = field(default_factory=dict)
    index: list[tuple[int, int, int, int]] = field(default_factory=list)  # (time ns, chunk pos, offset, conn)
    chunks: dict[int, tuple[int, int, str]] = field(default_factory=dict)  # pos -> (data pos, size, compression)
    damage: list[Damage] = field(default_factory=list)

    def counts(self) -> Counter[int]:
        """Messages found per connection id."""
        return Counter(cid for _t, _p, _o, cid in self.index)

    def messages(self, wanted: Collection[int]) -> Iterator[tuple[int, int, bytes]]:
        """(connection id, log time ns, raw bytes) of the ``wanted`` connections, in time order."""
        pick = sorted((e for e in self.index if e[3] in wanted), key=lambda e: e[0])
        cached: tuple[int, bytes] = (-1, b"")
        with open(self.path, "rb") as fh:
            for stamp, pos, offset, cid in pick:
                if cached[0] != pos:
                    datapos, size, compression = self.chunks[pos]
                    fh.seek(datapos)
                    cached = (pos, _decompress(fh.read(size), compression))
                data = cached[1]
                (n,) = _U32.unpack_from(data, offset)
                yield cid, stamp, data[offset + 4:offset + 4 + n]


def _decompress(data: bytes, compression: str) -> bytes:
    if compression == "none":
        return data
    if compression == "bz2":
        return bz2.decompress(data)
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _fields(header: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos = 0
    while pos < len(header):
        (n,) = _U32.unpack_from(header, pos)
        pos += 4
        if pos + n > len(header):
            raise ValueError("a header field runs past its header")
        name, sep, value = header[pos:pos + n].partition(b"=")
        if not sep:
            raise ValueError("a header field has no '='")
        out[name.decode("ascii")] = value
        pos += n
    return out


def _record(buf: bytes | BinaryIO, pos: int, end: int) -> tuple[dict[str, bytes], int, int, int]:
    """(header fields, data position, data length, next record position) of the record at ``pos``."""
    head = _read(buf, pos, 4, end)
    (hlen,) = _U32.unpack(head)
    if hlen > MAX_HEADER:
        raise ValueError(f"record header length {hlen} is not plausible")
    fields = _fields(_read(buf, pos + 4, hlen, end))
    (dlen,) = _U32.unpack(_read(buf, pos + 4 + hlen, 4, end))
    datapos = pos + 8 + hlen
    if datapos + dlen > end:
        raise EOFError(f"a record at byte {pos} runs past the end ({datapos + dlen} > {end})")
    return fields, datapos, dlen, datapos + dlen


def _read(buf: bytes | BinaryIO, pos: int, n: int, end: int) -> bytes:
    if pos + n > end:
        raise EOFError(f"the data ends at byte {end}, inside a record at byte {pos}")
    if isinstance(buf, bytes):
        return buf[pos:pos + n]
    buf.seek(pos)
    return buf.read(n)


def _op(fields: dict[str, bytes]) -> int:
    op = fields.get("op", b"")
    if len(op) != 1:
        raise ValueError("a record without a one-byte op field")
    return op[0]


def scan_ros1(path: Path) -> ScannedBag:
    """Walk every record of the ROS1 bag at ``path`` (see the module docstring)."""
    bag = ScannedBag(Path(path))
    size = bag.path.stat().st_size
    with open(bag.path, "rb") as fh:
        magic = fh.readline()
        if not magic.startswith(b"#ROSBAG V2.0"):
            raise ValueError("not a ROS1 bag (no '#ROSBAG V2.0' line)")
        pos = len(magic)
        while pos < size:
            try:
                fields, datapos, dlen, nxt = _record(fh, pos, size)
                op = _op(fields)
            except (ValueError, EOFError, struct.error, UnicodeDecodeError) as err:
                resume = _resync(fh, pos + 1, size)
                bag.damage.append(Damage(str(bag.path), (pos, resume), (0, 0), Counter(), _text(err)))
                pos = resume
                continue
            if op == 5:  # chunk
                _scan_chunk(bag, fh, pos, fields, datapos, dlen)
            elif op == 7:  # a connection record of the index section
                _connection(bag, fields, fh, datapos, dlen)
            pos = nxt
    return bag


def _scan_chunk(bag: ScannedBag, fh: BinaryIO, pos: int, fields: dict[str, bytes], datapos: int, dlen: int) -> None:
    compression = fields.get("compression", b"none").decode("ascii", "replace")
    fh.seek(datapos)
    try:
        data = _decompress(fh.read(dlen), compression)
    except Exception as err:  # noqa: BLE001 - lz4/bz2 raise several types on damaged data
        bag.damage.append(Damage(str(bag.path), (pos, datapos + dlen), (0, 0), Counter(), _text(err)))
        return
    bag.chunks[pos] = (datapos, dlen, compression)
    inner = 0
    while inner < len(data):
        try:
            rec, rpos, rlen, nxt = _record(data, inner, len(data))
            op = _op(rec)
            if op == 7:
                _connection(bag, rec, data, rpos, rlen)
            elif op == 2:
                sec, nsec = struct.unpack("<II", rec["time"])
                bag.index.append((sec * 1_000_000_000 + nsec, pos, rpos - 4, _U32.unpack(rec["conn"])[0]))
        except (ValueError, EOFError, struct.error, KeyError, UnicodeDecodeError) as err:
            bag.damage.append(Damage(str(bag.path), (pos, datapos + dlen), (0, 0), Counter(),
                                     f"records of the chunk stop parsing at its byte {inner}: {_text(err)}"))
            return
        inner = nxt


def _connection(bag: ScannedBag, fields: dict[str, bytes], src: bytes | BinaryIO, datapos: int, dlen: int) -> None:
    cid = _U32.unpack(fields["conn"])[0]
    if cid in bag.connections:
        return
    info = _fields(_read(src, datapos, dlen, datapos + dlen))
    text = {k: v.decode("utf-8", "replace") for k, v in info.items()}
    msgtype = text.get("type", "")
    pkg, _, name = msgtype.partition("/")
    bag.connections[cid] = ScannedConnection(cid, fields["topic"].decode("utf-8", "replace"),
                                             f"{pkg}/msg/{name}" if name else msgtype, text.get("md5sum", ""),
                                             text.get("message_definition", ""))


def _resync(fh: BinaryIO, start: int, size: int) -> int:
    """Position of the next plausible chunk record after ``start`` (``size`` when there is none)."""
    step = 1 << 20
    pos = start
    while pos < size:
        fh.seek(pos)
        window = fh.read(step + 64)
        at = window.find(b"op=\x05")
        while at >= 0:
            for back in range(8, 72):  # the record starts a few header fields before its op field
                cand = pos + at - back
                if cand < start:
                    break
                try:
                    fields, _d, _n, _x = _record(fh, cand, size)
                    if _op(fields) == 5:
                        return cand
                except (ValueError, EOFError, struct.error, UnicodeDecodeError):
                    continue
            at = window.find(b"op=\x05", at + 1)
        pos += step
    return size


def _text(err: BaseException) -> str:
    text = " ".join(str(a) for a in err.args) if err.args else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__
