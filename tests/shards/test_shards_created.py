"""The shard root's created_ns: wall clock by default, the caller's stamp or SOURCE_DATE_EPOCH when given."""

import time
from pathlib import Path

import numpy as np
import pytest

from costmap_data.shards.reader import open_shard
from costmap_data.shards.writer import write_file


def _write(path: Path, **kw) -> int:
    write_file(path, "costmap-data/synced", config={}, inputs=[], datasets={"stamp_ns": np.arange(3)}, **kw)
    with open_shard(path) as shard:
        return int(shard.attrs["created_ns"])


def test_created_ns_defaults_to_now_and_can_be_fixed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    before = time.time_ns()
    assert _write(tmp_path / "a.h5") >= before
    assert _write(tmp_path / "b.h5", created_ns=1234) == 1234
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    assert _write(tmp_path / "c.h5") == 1_700_000_000_000_000_000
    _write(tmp_path / "d.h5")
    assert (tmp_path / "c.h5").read_bytes() == (tmp_path / "d.h5").read_bytes()
