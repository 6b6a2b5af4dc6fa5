"""One writer per output folder: a second run is refused with who holds it, a dead holder's lock is taken over,
and nothing is left behind by a clean finish."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from costmap_data.stage import LOCK_FILE, OUTPUT_LOCK, OutputBusyError, StageRun, output_lock

HOLD = """
import sys, time
from pathlib import Path
from costmap_data.stage import output_lock
with output_lock(Path(sys.argv[1]), "extract"):
    Path(sys.argv[2]).write_text("held")
    time.sleep(60)
"""


def _wait_for(path: Path, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while not path.exists():
        assert time.monotonic() < end, f"{path} did not appear"
        time.sleep(0.02)


def test_second_writer_refused_then_dead_holder_taken_over(tmp_path: Path) -> None:
    folder, flag = tmp_path / "DATA" / "raw", tmp_path / "held"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(folder), str(flag)])
    try:
        _wait_for(flag)
        with pytest.raises(OutputBusyError) as err, output_lock(folder, "extract"):
            pass
        text = str(err.value)
        assert f"is being written by process {holder.pid} (extract" in text and " since 20" in text
        assert str(folder) in text and err.value.exit_code == 10
    finally:
        holder.kill()  # SIGKILL: no clean-up runs, the lock file stays with the dead pid
        holder.wait()
    assert json.loads((folder / OUTPUT_LOCK).read_text())["pid"] == holder.pid
    with output_lock(folder, "extract"):  # stale: taken over
        assert json.loads((folder / OUTPUT_LOCK).read_text())["pid"] == os.getpid()
    assert not (folder / OUTPUT_LOCK).exists()


def test_lock_is_reentrant_and_removed_on_error(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), output_lock(tmp_path, "sync"):
        with output_lock(tmp_path, "sync"):
            pass
        assert (tmp_path / OUTPUT_LOCK).exists()
        raise RuntimeError("stage failed")
    assert not (tmp_path / OUTPUT_LOCK).exists()


def test_stage_record_leaves_no_lock_file(tmp_path: Path) -> None:
    run = StageRun(tmp_path, "extract", {"a": 1}, [])
    run.mark_item("x", [])
    run.complete({"n": 1})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stage.json"]
    assert not (tmp_path / LOCK_FILE).exists()
