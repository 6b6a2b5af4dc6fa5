"""``costmap-data synth`` through typer's CliRunner: outputs, skip message, error exit codes."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from costmap_data.cli.main import app


def test_synth_command_writes_a_world_and_repeats_as_a_noop(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "w"
    args = ["synth", "--out", str(out), "--runs", "1", "--duration", "1", "--camera-hz", "20", "--format", "mcap",
            "--seed", "3", "--image-size", "320x256", "--workers", "1"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    bags = list((out / "bags").iterdir())
    assert len(bags) == 1 and (bags[0] / f"{bags[0].name}.mcap").is_file()
    assert bags[0].name.startswith("run-000-ccw-") and bags[0].name in res.output
    assert (out / "truth" / f"{bags[0].name}.h5").is_file()
    valid = runner.invoke(app, ["shards", "validate", str(out)])  # the truth file passes its JSON Schema
    assert valid.exit_code == 0 and "OK" in valid.output, valid.output
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and "up to date" in " ".join(again.output.split())


def test_synth_command_rejects_bad_options(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(app, ["synth", str(tmp_path / "x"), "--format", "ros3"])
    assert res.exit_code == 2 and "ERROR" in res.output and "format" in res.output
    res = runner.invoke(app, ["synth", str(tmp_path / "x"), "--image-size", "640by512"])
    assert res.exit_code == 2 and "WIDTHxHEIGHT" in res.output
    res = runner.invoke(app, ["synth", str(tmp_path / "x"), "--track", str(tmp_path / "missing.npz")])
    assert res.exit_code == 2 and "track file not found" in res.output
    assert not (tmp_path / "x").exists()
