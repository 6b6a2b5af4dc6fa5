"""Same inputs and config give byte-identical outputs (sha256 over the output trees of two runs of extract, sync
and label in the same place), and every output respects the umask (0644 / 0755 under 022)."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.reliability.damage import sha256_tree


@pytest.fixture
def umask_022() -> Iterator[None]:
    old = os.umask(0o022)
    yield
    os.umask(old)


def _stages(tiny_logs: dict[str, Path], data: Path) -> dict[str, Callable[[], object]]:
    from costmap_data.bags.config import ExtractConfig
    from costmap_data.bags.extract import extract
    from costmap_data.label.config import LabelConfig
    from costmap_data.label.label import LabelInputs, label
    from costmap_data.sync.config import SyncConfig
    from costmap_data.sync.sync import sync

    synth = tiny_logs["ros2"].parents[1]  # the synth output folder: survey/ and rig/
    survey, rig = synth / "survey" / "track.geojson", synth / "rig"
    return {
        "raw": lambda: extract([tiny_logs["ros1"], tiny_logs["mcap"]], data, ExtractConfig(), workers=1),
        "synced": lambda: sync(data, SyncConfig(survey=survey, extrinsics=rig / "extrinsics.yaml", workers=1)),
        "labeled": lambda: label(LabelInputs(data, survey, rig / "camera.yaml", rig / "extrinsics.yaml"),
                                 LabelConfig(workers=1, input_size=(96, 64), output_size=(24, 16))),
    }


def test_rerun_gives_identical_bytes_and_umask_modes(tiny_logs: dict[str, Path], tmp_path: Path,
                                                     umask_022: None) -> None:
    data = tmp_path / "DATA"
    for name, run in _stages(tiny_logs, data).items():
        run()
        first = sha256_tree(data / name)
        manifest = (data / "manifest.json").read_bytes() if name == "labeled" else b""
        shutil.rmtree(data / name)
        (data / "manifest.json").unlink(missing_ok=True)
        run()
        skip = ("stage.json",)  # it records when the stage ran (identical under SOURCE_DATE_EPOCH: below)
        assert sha256_tree(data / name, skip) == {k: v for k, v in first.items() if Path(k).name not in skip}, name
        assert len(first) >= 3
        if name == "labeled":
            assert (data / "manifest.json").read_bytes() == manifest
    modes = {p.relative_to(data): p.stat().st_mode & 0o777 for p in data.rglob("*")}
    assert {m for p, m in modes.items() if (data / p).is_file()} == {0o644}, modes
    assert {m for p, m in modes.items() if (data / p).is_dir()} == {0o755}, modes
    assert not [p for p in data.rglob(".*")], "temporaries or lock files left behind"


def test_source_date_epoch_makes_stage_records_identical(tiny_logs: dict[str, Path], tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    data = tmp_path / "DATA"
    extract = _stages(tiny_logs, data)["raw"]
    extract()
    first = sha256_tree(data / "raw")
    shutil.rmtree(data / "raw")
    extract()
    assert sha256_tree(data / "raw") == first
    assert any(k.endswith("stage.json") for k in first)
