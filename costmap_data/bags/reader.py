"""One reading interface over every kind of log, with errors that say what is wrong and what to do.

:func:`open_bag` opens a :class:`~costmap_data.bags.discover.BagSource` and yields a :class:`BagReader`:

- ROS1 bags, rosbag2 folders and bare rosbag2 storage files go through rosbags' ``AnyReader`` (with a default
  type store for logs that embed no definitions). Bare files compressed per file (``*.db3.zstd``) are
  decompressed into a temporary folder first; per-message zstd compression without ``metadata.yaml`` is
  recognised by the zstd frame magic (a CDR message never starts with it) and undone message by message.
- ROS1-profile MCAP files (which rosbags does not read) go through the ``mcap`` library; their embedded ROS1
  definitions are registered into a rosbags type store, so messages decode to the same classes.

Every failure of the underlying libraries becomes a :class:`BagReadError` naming the file and what to do. ROS1
bags are read chunk by chunk (:mod:`costmap_data.bags.ros1chunks`): a chunk that does not decompress or parse
costs its messages, recorded in :attr:`BagReader.damage`, and the rest of the log is still read.
"""

from __future__ import annotations

import functools
import heapq
import shutil
import tempfile
from collections import Counter
from collections.abc import Collection, Iterator, Mapping
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, BinaryIO

from costmap_data.bags.discover import BagKind, BagSource, mcap_profile
from costmap_data.bags.handle import (  # re-exported: the handle and its errors live in bags/handle.py
    BagReader,
    BagReadError,
    RawMessage,
    TopicMeta,
    explain,
)
from costmap_data.bags.ros1chunks import Damage, iterate_ros1
from costmap_data.errors import BagError

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"

CHASSIS_STATE_MSG = """\
std_msgs/Header header
float64 steering
float64 throttle
float64 frontBrake
string steeringCommander
string throttleCommander
string frontBrakeCommander
bool autonomousEnabled
bool runstopMotionEnabled
"""
"""``autorally_msgs/msg/chassisState`` (AutoRally's chassis report), added to every default type store."""

EXTRA_TYPES = {"autorally_msgs/msg/chassisState": CHASSIS_STATE_MSG}


def default_typestore_name(typestore: str, is_ros1: bool) -> str:
    """Resolve ``"auto"`` to ``ros1_noetic`` / ``ros2_humble``."""
    if typestore != "auto":
        return typestore
    return "ros1_noetic" if is_ros1 else "ros2_humble"


@functools.lru_cache(maxsize=8)
def shared_typestore(name: str) -> Any:
    """:func:`make_typestore`, built once per process; callers must not register types into it."""
    return make_typestore(name)


