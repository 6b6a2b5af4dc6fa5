"""A writer killed with SIGKILL mid-shard leaves nothing that reads as a shard; a rerun completes the set."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from costmap_data.shards.layout import FRAMES
from costmap_data.shards.reader import list_shards, open_shard
from costmap_data.shards.validate import validate_path, validate_shard

CHILD = r"""
import sys
from pathlib import Path
import numpy as np
from costmap_data.shards.writer import ShardSetWriter

folder, mode = Path(sys.argv[1]), sys.argv[2]
attrs = {"topic": "/camera/image/compressed", "msgtype": "sensor_msgs/msg/CompressedImage", "frame_id": "cam"}
w = ShardSetWriter(folder, "frames-{index:05d}.h5", "costmap-data/raw-frames", config={"k": 1}, inputs=[],
                   attrs=attrs, max_shard_frames=4, buffer_bytes=1)
def frame(i):
    return {"stamp_ns": np.int64(i), "header_stamp_ns": np.int64(i), "log_time_ns": np.int64(i + 5),
            "image": bytes([i % 256]) * (100 + i), "image_format": "jpeg", "width": np.int32(8), "height": np.int32(6)}
for i in range(10):                      # two finished shards (temporaries) + 2 frames flushed into the third
    w.append(frame(i))
if mode == "finish":
    w.close()
    print("DONE", flush=True)
else:
    print("READY", flush=True)
    i = 10
    while True:                          # keep writing into the open shard until killed
        w.append(frame(i))
        i += 1
"""


def _run(folder: Path, mode: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(folder), mode], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def test_sigkill_mid_shard_leaves_no_valid_shard_and_rerun_completes(tmp_path: Path) -> None:
    child = _run(tmp_path, "kill")
    assert child.stdout is not None
    line = child.stdout.readline()
    assert line.strip() == "READY", child.stderr.read() if child.stderr else ""
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=60)
    assert child.returncode == -signal.SIGKILL

    left = sorted(tmp_path.iterdir())
    assert len(left) >= 3 and all(p.name.startswith(".frames-") and p.name.endswith(".tmp") for p in left)
    assert list_shards(tmp_path, FRAMES) == []
    for p in left:
        problems = validate_shard(p)
        assert problems, f"{p} validates although its writer was killed"
    results = validate_path(tmp_path)  # no *.h5 at all; the temporaries are reported
    assert sorted(results) == [str(p) for p in left]
    assert all("leftover temporary of an interrupted write (not a shard)" in v[0] for v in results.values())

    rerun = _run(tmp_path, "finish")
    out, err = rerun.communicate(timeout=120)
    assert rerun.returncode == 0 and out.strip() == "DONE", err
    shards = list_shards(tmp_path, FRAMES)
    assert [p.name for p in shards] == ["frames-00000.h5", "frames-00001.h5", "frames-00002.h5"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [p.name for p in shards]  # temporaries cleaned up
    results = validate_path(tmp_path)
    assert all(v == [] for v in results.values()) and len(results) == 3
    stamps = np.concatenate([open_shard(p).read("stamp_ns") for p in shards])
    np.testing.assert_array_equal(stamps, np.arange(10))
