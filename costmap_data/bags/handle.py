"""The open-log handle every reader returns (:class:`BagReader`), its records, and the one translation of a
library's failure on a log into a clear :class:`BagReadError`.

Shared by the normal readers (:mod:`costmap_data.bags.reader`) and the recovery readers
(:mod:`costmap_data.bags.salvage`), which build the same handle.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from costmap_data.bags.discover import BagKind, BagSource
from costmap_data.bags.ros1chunks import Damage
from costmap_data.errors import BagError


class BagReadError(BagError):
    """A log cannot be opened or read (truncated, empty, corrupt, unsupported format, not ROS)."""


@dataclass(frozen=True)
class TopicMeta:
    """A topic as the log's metadata or index describes it. ``count`` is what the log says it holds."""

    topic: str
    msgtype: str
    count: int


class RawMessage(NamedTuple):
    """One serialised message: ``log_time_ns`` is the recorder's receive time (int ns since the epoch). A named
    tuple: one is made per message read, and a frozen dataclass costs twice as much to make."""

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes | memoryview


@dataclass
class BagReader:
    """An open log. ``topics`` maps topic name -> :class:`TopicMeta`; ``warnings`` are notes for the report.

    ``damage`` lists the damaged parts met while iterating (ROS1 chunks; filled as :meth:`messages` runs).
    """

    source: BagSource
    topics: dict[str, TopicMeta]
    is_ros1: bool
    iterate: Callable[[Collection[str] | None], Iterator[RawMessage]]
    decode: Callable[[bytes | memoryview, str], Any]
    warnings: list[str] = field(default_factory=list)
    damage: list[Damage] = field(default_factory=list)

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Messages of ``topics`` (all when ``None``) in log-time order; read errors become BagReadError."""
        try:
            yield from self.iterate(topics)
        except BagError:
            raise
        except Exception as err:  # noqa: BLE001 - a library failure on damaged input (AssertionError too)
            raise explain(self.source, err) from err

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> Any:
        """Decode one message to rosbags' message class (raises the library's error when it cannot)."""
        return self.decode(data, msgtype)


_PARSE_ERRORS = (AssertionError, OverflowError, struct.error, KeyError, IndexError, ValueError, UnicodeDecodeError)
"""What a parser raises on damaged bytes (a length field of garbage, a record cut short)."""


def _holds(source: BagSource, suffix: str) -> bool:
    """Whether ``source`` is or holds a storage file ending in ``suffix`` (``".mcap"``, ``".db3"``)."""
    return any(p.suffix == suffix or (p.is_dir() and any(p.glob("*" + suffix))) for p in source.paths)


def explain(source: BagSource, err: BaseException) -> BagReadError:
    """Turn a library error into one clear sentence about ``source`` with what to do."""
    text = " ".join(str(a) for a in err.args) if err.args else type(err).__name__
    low = text.lower()
    if "seems to be empty" in low or "empty file" in low:
        msg, hint = "the file is empty (0 bytes)", "the recording never started or was not copied; copy it again"
    elif "index looks damaged" in low or "header could not be read" in low or "unexpected end" in low:
        msg = f"the bag is truncated or its index is damaged ({text})"
        hint = "copy the file again, or repair a copy with `rosbag reindex` (ROS1) / `ros2 bag reindex` (ROS2)"
    elif isinstance(err, _PARSE_ERRORS) and source.kind is BagKind.ros1:
        detail = f"{type(err).__name__}: {text}" if err.args else type(err).__name__
        msg = f"the bag's index is damaged: one of its records does not parse ({detail})"
        hint = "copy the file again, or repair a copy with `rosbag reindex` (it rebuilds the index from the chunks)"
    elif "magic is invalid" in low and source.kind is BagKind.ros1:
        msg = "not a ROS1 bag: the file does not start with '#ROSBAG V2.0' (garbage, or another format named .bag)"
        hint = "copy the file again; a .bag must be a ROS1 bag written by rosbag record"
    elif ("end magic" in low or "magic is invalid" in low or type(err).__module__.startswith("mcap")
          or (isinstance(err, _PARSE_ERRORS) and _holds(source, ".mcap"))):
        msg = f"the MCAP file is truncated or corrupt ({type(err).__name__}: {text})"
        hint = "copy it again; `mcap recover` (the MCAP CLI) can salvage the messages of a cut-off recording"
    elif "hash mismatch" in low:
        msg = f"a message definition does not match the checksum recorded with it, e.g. an empty definition ({text})"
        hint = "the messages cannot be decoded safely; re-record the bag or repair its connection headers"
    elif "serialization format" in low:
        msg = f"unsupported serialization format ({text}); only 'cdr' (ROS 2) and ROS1 are readable"
        hint = "record with a standard rmw middleware or convert the bag with `ros2 bag convert`"
    elif "metadata" in low and "missing" in low:
        msg, hint = f"the rosbag2 metadata is incomplete ({text})", "run `ros2 bag reindex` on the folder"
    elif "database disk image is malformed" in low or "not a database" in low:
        msg, hint = f"the SQLite storage file is corrupt ({text})", "copy it again; a cut-off copy cannot be read"
    elif isinstance(err, _PARSE_ERRORS) and _holds(source, ".db3"):
        msg = (f"the SQLite storage file is damaged: one of its topic or message records does not parse "
               f"({type(err).__name__}: {text[:120]})")
        hint = "copy it again; the damaged rows cannot be read, and a good copy reads in full"
    else:
        msg = f"cannot be read: {type(err).__name__}: {text}"
        hint = "check that it is a complete ROS1 bag, rosbag2 recording or ROS MCAP file; copy it again if cut off"
    return BagReadError(msg, path=source.root, hint=hint)
