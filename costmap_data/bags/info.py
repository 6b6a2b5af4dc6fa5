"""What a log holds: per topic the type, count, rate, time span and gaps, and the topics extract would use.

Times are log (receive) times in int ns; nothing is deserialised, so ``info`` is as fast as reading the log.
A *gap* is a pause between consecutive messages longer than ``gap_factor`` median periods.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from costmap_data.bags.config import InfoConfig
from costmap_data.bags.detect import RoleChoice, choose_roles
from costmap_data.bags.discover import BagSource
from costmap_data.bags.reader import open_bag


@dataclass
class TopicStats:
    """One topic. ``messages`` is what the log's metadata/index says; ``read`` what the reader yielded."""

    topic: str
    msgtype: str
    messages: int
    read: int
    start_ns: int | None
    end_ns: int | None
    rate_hz: float | None
    median_period_ns: int | None
    gaps: int
    max_gap_ns: int | None


@dataclass
class BagInfo:
    """A log's summary, as ``costmap-data info`` prints it (and ``--json`` writes it)."""

    source: str
    run_id: str
    kind: str
    topics: list[TopicStats]
    roles: dict[str, dict[str, Any]]
    start_ns: int | None
    end_ns: int | None
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def topic_stats(topic: str, msgtype: str, messages: int, times_ns: np.ndarray, gap_factor: float) -> TopicStats:
    """Stats of one topic from its log times (int64 ns, any order)."""
    t = np.sort(np.asarray(times_ns, dtype=np.int64))
    if t.size == 0:
        return TopicStats(topic, msgtype, messages, 0, None, None, None, None, 0, None)
    start, end = int(t[0]), int(t[-1])
    if t.size < 2:
        return TopicStats(topic, msgtype, messages, 1, start, end, None, None, 0, None)
    dt = np.diff(t)
    median = int(np.median(dt))
    rate = (t.size - 1) / ((end - start) * 1e-9) if end > start else None
    gaps = int(np.count_nonzero(dt > gap_factor * median)) if median > 0 else 0
    return TopicStats(topic, msgtype, messages, int(t.size), start, end, rate, median, gaps, int(dt.max()))


def role_dict(choices: dict[str, RoleChoice]) -> dict[str, dict[str, Any]]:
    """Roles as plain dicts (topic, type, how chosen, other candidates)."""
    return {
        role: {"topic": c.topic, "msgtype": c.msgtype, "how": c.how, "candidates": list(c.candidates)}
        for role, c in choices.items()
    }


def bag_info(
    source: BagSource, config: InfoConfig, progress: Callable[[int, int], None] | None = None
) -> BagInfo:
    """Summarise ``source``; raises :class:`~costmap_data.bags.reader.BagReadError` when it cannot be read.

    ``progress(done, total)`` is called every few thousand messages.
    """
    with open_bag(source, config.typestore) as reader:
        choices = choose_roles(reader.topics, config.topics, label=source.label, include=config.include_topics,
                               exclude=config.exclude_topics)
        total = sum(t.count for t in reader.topics.values())
        times: dict[str, list[int]] = {name: [] for name in reader.topics}
        done = 0
        for msg in reader.messages():
            times.setdefault(msg.topic, []).append(msg.log_time_ns)
            done += 1
            if progress is not None and done % 4096 == 0:
                progress(done, total)
        if progress is not None:
            progress(done, total)
        stats = []
        warnings = list(reader.warnings)
        for name, meta in reader.topics.items():
            st = topic_stats(name, meta.msgtype, meta.count, np.asarray(times.get(name, []), np.int64),
                             config.gap_factor)
            stats.append(st)
            if st.read < st.messages:
                warnings.append(
                    f"{name}: the log's metadata promises {st.messages} messages but the reader yielded {st.read}"
                    " (e.g. a QoS or type mismatch between metadata and storage)"
                )
    starts = [s.start_ns for s in stats if s.start_ns is not None]
    ends = [s.end_ns for s in stats if s.end_ns is not None]
    if not starts:
        warnings.append("the log holds no messages")
    return BagInfo(
        source=source.label, run_id=source.run_id, kind=source.kind.value, topics=stats,
        roles=role_dict(choices), start_ns=min(starts) if starts else None, end_ns=max(ends) if ends else None,
        warnings=warnings,
    )
