"""Readers of last resort for logs that rosbags refuses or stops reading: which one fits, and how to go on.

- ROS1 without a usable index: :mod:`costmap_data.bags.ros1scan` (walks the records, like ``rosbag reindex``).
- rosbag2 sqlite3 with damaged pages: :mod:`costmap_data.bags.sqlite_salvage` (row by row around them).
- rosbag2 MCAP with a damaged summary or record: :mod:`costmap_data.bags.mcapscan` (chunk by chunk).

Each returns a :class:`~costmap_data.bags.reader.BagReader` with a warning saying what happened and the damage
found, or raises the original error when it finds nothing readable (so the message stays the clearest one).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Collection, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from costmap_data.bags.discover import BagKind, BagSource
from costmap_data.bags.handle import _PARSE_ERRORS, BagReader, RawMessage, TopicMeta
from costmap_data.bags.ros1chunks import Damage


def open_salvaged(source: BagSource, paths: list[Path], default: Any, err: BaseException,
                  stack: ExitStack) -> BagReader | None:
    """A salvaging reader for ``source`` after rosbags failed to open it with ``err``, or ``None`` if none fits."""
    if source.kind is BagKind.ros1 and len(paths) == 1 and _index_trouble(err):
        return _open_scanned(source, paths[0], default, err)
    db = _single_storage(source, ".db3")
    if db is not None and "database" in str(err).lower():
        return _open_salvaged(source, db, default, err, stack)
    mcap = _single_storage(source, ".mcap")
    if mcap is not None:
        return _open_mcap_scanned(source, mcap, default, err)
    return None


def continue_salvaged(source: BagSource, default: Any, err: BaseException, wanted: Collection[str] | None,
                      done: tuple[int, Counter[str]], warnings: list[str],
                      damage: list[Damage]) -> Iterator[RawMessage]:
    """The messages after those rosbags yielded before failing with ``err`` (``done``: the last log time and
    how many of each topic it yielded at it), from a salvaging reader; re-raises ``err`` when none fits."""
    with ExitStack() as stack:
        try:
            salvaged = open_salvaged(source, list(source.paths), default, err, stack)
        except Exception:  # noqa: BLE001 - nothing readable: the original error is the one to report
            salvaged = None
        if salvaged is None:
            raise err
        warnings.extend(salvaged.warnings)
        last, at_last = done
        skip = Counter(at_last)
        for msg in salvaged.iterate(wanted):
            if msg.log_time_ns < last:
                continue
            if msg.log_time_ns == last and skip[msg.topic] > 0:
                skip[msg.topic] -= 1
                continue
            yield msg
        damage.extend(salvaged.damage)


def _index_trouble(err: BaseException) -> bool:
    """Whether rosbags refused a ROS1 bag for its index (missing, cut off, damaged) rather than for its content."""
    low = str(err).lower()
    if any(k in low for k in ("magic is invalid", "seems to be empty", "hash mismatch", "encryption", "version")):
        return False
    return isinstance(err, _PARSE_ERRORS) or "index" in low or "header could not be read" in low or \
        "not indexed" in low or "unexpected" in low or "could not be" in low


def _open_scanned(source: BagSource, path: Path, default: Any, why: BaseException) -> BagReader:
    """A ROS1 bag whose index cannot be used, read by walking its records (:mod:`costmap_data.bags.ros1scan`)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from costmap_data.bags.ros1scan import scan_ros1

    try:
        bag = scan_ros1(path)
    except (OSError, ValueError):
        raise why from None
    if not bag.index:  # not one whole chunk: the original error says it best (truncated / index damaged)
        raise why
    own = get_typestore(Stores.EMPTY)
    for conn in bag.connections.values():
        if conn.msgdef and conn.msgtype not in own.fielddefs:
            try:
                own.register(get_types_from_msg(conn.msgdef, conn.msgtype))
            except Exception:  # noqa: BLE001, S112 - a damaged definition: the default type store decodes it
                continue
    counts = bag.counts()
    topics: dict[str, TopicMeta] = {}
    for cid, conn in sorted(bag.connections.items()):
        prev = topics.get(conn.topic)
        topics[conn.topic] = TopicMeta(conn.topic, conn.msgtype, counts[cid] + (prev.count if prev else 0))

    def iterate(wanted: Collection[str] | None) -> Iterator[RawMessage]:
        ids = {cid: c for cid, c in bag.connections.items() if wanted is None or c.topic in wanted}
        for cid, stamp, data in bag.messages(ids):
            yield RawMessage(ids[cid].topic, ids[cid].msgtype, stamp, data)

    def decode(data: bytes | memoryview, msgtype: str) -> Any:
        return (own if msgtype in own.fielddefs else default).deserialize_ros1(data, msgtype)

    text = " ".join(str(a) for a in why.args) if why.args else type(why).__name__
    note = (f"the bag's index is missing or damaged ({text}): read by walking its records, as `rosbag reindex` "
            f"does ({len(bag.chunks)} chunk(s), {len(bag.index)} message(s) found)")
    return BagReader(source, dict(sorted(topics.items())), True, iterate, decode,
                     [*([source.note] if source.note else []), note], bag.damage)


