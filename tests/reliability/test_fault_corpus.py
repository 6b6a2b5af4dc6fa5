"""The fault-injection corpus: ~90 damaged copies of tiny ROS1, rosbag2 sqlite3 and MCAP logs (random bytes at 7
places x 3 sizes, zeroed index and connection records, 7 truncations) extracted together with undamaged logs.

No traceback, every failure one line naming its log, the undamaged logs always complete, and nothing lost or
corrupted without a warning, except JPEG damage that libjpeg itself decodes without any complaint (the Huffman
code resynchronised): such frames are counted and bounded here, and reported in BENCHMARKS.md.
"""

from __future__ import annotations

from pathlib import Path

from tests.reliability.corpus import cases, run_corpus, table
from tests.reliability.damage import Clean


def test_damaged_corpus(tiny_logs: dict[str, Path], clean: dict[str, Clean], tmp_path: Path) -> None:
    chosen = cases(tuple(tiny_logs), seeds=1)
    tallies = run_corpus(tiny_logs, clean, tmp_path, chosen)  # raises on a traceback or an incomplete good log
    print(table(tallies))
    assert sum(t.cases for t in tallies.values()) == len(chosen) >= 90
    for fmt, t in tallies.items():
        assert t.unclear_errors == 0, (fmt, t.errors)
        assert t.clear_errors + t.recovered_reported + t.unaffected + t.silent == t.cases
        # the only silent outcome left: a frame whose damage no decoder reports (tiny 96x64 JPEGs make it
        # likelier than real camera frames); everything else lost is warned about
        assert t.silent == t.logs_with_corrupt_kept, fmt
        assert t.logs_with_corrupt_kept <= 3, fmt
    assert tallies["ros1"].recovered_reported >= 5  # damaged chunks: the rest of the log is read