def make_typestore(name: str) -> Any:
    """A rosbags type store (``Stores`` value ``name``) plus the project's extra types (AutoRally chassis)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores(name))
    types: dict[str, Any] = {}
    for msgtype, text in EXTRA_TYPES.items():
        if msgtype not in store.fielddefs:
            types.update(get_types_from_msg(text, msgtype))
    store.register(types)
    return store


def _not_ros(source: BagSource) -> BagReadError:
    path = source.paths[0]
    profile = mcap_profile(path) if path.is_file() else None
    if profile is not None:
        what = f"MCAP profile {profile!r}, expected 'ros1' or 'ros2'"
    elif path.is_file() and path.stat().st_size == 0:
        what = "an empty file"
    else:
        what = "expected a ROS1 .bag, a rosbag2 folder (metadata.yaml) or a ROS .db3/.mcap file"
    return BagReadError(
        f"not a ROS bag ({what})", path=source.root,
        hint="it was not written by a ROS recorder; convert it to a ROS bag or leave it out of the inputs",
    )


@contextmanager
def open_bag(source: BagSource, typestore: str = "auto",
             maps: Mapping[str, memoryview] | None = None) -> Iterator[BagReader]:
    """Open ``source`` for reading; raise :class:`BagReadError` when it cannot be read.

    ``maps`` (path -> :func:`map_file`) lends the reader files the caller has already memory-mapped (a ROS1 bag
    maps its file itself otherwise)."""
    if source.kind is BagKind.not_ros:
        raise _not_ros(source)
    with ExitStack() as stack:
        try:
            if source.kind is BagKind.mcap_ros1:
                reader = _open_mcap_ros1(source, typestore, stack)
            else:
                reader = _open_rosbags(source, typestore, stack, maps or {})
        except BagError:
            raise
        except Exception as err:  # noqa: BLE001 - a library failure on damaged input (AssertionError too)
            raise explain(source, err) from err
        yield reader


def _storage_paths(source: BagSource, stack: ExitStack) -> list[Path]:
    """Files for rosbags; ``*.zstd`` bare files are decompressed into a temporary folder first."""
    if source.kind is not BagKind.rosbag2_files or not any(p.name.endswith(".zstd") for p in source.paths):
        return list(source.paths)
    from backports import zstd  # rosbags' own dependency on Python < 3.14

    tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="costmap-bag-")))
    out = []
    for path in source.paths:
        target = tmp / path.name.removesuffix(".zstd")
        if path.name.endswith(".zstd"):
            with open(path, "rb") as raw, zstd.open(raw, "rb") as infile, open(target, "wb") as outfile:
                shutil.copyfileobj(infile, outfile, 1 << 20)
        else:
            shutil.copyfile(path, target)
        out.append(target)
    return out


def _open_rosbags(source: BagSource, typestore: str, stack: ExitStack, maps: Mapping[str, memoryview]) -> BagReader:
    from rosbags.highlevel import AnyReader

    is_ros1 = source.kind is BagKind.ros1
    default = shared_typestore(default_typestore_name(typestore, is_ros1))
    paths = _storage_paths(source, stack)
    if is_ros1 and any(p.is_file() and p.stat().st_size == 0 for p in paths):
        raise BagReadError("the file is empty (0 bytes)", path=source.root,
                           hint="the recording never started or was not copied; copy it again")
    reader = AnyReader(paths, default_typestore=default)
    try:
        stack.enter_context(reader)
    except Exception as err:
        from costmap_data.bags.salvage import open_salvaged

        salvaged = open_salvaged(source, paths, default, err, stack)
        if salvaged is None:
            raise
        return salvaged
    topics: dict[str, TopicMeta] = {}
    for conn in reader.connections:
        prev = topics.get(conn.topic)
        topics[conn.topic] = TopicMeta(conn.topic, conn.msgtype, conn.msgcount + (prev.count if prev else 0))
    bare = source.kind is BagKind.rosbag2_files

    damage: list[Damage] = []

    def iterate(wanted: Collection[str] | None) -> Iterator[RawMessage]:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        if is_ros1:
            yield from _ros1_messages(conns, damage, maps)
            return
        stream = reader.messages(connections=conns)
        last, at_last = -1, list[str]()  # the last log time yielded and the topics of its messages
        try:
            for conn, stamp, data in stream:
                if bare and data[:4] == ZSTD_MAGIC:
                    from backports import zstd

                    data = zstd.decompress(data)
                if stamp != last:
                    last, at_last = int(stamp), [conn.topic]
                else:
                    at_last.append(conn.topic)
                yield RawMessage(conn.topic, conn.msgtype, last, data)
        except Exception as err:  # noqa: BLE001 - a damaged rosbag2 file: go on with a salvaging reader
            from costmap_data.bags.salvage import continue_salvaged

            yield from continue_salvaged(source, default, err, wanted, (last, Counter(at_last)), warnings, damage)

    own = reader.typestore

    def decode(data: bytes | memoryview, msgtype: str) -> Any:
        store = own if msgtype in own.fielddefs else default
        if is_ros1:
            return store.deserialize_ros1(data, msgtype)
        return store.deserialize_cdr(data, msgtype)

    warnings = [source.note] if source.note else []
    if any(p.name.endswith(".zstd") for p in source.paths):
        warnings.append("storage files are zstd-compressed per file: decompressed to a temporary folder to read")
    return BagReader(source, dict(sorted(topics.items())), is_ros1, iterate, decode, warnings, damage)


def _ros1_messages(conns: list[Any], damage: list[Damage], maps: Mapping[str, memoryview]) -> Iterator[RawMessage]:
    """Messages of ``conns`` (rosbags ROS1 connections, of one or more files) in log-time order, read chunk by
    chunk (:func:`~costmap_data.bags.ros1chunks.iterate_ros1`; its damage recorded in ``damage``)."""
    owners = {id(c.owner): c.owner for c in conns}
    its = [iterate_ros1(o, [c for c in conns if c.owner is o], damage, maps.get(str(o.path)) or _mapped(o))
           for o in owners.values()]
    stream: Iterator[tuple[Any, int, Any]] = its[0] if len(its) == 1 else heapq.merge(*its, key=lambda x: x[1])
    for conn, stamp, data in stream:
        yield RawMessage(conn.topic, conn.msgtype, stamp, data)


def map_file(path: Path) -> memoryview | None:
    """A file's bytes, memory-mapped read-only (``None`` when it cannot be: empty, not a regular file).

    A file of at most a quarter of the machine's memory is mapped with ``MAP_POPULATE`` (Linux): its page table
    is filled in one call instead of one page fault per 64 KiB as it is read (5 % of header-mode extract on
    the bench's bag); the whole file is read anyway, for its digest."""
    import mmap
    import os

    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            populate = getattr(mmap, "MAP_POPULATE", 0)
            if populate and size <= _memory_bytes() // 4:
                return memoryview(mmap.mmap(fh.fileno(), 0, flags=mmap.MAP_SHARED | populate, prot=mmap.PROT_READ))
            return memoryview(mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ))
    except (OSError, ValueError):
        return None