def _single_db3(source: BagSource) -> Path | None:
    """The one uncompressed ``.db3`` of a rosbag2 source, or ``None`` (split, compressed or not sqlite3)."""
    return _single_storage(source, ".db3")


def _single_storage(source: BagSource, suffix: str) -> Path | None:
    """The one uncompressed storage file (``suffix``) of a rosbag2 source, or ``None``."""
    if source.kind not in (BagKind.rosbag2, BagKind.rosbag2_files):
        return None
    files = [f for p in source.paths for f in ([p] if p.is_file() else sorted(p.glob("*")))]
    found = [f for f in files if f.suffix == suffix]
    if len(found) != 1 or any(f.name.endswith(".zstd") for f in files):
        return None
    meta = found[0].parent / "metadata.yaml"
    if meta.is_file() and "compression_format: ''" not in meta.read_text(encoding="utf-8", errors="replace"):
        return None
    return found[0]


def _open_mcap_scanned(source: BagSource, path: Path, default: Any, why: BaseException) -> BagReader:
    """A rosbag2 MCAP that rosbags refuses, read chunk by chunk (:mod:`costmap_data.bags.mcapscan`)."""
    from costmap_data.bags.mcapscan import scan_mcap

    try:
        bag = scan_mcap(path)
    except (OSError, ValueError):
        raise why from None
    if not bag.index or any(enc != "cdr" for _t, _s, enc in bag.channels.values()):
        raise why
    promised, found = _promised_counts(path), bag.counts()
    topics: dict[str, TopicMeta] = {}
    for cid, (topic, msgtype, _e) in sorted(bag.channels.items()):
        prev = topics.get(topic)
        count = found[cid] + (prev.count if prev else 0)
        topics[topic] = TopicMeta(topic, msgtype, max(count, promised.get(topic, 0)))

    text = " ".join(str(a) for a in why.args) if why.args else type(why).__name__
    note = (f"the MCAP file's summary or records are damaged ({type(why).__name__}: {text}): read chunk by chunk "
            f"({len(bag.chunks)} chunk(s), {len(bag.index)} message(s) found)")
    return _cdr_reader(source, topics, bag.channels, bag.messages, default, note, bag.damage)


def _cdr_reader(source: BagSource, topics: dict[str, TopicMeta], channels: dict[int, tuple[str, str, str]],
                messages: Callable[[dict[int, Any]], Iterator[tuple[int, int, bytes]]], default: Any, note: str,
                damage: list[Damage]) -> BagReader:
    """The :class:`BagReader` of a salvaged CDR log: ``channels`` id -> (topic, msgtype, format), ``messages``
    yields ``(id, log_time_ns, data)`` of the given ids in log-time order."""

    def iterate(wanted: Collection[str] | None) -> Iterator[RawMessage]:
        ids = {k: c for k, c in channels.items() if wanted is None or c[0] in wanted}
        for k, stamp, data in messages(ids):
            yield RawMessage(ids[k][0], ids[k][1], stamp, data)

    def decode(data: bytes | memoryview, msgtype: str) -> Any:
        return default.deserialize_cdr(data, msgtype)

    return BagReader(source, dict(sorted(topics.items())), False, iterate, decode,
                     [*([source.note] if source.note else []), note], damage)


def _promised_counts(db: Path) -> dict[str, int]:
    """topic -> message count that ``metadata.yaml`` beside ``db`` promises (empty when there is none)."""
    import yaml

    try:
        info = yaml.safe_load((db.parent / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        return {t["topic_metadata"]["name"]: int(t["message_count"]) for t in info["topics_with_message_count"]}
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        return {}


def _open_salvaged(source: BagSource, db: Path, default: Any, why: BaseException,
                   stack: ExitStack) -> BagReader:
    """A rosbag2 sqlite3 file rosbags refuses as damaged, read row by row (:mod:`costmap_data.bags.sqlite_salvage`)."""
    import apsw

    from costmap_data.bags.sqlite_salvage import salvage_sqlite

    try:
        bag = salvage_sqlite(db)
    except apsw.Error:
        raise why from None
    stack.callback(bag.conn.close)
    if not bag.index or any(fmt != "cdr" for _n, _t, fmt in bag.topics.values()):
        raise why
    promised, found = _promised_counts(db), bag.counts()
    topics = {name: TopicMeta(name, msgtype, max(promised.get(name, 0), found[tid]))
              for tid, (name, msgtype, _f) in sorted(bag.topics.items())}

    text = " ".join(str(a) for a in why.args) if why.args else type(why).__name__
    note = (f"the sqlite3 file is damaged ({text}): read row by row around the damaged pages "
            f"({len(bag.index)} message(s) readable)")
    return _cdr_reader(source, topics, bag.topics, bag.messages, default, note, bag.damage)


