"""label --truth: the synthetic truth's per-frame label error, matched to each labelled frame by header stamp."""

import csv
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from costmap_data.cli.main import app
from costmap_data.errors import InputError
from costmap_data.label.label import LabelInputs, label
from costmap_data.label.truth_error import CSV_SUFFIX, label_error_report
from costmap_data.shards.layout import TRUTH_SCHEMA
from costmap_data.shards.writer import write_file
from tests.label.fixtures import START_NS
from tests.label.test_label_stage import config, world  # noqa: F401 - the fixture

FRAMES = 6  # per run in the fixture; frame 2 of each is unusable (not labelled)


def _truth(folder: Path, run: str, with_error: bool = True) -> np.ndarray:
    """Write ``folder/<run>.h5`` with the 6 camera rows in reverse order; returns label_error_m in frame order."""
    stamps = START_NS + np.arange(FRAMES, dtype=np.int64) * 25_000_000
    err_m = np.stack([0.01 * (1 + np.arange(FRAMES)), 0.1 * (1 + np.arange(FRAMES))], axis=1)
    err_px = err_m * 20
    cam = {"stamp_ns": stamps[::-1] - 12_000_000, "header_stamp_ns": stamps[::-1].copy()}
    if with_error:
        cam |= {"label_error_m": err_m[::-1].copy(), "label_error_px": err_px[::-1].copy()}
    folder.mkdir(parents=True, exist_ok=True)
    write_file(folder / f"{run}.h5", TRUTH_SCHEMA, config={}, inputs=[], groups={"camera": cam}, attrs={},
               created_ns=int(stamps[0]))
    return err_m


def test_each_labelled_frame_gets_its_own_truth_row(world, tmp_path: Path) -> None:  # noqa: F811
    data, cam_yaml, ext_yaml = world
    truth = tmp_path / "truth"
    err = _truth(truth, "run-0")
    _truth(truth, "run-1", with_error=False)  # a truth without label error (flat world): nothing reported
    result = label(LabelInputs(data, None, cam_yaml, ext_yaml, truth=truth), config())  # run-2 has no truth file
    assert [e.run for e in result.label_error] == ["run-0"]
    e = result.label_error[0]
    assert (e.frames, e.matched) == (5, 5)
    kept = [0, 1, 3, 4, 5]  # frame 2 is not labelled
    assert e.median_m == pytest.approx(np.median(err[kept, 0]))
    assert e.p90_m == pytest.approx(np.median(err[kept, 1]))
    assert e.worst_p90_m == pytest.approx(err[5, 1])
    assert e.median_px == pytest.approx(np.median(err[kept, 0] * 20))
    rows = list(csv.DictReader(e.csv.open()))
    assert e.csv == data / "labeled" / f"run-0{CSV_SUFFIX}"
    assert [int(r["frame_index"]) for r in rows] == kept
    assert [int(r["header_stamp_ns"]) for r in rows] == [START_NS + k * 25_000_000 for k in kept]
    np.testing.assert_allclose([float(r["p90_m"]) for r in rows], err[kept, 1], atol=1e-4)
    np.testing.assert_allclose([float(r["median_px"]) for r in rows], err[kept, 0] * 20, atol=1e-4)
    assert not (data / "labeled" / f"run-1{CSV_SUFFIX}").exists()


def test_frames_missing_from_the_truth_are_counted_not_guessed(world, tmp_path: Path) -> None:  # noqa: F811
    data, cam_yaml, ext_yaml = world
    label(LabelInputs(data, None, cam_yaml, ext_yaml), config())
    truth = tmp_path / "truth"
    _truth(truth, "run-0")
    with_gap = truth / "run-0.h5"
    stamps = START_NS + np.arange(3, dtype=np.int64) * 25_000_000  # only frames 0-2 in this truth
    with_gap.unlink()
    write_file(with_gap, TRUTH_SCHEMA, config={}, inputs=[], created_ns=int(stamps[0]), attrs={},
               groups={"camera": {"stamp_ns": stamps, "header_stamp_ns": stamps,
                                  "label_error_m": np.ones((3, 2)), "label_error_px": np.ones((3, 2))}})
    (e,) = label_error_report(data, truth, ["run-0", "run-1"])
    assert (e.frames, e.matched) == (5, 2)
    rows = list(csv.DictReader(e.csv.open()))
    assert [r["median_m"] for r in rows] == ["1.0000", "1.0000", "", "", ""]
    with pytest.raises(InputError, match="no truth file for any labelled run"):
        label_error_report(data, tmp_path / "empty", ["run-0"])


def test_cli_prints_the_label_error_and_refuses_a_missing_truth_folder(world, tmp_path: Path) -> None:  # noqa: F811
    data, cam_yaml, ext_yaml = world
    _truth(tmp_path / "truth", "run-1")
    base = ["label", str(data), "--camera", str(cam_yaml), "--extrinsics", str(ext_yaml), "--input-size", "160x128",
            "--workers", "1"]
    res = CliRunner().invoke(app, [*base, "--truth", str(tmp_path / "truth")])
    assert res.exit_code == 0, res.output
    assert "label error run-1: median 0.040 m, 90th percentile 0.400 m" in " ".join(res.output.split())
    res = CliRunner().invoke(app, [*base, "--truth", str(tmp_path / "nowhere")])
    assert res.exit_code == 2 and "--truth folder not found" in res.output