def _memory_bytes() -> int:
    """Physical memory in bytes (0 when unknown)."""
    import os

    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return 0


def _mapped(owner: Any) -> memoryview | None:
    """The bytes of a rosbags ROS1 reader's open file, memory-mapped read-only (``None`` if it cannot be)."""
    import mmap

    try:
        return memoryview(mmap.mmap(owner.bio.fileno(), 0, access=mmap.ACCESS_READ))
    except (OSError, ValueError, AttributeError):  # e.g. an empty file, or a file object without a descriptor
        return None


def _ros2_name(name: str) -> str:
    """``sensor_msgs/Imu`` -> ``sensor_msgs/msg/Imu`` (rosbags' names, used for both ROS versions)."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else name


def _open_mcap_ros1(source: BagSource, typestore: str, stack: ExitStack) -> BagReader:
    from mcap.reader import make_reader
    from rosbags.typesys import get_types_from_msg

    path = source.paths[0]
    fh: BinaryIO = stack.enter_context(open(path, "rb"))
    mreader = make_reader(fh)
    summary = mreader.get_summary()
    store = make_typestore(default_typestore_name(typestore, True))
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    counts: dict[int, int] = {}
    if summary is not None:
        types: dict[str, Any] = {}
        for sid, schema in summary.schemas.items():
            name = _ros2_name(schema.name)
            schemas[sid] = name
            if schema.encoding == "ros1msg" and schema.data:
                types.update(get_types_from_msg(schema.data.decode("utf-8"), name))
        store.register(types)
        for cid, ch in summary.channels.items():
            if ch.message_encoding != "ros1":
                raise BagReadError(
                    f"channel {ch.topic!r} has message encoding {ch.message_encoding!r}; a ROS1 MCAP needs 'ros1'",
                    path=source.root, hint="convert the file with a ROS tool (e.g. `mcap convert`)",
                )
            channels[cid] = (ch.topic, schemas.get(ch.schema_id, ""))
        if summary.statistics is not None:
            counts = dict(summary.statistics.channel_message_counts)
    if summary is None or summary.statistics is None:  # no summary section: count by scanning
        counts = {}
        with open(path, "rb") as scan:
            for sch, channel, _message in make_reader(scan).iter_messages():
                counts[channel.id] = counts.get(channel.id, 0) + 1
                if channel.id not in channels:
                    name = _ros2_name(sch.name) if sch else ""
                    if sch is not None and sch.data and name not in store.fielddefs:
                        store.register(get_types_from_msg(sch.data.decode("utf-8"), name))
                    channels[channel.id] = (channel.topic, name)
    topics: dict[str, TopicMeta] = {}
    for cid, (topic, msgtype) in channels.items():
        prev = topics.get(topic)
        topics[topic] = TopicMeta(topic, msgtype, counts.get(cid, 0) + (prev.count if prev else 0))

    def iterate(wanted: Collection[str] | None) -> Iterator[RawMessage]:
        with open(path, "rb") as stream:
            it = make_reader(stream).iter_messages(topics=list(wanted) if wanted is not None else None)
            for schema, channel, message in it:
                name = _ros2_name(schema.name) if schema else channels.get(channel.id, ("", ""))[1]
                yield RawMessage(channel.topic, name, int(message.log_time), message.data)

    def decode(data: bytes | memoryview, msgtype: str) -> Any:
        return store.deserialize_ros1(data, msgtype)

    return BagReader(source, dict(sorted(topics.items())), True, iterate, decode,
                     ["ROS1-profile MCAP: read with the mcap library"])
