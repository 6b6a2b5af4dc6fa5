"""Messages of a damaged rosbag2 sqlite3 file, read row by row around its damaged pages.

rosbags opens a ``.db3`` with queries that touch every page of the ``messages`` table (counts per topic), so one
damaged page makes the whole recording unreadable. :func:`salvage_sqlite` instead walks the table's rowids in
order (``WHERE id > ? LIMIT n``); where a query fails, it probes further ids (doubling the step, then halving it
back) to find the next readable row, and records the skipped rowid range as damage. Each message's data is read
again by rowid when it is yielded, in timestamp order; a row whose data does not read is one lost message.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from costmap_data.bags.ros1chunks import Damage

BLOCK = 512


@dataclass
class SalvagedDb:
    """Topics (id -> (name, type, serialization format)), the readable rows and the damage found."""

    path: Path
    conn: Any
    topics: dict[int, tuple[str, str, str]]
    index: list[tuple[int, int, int]] = field(default_factory=list)  # (timestamp, rowid, topic id)
    damage: list[Damage] = field(default_factory=list)

    def counts(self) -> Counter[int]:
        """Readable rows per topic id."""
        return Counter(tid for _t, _r, tid in self.index)

    def messages(self, wanted: Collection[int]) -> Iterator[tuple[int, int, bytes]]:
        """(topic id, timestamp ns, data) of the ``wanted`` topics in timestamp order."""
        import apsw

        for stamp, rowid, tid in sorted(e for e in self.index if e[2] in wanted):
            try:
                row = self.conn.execute("SELECT data FROM messages WHERE id = ?", (rowid,)).fetchone()
            except apsw.Error as err:
                self._lose(rowid, rowid, stamp, tid, err)
                continue
            if row is None:
                continue
            yield tid, stamp, bytes(row[0])

    def _lose(self, first: int, last: int, stamp: int, tid: int, err: BaseException) -> None:
        name = self.topics.get(tid, (f"topic {tid}", "", ""))[0]
        self.damage.append(Damage(str(self.path), (0, 0), (stamp, stamp), Counter({name: 1}),
                                  f"{type(err).__name__}: {err}", where=f"row {first} of {self.path}"))


def salvage_sqlite(db: Path) -> SalvagedDb:
    """Open ``db`` read-only and index every readable row (see the module docstring)."""
    import apsw

    conn: Any = apsw.Connection(f"file:{db}?immutable=1", flags=apsw.SQLITE_OPEN_READONLY | apsw.SQLITE_OPEN_URI)
    try:
        topics = {int(r[0]): (str(r[1]), str(r[2]), str(r[3]))
                  for r in conn.execute("SELECT id, name, type, serialization_format FROM topics")}
    except apsw.Error:
        conn.close()
        raise
    out = SalvagedDb(Path(db), conn, topics)
    last = 0
    while True:
        try:
            rows = conn.execute("SELECT id, topic_id, timestamp FROM messages WHERE id > ? ORDER BY id LIMIT ?",
                                (last, BLOCK)).fetchall()
        except apsw.Error as err:  # somewhere in the next BLOCK rows: go row by row up to the damage
            got = _readable(conn, last + 1)
            if got is None:
                break
            if got >= 0:
                try:
                    row = conn.execute("SELECT id, topic_id, timestamp FROM messages WHERE id = ?", (got,)).fetchone()
                except apsw.Error:
                    row = None
                if row is not None:  # else the table's pages disagree about this row: skip it
                    out.index.append((int(row[2]), int(row[0]), int(row[1])))
                last = got
                continue
            resume = _next_readable(conn, last)
            where = f"rows {last + 1}-{resume - 1 if resume else 'end'} of {db}"
            out.damage.append(Damage(str(db), (0, 0), (0, 0), Counter(), f"{type(err).__name__}: {err}",
                                     where=where))
            if resume is None:
                break
            last = resume - 1
            continue
        if not rows:
            break
        out.index.extend((int(ts), int(rid), int(tid)) for rid, tid, ts in rows)
        last = int(rows[-1][0])
    return out


def _readable(conn: Any, rowid: int) -> int | None:
    """The first rowid >= ``rowid`` whose row reads (``-1`` when the query fails there, ``None`` past the end)."""
    import apsw

    try:
        row = conn.execute("SELECT id, topic_id, timestamp FROM messages WHERE id >= ? ORDER BY id LIMIT 1",
                           (rowid,)).fetchone()
    except apsw.Error:
        return -1
    return None if row is None else int(row[0])


def _next_readable(conn: Any, last: int) -> int | None:
    """The first readable rowid after a failure just past ``last`` (``None`` if nothing after it reads)."""
    step = 1
    while step < 1 << 40:
        got = _readable(conn, last + step)
        if got is None:
            return None
        if got >= 0:  # narrow down: the smallest probe in (last + step / 2, last + step] that reads
            lo, hi = last + step // 2 + 1, last + step
            best = got
            while lo < hi:
                mid = (lo + hi) // 2
                probe = _readable(conn, mid)
                if probe is not None and probe >= 0:
                    best, hi = probe, mid
                else:
                    lo = mid + 1
            return best
        step *= 2
    return None
