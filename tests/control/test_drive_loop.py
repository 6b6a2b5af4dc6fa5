"""Closed-loop driving: outputs, failure accounting, the learned-map path, Table 1."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from costmap_data.cli.main import app
from costmap_data.control.config import MPPIConfig
from costmap_data.control.drive import DriveConfig, drive
from costmap_data.control.table import table1, write_outputs
from costmap_data.track import builtin_track

SMALL_MPPI = MPPIConfig(rollouts=64, horizon=25)


def test_stalled_laps_are_failures_and_the_car_is_put_back(tmp_path: Path) -> None:
    cfg = DriveConfig(laps=2, target_speed=4.0, max_lap_time_s=0.4, mppi=SMALL_MPPI, device="cpu")
    result = drive(cfg)
    assert [lap.failure for lap in result.laps] == ["stalled", "stalled"]
    s = result.summary
    assert s["laps_attempted"] == 2 and s["laps_completed"] == 0 and s["failures"] == 2
    assert s["avg_lap_s"] is None and s["failure_reasons"] == ["stalled"]
    assert len(result.failures_xy) == 2
    # Every recorded position is on the track: the car was put back on the centreline after each failure.
    track = builtin_track()
    assert np.all(track.contains(result.trajectory[:, :2]))
    paths = write_outputs(result, tmp_path, track, cfg)
    rows = list(csv.DictReader((tmp_path / "laps.csv").open()))
    assert [r["failure"] for r in rows] == ["stalled", "stalled"]
    assert json.loads((tmp_path / "summary.json").read_text())["failures"] == 2
    assert all(p.is_file() for p in paths)


def test_truth_map_drives_forward_on_the_track() -> None:
    cfg = DriveConfig(laps=1, target_speed=5.0, max_lap_time_s=3.0, mppi=SMALL_MPPI, device="cpu")
    result = drive(cfg)
    traj = result.trajectory
    # In 3 s from 2 m/s the car accelerates along the track and stays on it (the lap is cut by the time limit).
    assert traj[-1, 2] > 3.0
    assert builtin_track().contains(traj[:, :2]).all()
    assert np.hypot(*(traj[-1, :2] - traj[0, :2])) > 6.0


def test_learned_map_path_runs(tiny_runs: dict[str, Path]) -> None:
    for target, run in tiny_runs.items():
        cfg = DriveConfig(costmap="model", laps=1, target_speed=4.0, max_lap_time_s=0.3, mppi=SMALL_MPPI,
                          device="cpu")
        result = drive(cfg, run)
        assert result.summary["target"] == target and result.summary["laps_attempted"] == 1
        assert len(result.trajectory) == 16  # the stall fires on the first 50 Hz step past 0.3 s


def test_table1_markdown() -> None:
    def s(target: str, speed: float, d: str, laps: list[float], fails: int = 0, seed: int = 0) -> dict:
        return {"target": target, "target_speed": speed, "direction": d, "lap_times_s": laps,
                "avg_lap_s": float(np.mean(laps)) if laps else None, "top_speed_mps": 6.0, "failures": fails,
                "laps_completed": len(laps), "laps_attempted": len(laps) + fails, "seed": seed,
                "controller": {"model": "nn"}, "map_latency_ms": 12.0, "real_time_factor": 2.0,
                "mppi": {"rollouts": 1920, "horizon": 75}}

    md = table1([s("truth", 6, "ccw", [10.0, 10.2]), s("truth", 6, "ccw", [9.8], seed=1),
                 s("topdown", 6, "ccw", [11.7]), s("topdown", 6, "cw", [12.0] * 8, fails=2),
                 s("imageplane", 6, "ccw", [13.0]), s("oracle-topdown", 6, "ccw", [10.5])])
    lines = md.splitlines()
    # Truth pooled over two seeds: mean 10.0, 95 % interval t(2) * sd / sqrt(3) = 4.30 * 0.2 / 1.732.
    assert lines[2].startswith("| ground truth | 6 m/s | 10.00 ± 0.50 (n=3) | 6.00 | 0.0 | – |")
    assert lines[3].startswith("| oracle TD | 6 m/s | 10.50 (n=1) | 6.00 | 0.0 | +5.0 % |")
    assert "| TD | 6 m/s | 11.70 (n=1) | 6.00 | 0.0 | +17.0 % | 12.00 ± 0.00 (n=8) | 6.00 | 2.0 | – |" in md
    assert "12.19 / 6.38" in md  # the paper's TD 6 m/s CCW figures beside ours
    assert "| IP | 6 m/s | 13.00 (n=1) | 6.00 | 0.0 | +30.0 % |" in md
    assert "Controller model: nn; rollouts x horizon: 1920 x 75; seeds: 0, 1; map latency (ms): 12" in md


def test_drive_cli_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # the default output folder is ./drive
    runner = CliRunner()
    res = runner.invoke(app, ["drive", "--costmap", "model"])
    assert res.exit_code == 8 and "needs a training RUN folder" in res.output
    res = runner.invoke(app, ["drive", str(tmp_path), "--costmap", "model"])
    assert res.exit_code == 8 and "not a training run" in res.output
    assert list(tmp_path.iterdir()) == []  # a refused command writes nothing
    res = runner.invoke(app, ["drive", "--sweep", "5,x"])
    assert res.exit_code == 2 and "comma-separated numbers" in res.output
    res = runner.invoke(app, ["drive", "--costmap", "nope"])
    assert res.exit_code == 2 and "costmap" in res.output
    res = runner.invoke(app, ["table1", "/nonexistent-folder"])
    assert res.exit_code == 3 and "no summary.json" in res.output


def test_drive_cli_writes_outputs_and_a_repeat_is_a_no_op(tmp_path: Path) -> None:
    cfg = tmp_path / "drive.yaml"
    cfg.write_text("laps: 1\nmax_lap_time_s: 0.3\ndevice: cpu\nmppi:\n  rollouts: 32\n  horizon: 10\n")
    runner = CliRunner()
    args = ["drive", "--costmap", "truth", "--speed", "4", "--config", str(cfg), "--out", str(tmp_path / "out")]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "0/1 laps, 1 failure(s)" in res.output
    assert {p.name for p in (tmp_path / "out").iterdir()} >= {"laps.csv", "summary.json", "trajectory.png",
                                                              "drive_config.json", "stage.json"}
    res = runner.invoke(app, [*args, "--json"])
    assert res.exit_code == 0 and "nothing to do" in res.stderr
    (summary,) = json.loads(res.stdout)["summaries"]  # one JSON document on stdout
    assert summary["laps_attempted"] == 1 and summary["failures"] == 1
    res = runner.invoke(app, ["table1", str(tmp_path / "out"), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert len(doc["summaries"]) == 1 and doc["markdown"].startswith("|")
    # The protocol's seeds: one folder per seed, the mismatched controller, pooled into one table row.
    res = runner.invoke(app, ["drive", "--costmap", "truth", "--speed", "4", "--config", str(cfg), "--seeds", "0,1",
                              "--controller-model", "bicycle-mismatch", "--out", str(tmp_path / "seeds")])
    assert res.exit_code == 0, res.output
    assert {p.name for p in (tmp_path / "seeds").iterdir()} >= {"truth-ccw-4mps-seed0", "truth-ccw-4mps-seed1",
                                                                "table1.md"}
    table = (tmp_path / "seeds" / "table1.md").read_text()
    assert "| ground truth | 4 m/s | failure (0 laps) | " in table and "| 10.0 |" in table
    assert "Controller model: bicycle-mismatch" in table and "seeds: 0, 1" in table


@pytest.mark.parametrize("costmap", ["oracle-topdown", "oracle-imageplane"])
def test_oracle_maps_drive_with_late_maps_and_record_the_setup(costmap: str) -> None:
    cfg = DriveConfig(costmap=costmap, laps=1, target_speed=4.0, max_lap_time_s=0.5, mppi=SMALL_MPPI, device="cpu",
                      map_latency_ms=40.0, controller_model="bicycle-mismatch", seed=2)
    result = drive(cfg)
    s = result.summary
    assert s["target"] == costmap and s["map_latency_ms"] == pytest.approx(40.0)
    assert s["controller"]["model"] == "bicycle-mismatch" and set(s["controller"]["factors"]) == {
        "mu", "tyre_b", "mass", "max_steer_rad"}
    assert s["mppi"]["rollouts"] == 64 and s["mppi"]["horizon"] == 25 and s["real_time_factor"] > 0
    # Stalled by the time limit, but it drove forward along the track on the oracle's late maps.
    assert result.trajectory[-1, 2] > 2.0 and builtin_track().contains(result.trajectory[:, :2]).all()
