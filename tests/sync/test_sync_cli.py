"""``costmap-data sync`` through the CLI: a run, a refusal's exit code and message, bad arguments."""

from __future__ import annotations

from pathlib import Path

from sync_rawrun import write_raw_run, write_survey
from typer.testing import CliRunner

from costmap_data.cli.main import app


def test_cli_syncs_a_run_and_says_so(tmp_path: Path) -> None:
    write_raw_run(tmp_path / "data" / "raw" / "a", seconds=4.0)
    survey = write_survey(tmp_path / "t.geojson")
    (tmp_path / "sync.yaml").write_text("gps_max_gap_ms: 400\nmax_gap_ms: 90\n")
    args = ["sync", str(tmp_path / "data"), "--survey", str(survey), "--camera-offset-ms", "0", "--max-gap-ms", "60",
            "--config", str(tmp_path / "sync.yaml")]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "frames usable" in res.output and (tmp_path / "data" / "synced" / "a" / "poses.h5").is_file()
    import json

    recorded = json.loads((tmp_path / "data" / "synced" / "a" / "stage.json").read_text())["config"]
    assert recorded["gps_max_gap_ms"] == 400 and recorded["max_gap_ms"] == 60  # file < flags
    again = CliRunner().invoke(app, [*args, "--json"])
    assert again.exit_code == 0 and "nothing to do" in again.stderr
    doc = json.loads(again.stdout)  # one JSON document on stdout, the human line on stderr
    assert doc["no_op"] is True and doc["runs"][0]["run"] == "a" and doc["runs"][0]["status"] == "skipped"


def test_cli_refusal_exit_code_and_message(tmp_path: Path) -> None:
    write_raw_run(tmp_path / "data" / "raw" / "far", gps_far_m=3000.0, seconds=5.0)
    survey = write_survey(tmp_path / "t.geojson")
    res = CliRunner().invoke(app, ["sync", str(tmp_path / "data"), "--survey", str(survey)])
    assert res.exit_code == 4
    assert "ERROR:" in res.output and "different places" in res.output


def test_cli_rejects_missing_inputs(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["sync", str(tmp_path / "nope"), "--survey", str(tmp_path / "s.geojson")])
    assert res.exit_code == 2 and "data folder not found" in res.output
    (tmp_path / "d").mkdir()
    res = CliRunner().invoke(app, ["sync", str(tmp_path / "d"), "--survey", str(tmp_path / "s.geojson")])
    assert res.exit_code == 2 and "--survey not found" in res.output
