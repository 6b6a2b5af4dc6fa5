"""Stages killed (SIGKILL) at several points leave nothing that looks like output, and the rerun takes over the
dead run's lock and gives the same bytes as an uninterrupted run; a second run started while the first is in
flight is refused with the first one's process id, and the first then finishes normally."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from costmap_data.label.missing import unsynced_runs
from costmap_data.shards.validate import validate_path
from costmap_data.stage import OUTPUT_LOCK, OutputBusyError
from tests.reliability.damage import sha256_tree

CHILD = r"""
import importlib, json, os, sys, time
from pathlib import Path
target, flag, go, spec = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]), json.loads(sys.argv[4])
mod_name, attr = target.rsplit(":", 1)
owner = importlib.import_module(mod_name)
*path, fn_name = attr.split(".")
for part in path:  # "Class.method"
    owner = getattr(owner, part)
orig = getattr(owner, fn_name)
def paused(*a, **k):
    if not flag.exists():
        flag.write_text(str(os.getpid()))
        while not go.exists():
            time.sleep(0.02)
    return orig(*a, **k)
setattr(owner, fn_name, paused)
from tests.reliability.test_kill_overlap import run_stage
run_stage(spec)
"""


def run_stage(spec: dict) -> None:  # type: ignore[type-arg]
    """Run one stage from a JSON-able spec (in this process or in the child)."""
    data = Path(spec["data"])
    if spec["stage"] == "extract":
        from costmap_data.bags.config import ExtractConfig
        from costmap_data.bags.extract import extract

        result = extract([Path(p) for p in spec["logs"]], data, ExtractConfig(), workers=1)
        assert not result.failed, result.failed
    elif spec["stage"] == "sync":
        from costmap_data.sync.config import SyncConfig
        from costmap_data.sync.sync import sync

        sync(data, SyncConfig(survey=spec["survey"], extrinsics=spec["rig"] + "/extrinsics.yaml", workers=1))
    else:
        from costmap_data.label.config import LabelConfig
        from costmap_data.label.label import LabelInputs, label

        label(LabelInputs(data, Path(spec["survey"]), Path(spec["rig"]) / "camera.yaml",
                          Path(spec["rig"]) / "extrinsics.yaml"),
              LabelConfig(workers=1, input_size=(96, 64), output_size=(24, 16)))


def _start(target: str, spec: dict, tmp: Path) -> tuple[subprocess.Popen, Path]:  # type: ignore[type-arg]
    flag, go = tmp / f"flag-{time.monotonic_ns()}", tmp / f"go-{time.monotonic_ns()}"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2]), "OMP_NUM_THREADS": "1"}
    child = subprocess.Popen([sys.executable, "-c", CHILD, target, str(flag), str(go), json.dumps(spec)], env=env)
    end = time.monotonic() + 60
    while not flag.exists():
        assert child.poll() is None, f"the child ended (rc {child.returncode}) before reaching {target}"
        assert time.monotonic() < end
        time.sleep(0.02)
    return child, go


def _tree(data: Path, name: str) -> dict[str, str]:
    return sha256_tree(data / name, skip=("stage.json",))


@pytest.fixture(scope="module")
def pipeline(tiny_logs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:  # type: ignore[type-arg]
    """Specs of the three stages and the trees an uninterrupted run gives."""
    synth = tiny_logs["ros2"].parents[1]
    data = tmp_path_factory.mktemp("reference") / "DATA"
    spec = {"logs": [str(tiny_logs["ros1"])], "survey": str(synth / "survey" / "track.geojson"),
            "rig": str(synth / "rig"), "data": str(data)}
    trees = {}
    for stage, folder in (("extract", "raw"), ("sync", "synced"), ("label", "labeled")):
        run_stage({**spec, "stage": stage})
        trees[folder] = _tree(data, folder)
    return {"spec": spec, "trees": trees, "reference": data}


KILLS = [
    ("extract", "costmap_data.bags.frames:FrameSink._flush", "raw"),   # shards being written
    ("extract", "costmap_data.bags.extract:_swap", "raw"),             # all written, not yet in place
    ("sync", "costmap_data.shards.writer:_fsync", "synced"),           # poses.h5 written under its temporary name
    ("sync", "costmap_data.sync.plot:plot_run", "synced"),             # poses.h5 in place, stage not recorded
    ("label", "costmap_data.label.manifest:write_manifest", "labeled"),  # runs labelled, manifest not written
]


@pytest.mark.parametrize(("stage", "target", "folder"), KILLS, ids=[f"{s}-{t.split(':')[1]}" for s, t, _ in KILLS])
def test_killed_stage_leaves_no_valid_looking_output_and_rerun_is_identical(
        pipeline: dict, tmp_path: Path, stage: str, target: str, folder: str) -> None:  # type: ignore[type-arg]
    data = tmp_path / "DATA"
    spec = {**pipeline["spec"], "data": str(data)}
    before = {"extract": [], "sync": ["raw"], "label": ["raw", "synced"]}[stage]
    for name in before:  # the earlier stages' outputs, as an uninterrupted run left them
        shutil.copytree(pipeline["reference"] / name, data / name)
    run_stage({**spec, "stage": stage})  # uninterrupted, here (shards record their inputs' absolute paths)
    reference = _tree(data, folder)
    shutil.rmtree(data / folder)
    (data / "manifest.json").unlink(missing_ok=True)
    child, _go = _start(target, {**spec, "stage": stage}, tmp_path)
    child.send_signal(signal.SIGKILL)
    child.wait()
    out = data / folder
    assert json.loads((out / OUTPUT_LOCK).read_text())["pid"] == child.pid  # the dead run's lock is left
    if stage == "extract":  # no run folder in place, only the temporary
        assert not [p for p in out.iterdir() if not p.name.startswith(".")]
    elif stage == "sync":  # label would refuse: the run's sync is not complete
        assert list(unsynced_runs(data)) == ["log"]
    else:
        assert not (data / "manifest.json").exists()
    run_stage({**spec, "stage": stage})  # takes over the stale lock, removes the temporaries, finishes
    assert _tree(data, folder) == reference
    assert not [p for p in data.rglob(".*")], "temporaries or locks left behind"
    assert not [f for f, problems in validate_path(data).items() if problems]


def test_overlapping_runs_second_refused_first_completes(pipeline: dict, tmp_path: Path) -> None:  # type: ignore[type-arg]
    data = tmp_path / "DATA"
    spec = {**pipeline["spec"], "data": str(data), "stage": "extract"}
    child, go = _start("costmap_data.bags.extract:_swap", spec, tmp_path)
    try:
        with pytest.raises(OutputBusyError, match=f"is being written by process {child.pid} \\(extract"):
            run_stage(spec)
        assert any(p.name.endswith(".tmp") for p in (data / "raw").iterdir())  # the first run's work is intact
    finally:
        go.write_text("go")
    assert child.wait(timeout=60) == 0
    assert _tree(data, "raw") == pipeline["trees"]["raw"]
    assert not (data / "raw" / OUTPUT_LOCK).exists()
