"""CLI conventions: -h everywhere, help never cut, defaults shown from the config models, fast startup, --out,
--quiet and --json (one JSON document on stdout), Markdown never wrapped."""

from __future__ import annotations

import enum
import importlib
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from costmap_data.cli._options import CONFIG_DEFAULTS, out_folder
from costmap_data.cli.main import app
from costmap_data.errors import ConfigError

runner = CliRunner()


def _commands() -> list[tuple[list[str], Any]]:
    """(argv prefix, click command) for every command and sub-command."""
    root = typer.main.get_command(app)
    found: list[tuple[list[str], Any]] = []

    def walk(prefix: list[str], cmd: Any) -> None:
        found.append((prefix, cmd))
        for name, sub in getattr(cmd, "commands", {}).items():
            walk([*prefix, name], sub)

    walk([], root)
    return found


def test_dash_h_is_help_everywhere_and_names_are_never_cut() -> None:
    commands = _commands()
    assert len(commands) >= 14
    for prefix, cmd in commands:
        res = runner.invoke(app, [*prefix, "-h"], env={"COLUMNS": "80", "TERMINAL_WIDTH": ""})
        assert res.exit_code == 0, (prefix, res.output)
        assert "Usage:" in res.output and "…" not in res.output, (prefix, res.output)
        for param in cmd.params:
            for opt in param.opts:
                if opt.startswith("--"):
                    assert opt in res.output, (prefix, opt)


def test_completion_is_on() -> None:
    res = runner.invoke(app, ["--help"])
    assert "--install-completion" in res.output


def _normalise(value: Any) -> str:
    if isinstance(value, enum.Enum):
        return str(value.value)
    if isinstance(value, tuple) and all(isinstance(v, int) for v in value):
        return "x".join(map(str, value))
    if isinstance(value, list):
        return ",".join(map(str, value))
    return str(value)


def test_shown_defaults_are_the_config_models_defaults() -> None:
    assert len(CONFIG_DEFAULTS) >= 25
    for ref, field, shown in CONFIG_DEFAULTS:
        module, name = ref.split(":")
        model = getattr(importlib.import_module(module), name)
        assert field in model.model_fields, (ref, field)
        assert _normalise(model.model_fields[field].get_default(call_default_factory=True)) == shown, (ref, field)


def test_config_backed_options_default_to_none_so_config_files_win() -> None:
    """A literal CLI default would silently override a --config file's value."""
    for prefix, cmd in _commands():
        for param in cmd.params:
            if "--config" in [o for p in cmd.params for o in p.opts] and "[default:" in (param.help or ""):
                assert param.default in (None, False), (prefix, param.name, param.default)


def test_help_starts_fast_without_heavy_imports() -> None:
    code = (
        "import sys, resource\n"
        "from costmap_data.cli.main import app\n"
        "try:\n    app(['--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('torch', 'cv2', 'h5py', 'onnxruntime', 'matplotlib', 'scipy') if m in sys.modules]\n"
        "r = resource.getrusage(resource.RUSAGE_SELF)\n"
        "print('RESULT', ','.join(heavy), r.ru_utime + r.ru_stime, file=sys.stderr)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    line = next(x for x in res.stderr.splitlines() if x.startswith("RESULT"))
    _, heavy, cpu = line.split(" ")
    assert heavy == "", heavy
    assert float(cpu) < 1.0  # CPU seconds (measured ~0.25 s), robust to a loaded machine


def test_out_folder_convention() -> None:
    assert out_folder(Path("a"), None, "synth") == Path("a")
    assert out_folder(None, Path("b"), "synth") == Path("b")  # deprecated positional still works
    with pytest.raises(ConfigError, match="needs an output folder"):
        out_folder(None, None, "synth")
    with pytest.raises(ConfigError, match="once, as --out"):
        out_folder(Path("a"), Path("b"), "synth")
    res = runner.invoke(app, ["synth"])
    assert res.exit_code == 2 and "--out OUT" in res.output
    res = runner.invoke(app, ["synth", "x", "--out", "y", "--runs", "1"])
    assert res.exit_code == 2 and "once, as --out" in res.output


def test_every_output_folder_option_is_spelled_out() -> None:
    for prefix, cmd in _commands():
        names = [o for p in cmd.params for o in p.opts]
        assert "--output" not in names and "--out-dir" not in names, prefix
        if "--out" in names:
            assert "-o" in names, prefix
        if not getattr(cmd, "commands", None):
            assert "--quiet" in names and "-q" in names, prefix
        if "--device" in names:
            (dev,) = [p for p in cmd.params if "--device" in p.opts]
            assert "auto" in (dev.help or ""), prefix


def test_json_and_quiet_and_unwrapped_markdown(tiny_labelled: Path, tiny_runs: dict[str, Path]) -> None:
    run = tiny_runs["topdown"]
    res = runner.invoke(app, ["evaluate", str(run), "--data", str(tiny_labelled), "--device", "cpu", "--json",
                              "--max-frames", "4", "--out", str(run / "eval-json")])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)  # exactly one JSON document on stdout
    assert doc["scores"]["target"] == "topdown" and 0 <= doc["scores"]["score"] <= 1
    assert doc["scores"]["frames"] == 4 and "score" in res.stderr
    res = runner.invoke(app, ["evaluate", str(run), "--data", str(tiny_labelled), "--device", "cpu", "--quiet",
                              "--max-frames", "4", "--out", str(run / "eval-json")])
    assert res.exit_code == 0 and res.stdout == "" and res.stderr == ""
    other = tiny_runs["imageplane"]
    runner.invoke(app, ["evaluate", str(other), "--data", str(tiny_labelled), "--device", "cpu", "-q",
                        "--max-frames", "4", "--out", str(other / "eval")])
    scores = [str(run / "eval-json" / "scores.json"), str(other / "eval" / "scores.json")]
    res = runner.invoke(app, ["compare", *scores], env={"COLUMNS": "40"})
    assert res.exit_code == 0, res.output
    rows = [line for line in res.stdout.splitlines() if line.startswith("| ")]
    assert len(rows) >= 3 and all(line.endswith("|") and len(line) > 60 for line in rows)  # never wrapped at 40
    res = runner.invoke(app, ["compare", *scores, "--json"])
    doc = json.loads(res.stdout)
    assert isinstance(doc["verdict"]["own_frame"]["best"]["topdown"], float) and len(doc["runs"]) == 2


def test_root_quiet_applies_to_one_invocation_only(tmp_path: Path) -> None:
    res = runner.invoke(app, ["-q", "table1", str(tmp_path)])
    assert res.exit_code == 3 and "no summary.json" in res.output  # errors are still shown under --quiet
    from costmap_data.cli.common import STATE, console

    runner.invoke(app, ["table1", str(tmp_path)])
    assert STATE["quiet"] is False and console.quiet is False  # the next command talks again
