"""A 2-process torchrun run on the CPU (gloo): it completes and both ranks end with identical weights."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import torch

from costmap_data.inference import Predictor
from costmap_data.train.checkpoint import load_checkpoint
from costmap_data.train.loop import param_digest


def test_torchrun_two_processes_on_cpu(labeled_data: Path, tmp_path: Path) -> None:
    entry = tmp_path / "entry.py"
    entry.write_text("from costmap_data.cli.main import main\nmain()\n")
    cfg = tmp_path / "train.yaml"
    cfg.write_text("threads: 1\ntensorboard: false\nval_every: 3\nbatch_size: 4\nwarmup: 1\n")
    run = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("RANK", None)
    env.pop("WORLD_SIZE", None)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", str(entry),
           "train", str(labeled_data), "--out", str(run), "--preset", "tiny", "--iterations", "6", "--workers", "0",
           "--device", "cpu", "--config", str(cfg)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, check=False)
    if proc.returncode != 0:
        # The launch failed once in ~5 full-suite runs on the shared 2-core machine and never alone (the standalone
        # rendezvous picks a free port at start-up); one clean retry, with the first failure shown in the summary.
        warnings.warn(f"torchrun failed once, retrying: {proc.stderr[-1500:]}", stacklevel=1)
        shutil.rmtree(run, ignore_errors=True)
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    summary = json.loads((run / "train_result.json").read_text())
    assert summary["world_size"] == 2 and summary["steps"] == 6
    digests = summary["param_digests"]
    assert len(digests) == 2 and digests[0] == digests[1]  # each rank hashed its own final weights
    model = Predictor.load(run, device="cpu", which="last").model
    assert param_digest(model) == digests[0]  # rank 0 wrote exactly those weights
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["step"]) for r in rows if r["phase"] == "val"] == [3, 6]  # one writer: no duplicated rows
    assert len(rows) == 3  # log_every 10: only the last step's train row, plus the 2 validation rows
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ckpt["step"] == 6 and not any(k.startswith("module.") for k in ckpt["model"])
    assert all(torch.isfinite(v).all() for v in ckpt["model"].values())
