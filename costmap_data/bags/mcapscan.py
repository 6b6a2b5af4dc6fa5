"""A rosbag2 MCAP file read without its summary, chunk by chunk, skipping damaged records.

rosbags reads an MCAP through its summary section and record lengths; one garbage length (``OverflowError``) or a
damaged summary refuses the whole file. :func:`scan_mcap` walks the records from the start instead (opcode u8,
length u64, content), decompresses each chunk (checking its CRC when the writer recorded one) and indexes its
schema, channel and message records; a record that does not parse becomes a
:class:`~costmap_data.bags.ros1chunks.Damage` and the walk resynchronises on the next chunk whose header and CRC
are consistent. Messages are then yielded in log-time order, one chunk decompressed at a time.
"""

from __future__ import annotations

import struct
import zlib
from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from costmap_data.bags.ros1chunks import Damage

MAGIC = b"\x89MCAP0\r\n"
CHUNK, SCHEMA, CHANNEL, MESSAGE, FOOTER = 0x06, 0x03, 0x04, 0x05, 0x02


@dataclass
class ScannedMcap:
    """Channels (id -> (topic, schema name, message encoding)), per message (time, chunk pos, offset, length,
    channel) and the damage found."""

    path: Path
    channels: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    schemas: dict[int, str] = field(default_factory=dict)
    index: list[tuple[int, int, int, int, int]] = field(default_factory=list)
    chunks: dict[int, tuple[int, int, str]] = field(default_factory=dict)  # pos -> (records pos, size, compression)
    damage: list[Damage] = field(default_factory=list)

    def counts(self) -> Counter[int]:
        """Messages found per channel id."""
        return Counter(e[4] for e in self.index)

    def messages(self, wanted: Collection[int]) -> Iterator[tuple[int, int, bytes]]:
        """(channel id, log time ns, data) of the ``wanted`` channels in log-time order."""
        cached: tuple[int, bytes] = (-1, b"")
        with open(self.path, "rb") as fh:
            for stamp, pos, offset, length, cid in sorted(e for e in self.index if e[4] in wanted):
                if cached[0] != pos:
                    rpos, size, compression = self.chunks[pos]
                    fh.seek(rpos)
                    cached = (pos, _decompress(fh.read(size), compression))
                yield cid, stamp, cached[1][offset:offset + length]


def _decompress(data: bytes, compression: str) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        from backports import zstd

        return bytes(zstd.decompress(data))
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    if pos + 4 + n > len(buf):
        raise ValueError("a string runs past its record")
    return buf[pos + 4:pos + 4 + n].decode("utf-8"), pos + 4 + n


def _chunk(fh: BinaryIO, pos: int, size: int) -> tuple[int, int, str, int, int] | None:
    """(records pos, records size, compression, uncompressed size, crc) of a plausible chunk at ``pos``."""
    fh.seek(pos)
    head = fh.read(9 + 28)
    if len(head) < 37 or head[0] != CHUNK:
        return None
    (length,) = struct.unpack_from("<Q", head, 1)
    if pos + 9 + length > size or length < 40:
        return None
    _start, _end, usize, crc = struct.unpack_from("<QQQI", head, 9)
    fh.seek(pos + 9 + 28)
    (clen,) = struct.unpack("<I", fh.read(4))
    if clen > 16:
        return None
    compression = fh.read(clen).decode("ascii", "replace")
    (rlen,) = struct.unpack("<Q", fh.read(8))
    rpos = pos + 9 + 28 + 4 + clen + 8
    if rpos + rlen != pos + 9 + length or compression not in ("", "zstd", "lz4"):
        return None
    return rpos, rlen, compression, usize, crc


def scan_mcap(path: Path) -> ScannedMcap:
    """Walk every record of the MCAP file at ``path`` (see the module docstring)."""
    bag = ScannedMcap(Path(path))
    size = bag.path.stat().st_size
    with open(bag.path, "rb") as fh:
        if fh.read(8) != MAGIC:
            raise ValueError("not an MCAP file (bad magic)")
        pos = 8
        while pos + 9 <= size:
            fh.seek(pos)
            op = fh.read(1)[0]
            (length,) = struct.unpack("<Q", fh.read(8))
            nxt = pos + 9 + length
            if op == FOOTER:
                break
            chunk = _chunk(fh, pos, size) if op == CHUNK else None
            if nxt > size or (op == CHUNK and chunk is None) or op == 0 or op > 0x0F:
                resume = _resync(fh, pos + 1, size)
                bag.damage.append(Damage(str(bag.path), (pos, resume), (0, 0), Counter(),
                                         f"record at byte {pos} (opcode {op:#x}, length {length}) does not parse"))
                pos = resume
                continue
            if chunk is not None:
                _index_chunk(bag, fh, pos, chunk)
            elif op in (SCHEMA, CHANNEL) and length < 1 << 20:  # written before the chunks or in the summary
                try:
                    _definition(bag, op, fh.read(length))
                except (ValueError, struct.error, UnicodeDecodeError):
                    pass  # a damaged copy of a record that the chunks repeat
            pos = nxt
    return bag


def _index_chunk(bag: ScannedMcap, fh: BinaryIO, pos: int, chunk: tuple[int, int, str, int, int]) -> None:
    rpos, rlen, compression, usize, crc = chunk
    fh.seek(rpos)
    try:
        data = _decompress(fh.read(rlen), compression)
        if len(data) != usize or (crc and zlib.crc32(data) != crc):
            raise ValueError("the chunk's size or CRC does not match its records")
    except Exception as err:  # noqa: BLE001 - zstd/lz4 raise several types on damaged data
        bag.damage.append(Damage(str(bag.path), (pos, rpos + rlen), (0, 0), Counter(), f"{type(err).__name__}: {err}"))
        return
    bag.chunks[pos] = (rpos, rlen, compression)
    inner = 0
    try:
        while inner + 9 <= len(data):
            op = data[inner]
            (length,) = struct.unpack_from("<Q", data, inner + 1)
            body, inner = data[inner + 9:inner + 9 + length], inner + 9 + length
            if len(body) != length:
                raise ValueError("a record runs past its chunk")
            if op in (SCHEMA, CHANNEL):
                _definition(bag, op, body)
            elif op == MESSAGE:
                cid, _seq, log_time = struct.unpack_from("<HIQ", body, 0)
                start = inner - length + 22
                bag.index.append((log_time, pos, start, length - 22, cid))
    except (ValueError, struct.error, UnicodeDecodeError) as err:
        bag.damage.append(Damage(str(bag.path), (pos, rpos + rlen), (0, 0), Counter(),
                                 f"records of the chunk stop parsing: {type(err).__name__}: {err}"))


def _definition(bag: ScannedMcap, op: int, body: bytes) -> None:
    if op == SCHEMA:
        (sid,) = struct.unpack_from("<H", body, 0)
        bag.schemas.setdefault(sid, _string(body, 2)[0])
    else:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, at = _string(body, 4)
        encoding, _ = _string(body, at)
        bag.channels.setdefault(cid, (topic, bag.schemas.get(sid, ""), encoding))


def _resync(fh: BinaryIO, start: int, size: int) -> int:
    """Position of the next chunk record after ``start`` whose header adds up (``size`` when there is none)."""
    step = 1 << 20
    pos = start
    while pos < size:
        fh.seek(pos)
        window = fh.read(step)
        at = window.find(bytes([CHUNK]))
        while at >= 0:
            if _chunk(fh, pos + at, size) is not None:
                return pos + at
            at = window.find(bytes([CHUNK]), at + 1)
        pos += step
    return size
