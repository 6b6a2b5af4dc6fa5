"""``costmap-data evaluate`` and ``costmap-data compare``."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli._options import Device, Json, Quiet, cfg_option, emit_json, emit_text, shown_default
from costmap_data.cli.common import command, console
from costmap_data.progress import StageProgress

M = "costmap_data.evaluate.evaluate:EvaluateConfig"


@command
def evaluate_command(
    run: Path = typer.Argument(..., help="Training run folder (output of `costmap-data train`)."),
    data: Path = typer.Option(..., "--data", help="Data folder with manifest.json and labeled/."),
    split: str | None = cfg_option(M, "split", "test", "--split", help="Manifest split to score (test, val or train)."),
    ablation: bool = typer.Option(False, "--ablation", help="Run the occlusion ablation study."),
    box: str | None = cfg_option(M, "boxes", "6,10,20", "--box",
                                 help="Ablation box sizes in input pixels, comma separated."),
    out_dir: Path | None = typer.Option(None, "--out", "-o", help="Output folder. " + shown_default("RUN/eval")),
    device: Device = None,
    max_frames: int | None = typer.Option(None, help="Score at most this many frames (evenly spaced). "
                                          + shown_default("all")),
    config: Path | None = typer.Option(None, help="YAML/TOML file with evaluate settings."),
    as_json: Json = False,
    quiet: Quiet = False,
) -> None:
    """Score RUN on DATA as the paper does; write scores.json, figures and report.md/html."""
    from costmap_data.config import build_config
    from costmap_data.errors import ConfigError
    from costmap_data.evaluate.evaluate import EvaluateConfig, evaluate

    try:
        boxes = [int(b) for b in box.split(",") if b.strip()] if box is not None else None
    except ValueError as err:
        raise ConfigError(f"--box {box!r} must be comma-separated integers, e.g. 6,10,20") from err
    cfg = build_config(EvaluateConfig, config, split=split, ablation=ablation or None, boxes=boxes,
                       device=device, max_frames=max_frames)
    if not run.is_dir():
        raise ConfigError("run folder not found", path=run, hint="pass the folder given to train --out")
    with StageProgress(console, "evaluate", "frames", transient=True) as bar:
        result = evaluate(run, data, cfg, out_dir, progress=bar.callback())
    s = result.scores
    if as_json:
        emit_json({"out_dir": result.out_dir, "skipped": result.skipped, "scores": s,
                   "figures": [str(p) for p in result.figures]})
    if result.skipped:
        console.print(f"evaluate: nothing to do, {result.out_dir} is up to date (score {s['score']:.3f})")
        return
    console.print(f"evaluate: {s['target']} score {s['score']:.3f} on {s['frames']} {s['split']} frames; "
                  f"report {result.out_dir / 'report.md'}")


@command
def compare_command(
    runs: list[Path] = typer.Argument(..., help="Evaluated run folders (or scores.json files)."),
    out_file: Path | None = typer.Option(None, "--out", "-o", help="Also write the table to this Markdown file."),
    as_json: Json = False,
    quiet: Quiet = False,
) -> None:
    """Side-by-side table of the runs' scores, and whether top-down beats image-plane."""
    from costmap_data.evaluate.compare import compare_table
    from costmap_data.evaluate.evaluate import load_scores
    from costmap_data.io import atomic_write_text

    table, verdict = compare_table(runs)
    if as_json:
        emit_json({"runs": {str(r): load_scores(Path(r)) for r in runs}, "verdict": verdict, "markdown": table})
    else:
        emit_text(table)
    if out_file is not None:
        atomic_write_text(out_file, table)


def register(app: typer.Typer) -> None:
    """Attach ``evaluate`` and ``compare``."""
    app.command("evaluate")(evaluate_command)
    app.command("compare")(compare_command)
