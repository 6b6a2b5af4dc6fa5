"""The stage runner: fingerprint, skip when done, resume item by item, restart on change."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from pydantic import Field

from costmap_data.config import StageConfig
from costmap_data.errors import InputError
from costmap_data.stage import STAGE_FILE, StageRun


class _Cfg(StageConfig):
    scale: float = Field(1.0, description="A scale.")
    name: str = Field("a", description="A name.")


def _inputs(tmp_path: Path) -> list[Path]:
    bag = tmp_path / "in" / "run1.bag"
    bag.parent.mkdir(parents=True, exist_ok=True)
    bag.write_bytes(b"x" * 10)
    folder = tmp_path / "in" / "run2"
    folder.mkdir(exist_ok=True)
    (folder / "metadata.yaml").write_text("a: 1\n")
    (folder / "run2_0.db3").write_bytes(b"db")
    return [bag, folder]


def _stage(out: Path, inputs: list[Path], done: list[str], items: list[str], cfg: _Cfg, fail_at: str | None = None):
    """A toy stage: writes one file per item, records progress, may fail at an item."""
    run = StageRun(out, "toy", cfg, inputs)
    if run.up_to_date:
        return run, "skipped"
    for item in items:
        if run.item_done(item):
            continue
        if item == fail_at:
            raise RuntimeError(f"killed at {item}")
        out.mkdir(parents=True, exist_ok=True)
        out_file = out / f"{item}.txt"
        out_file.write_text(item)
        done.append(item)
        run.mark_item(item, [out_file])
    run.complete({"items": len(items)})
    return run, "ran"


def test_repeated_run_is_a_no_op_and_says_so(tmp_path: Path) -> None:
    inputs, out, done = _inputs(tmp_path), tmp_path / "out", []
    run, status = _stage(out, inputs, done, ["a", "b"], _Cfg())
    assert status == "ran" and done == ["a", "b"]
    rec = json.loads((out / STAGE_FILE).read_text())
    assert rec["complete"] is True and rec["summary"] == {"items": 2} and rec["fingerprint"] == run.fingerprint
    assert rec["items"]["a"]["outputs"] == ["a.txt"] and rec["config"] == {"name": "a", "scale": 1.0}
    again, status = _stage(out, inputs, done, ["a", "b"], _Cfg())
    assert status == "skipped" and done == ["a", "b"]
    assert again.reason == "up to date"
    assert "is up to date" in again.skip_message and "nothing to do" in again.skip_message


def test_interrupted_run_resumes_without_redoing_items(tmp_path: Path) -> None:
    inputs, out, done = _inputs(tmp_path), tmp_path / "out", []
    with pytest.raises(RuntimeError):
        _stage(out, inputs, done, ["a", "b", "c"], _Cfg(), fail_at="c")
    assert done == ["a", "b"]
    probe = StageRun(out, "toy", _Cfg(), inputs)
    assert not probe.up_to_date and probe.item_done("a") and not probe.item_done("c")
    assert probe.reason.startswith("interrupted earlier (2 item(s) done")
    _, status = _stage(out, inputs, done, ["a", "b", "c"], _Cfg())
    assert status == "ran" and done == ["a", "b", "c"]
    assert StageRun(out, "toy", _Cfg(), inputs).up_to_date


def test_changed_config_input_or_missing_output_reruns(tmp_path: Path) -> None:
    inputs, out, done = _inputs(tmp_path), tmp_path / "out", []
    first, _ = _stage(out, inputs, done, ["a"], _Cfg())
    changed = StageRun(out, "toy", _Cfg(scale=2.0), inputs)
    assert changed.fingerprint != first.fingerprint and not changed.up_to_date
    assert not changed.item_done("a") and changed.reason == "changed: config"
    assert StageRun(out, "toy", {"name": "a", "scale": 1.0}, inputs).fingerprint == first.fingerprint
    assert StageRun(out, "other", _Cfg(), inputs).reason.startswith("changed: stage")
    # an input file rewritten (size/mtime) or a file added to an input folder changes the fingerprint
    (inputs[1] / "extra.mcap").write_bytes(b"m")
    assert StageRun(out, "toy", _Cfg(), inputs).reason == "changed: inputs"
    (inputs[1] / "extra.mcap").unlink()
    assert StageRun(out, "toy", _Cfg(), inputs).up_to_date
    os.utime(inputs[0], ns=(1, 1))
    assert not StageRun(out, "toy", _Cfg(), inputs).up_to_date
    assert StageRun(out, "toy", _Cfg(), inputs, hash_inputs=True).fingerprint != first.fingerprint
    # a deleted output makes the stage run again, and only the missing item is redone
    _stage(out, inputs, done, ["a", "b"], _Cfg())
    (out / "b.txt").unlink()
    probe = StageRun(out, "toy", _Cfg(), inputs)
    assert not probe.up_to_date and probe.reason == "some recorded outputs are missing"
    done.clear()
    _stage(out, inputs, done, ["a", "b"], _Cfg())
    assert done == ["b"]


def test_content_hash_ignores_touch_and_stage_record_is_robust(tmp_path: Path) -> None:
    inputs, out = _inputs(tmp_path), tmp_path / "out"
    run = StageRun(out, "toy", _Cfg(), inputs, hash_inputs=True)
    run.complete()
    os.utime(inputs[0], ns=(5, 5))
    assert StageRun(out, "toy", _Cfg(), inputs, hash_inputs=True).up_to_date
    (out / STAGE_FILE).write_text("{not json")
    broken = StageRun(out, "toy", _Cfg(), inputs, hash_inputs=True)
    assert not broken.up_to_date and broken.reason == "no stage.json yet"
    with pytest.raises(InputError, match="stage input not found"):
        StageRun(out, "toy", _Cfg(), [tmp_path / "missing.bag"])


def _mark_many(args: tuple[str, list[str], str]) -> None:
    out, inputs, prefix = args
    run = StageRun(Path(out), "toy", _Cfg(), [Path(p) for p in inputs])
    for i in range(15):
        run.mark_item(f"{prefix}{i}")


def test_worker_processes_mark_items_concurrently_without_losing_any(tmp_path: Path) -> None:
    import multiprocessing

    inputs, out = [str(p) for p in _inputs(tmp_path)], str(tmp_path / "out")
    with multiprocessing.get_context("fork").Pool(2) as pool:
        pool.map(_mark_many, [(out, inputs, "a"), (out, inputs, "b")])
    run = StageRun(out, "toy", _Cfg(), inputs)
    assert sorted(run.items) == sorted([f"a{i}" for i in range(15)] + [f"b{i}" for i in range(15)])
    assert not run.up_to_date and all(run.item_done(f"b{i}") for i in range(15))


def test_moving_the_whole_tree_or_a_sibling_temporary_keeps_the_fingerprint(tmp_path: Path) -> None:
    import shutil

    tree = tmp_path / "a"
    inputs = _inputs(tree)
    run = StageRun(tree / "out", "toy", _Cfg(), inputs)
    sibling = StageRun(tree / ".out.123.tmp", "toy", _Cfg(), inputs)  # written aside, renamed when done
    assert sibling.fingerprint == run.fingerprint
    run.complete()
    moved = tmp_path / "b"
    shutil.copytree(tree, moved)  # copytree keeps mtimes (copy2)
    inputs_b = [moved / p.relative_to(tree) for p in inputs]
    assert StageRun(moved / "out", "toy", _Cfg(), inputs_b).up_to_date
    assert not StageRun(moved / "out", "toy", _Cfg(), inputs_b[:1]).up_to_date
