"""``costmap-data evaluate`` and ``costmap-data compare``."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli.common import command, console, out


@command
def evaluate_command(
    run: Path = typer.Argument(..., help="Training run folder (output of `costmap-data train`)."),
    data: Path = typer.Option(..., "--data", help="Data folder with manifest.json and labeled/."),
    split: str = typer.Option("test", help="Manifest split to score (test or train)."),
    ablation: bool = typer.Option(False, "--ablation", help="Run the occlusion ablation study."),
    box: str = typer.Option("6,10,20", help="Ablation box sizes in input pixels, comma separated."),
    out_dir: Path | None = typer.Option(None, "--out", help="Output folder (default RUN/eval)."),
    device: str = typer.Option("auto", help="auto, cpu or cuda."),
    max_frames: int | None = typer.Option(None, help="Score at most this many frames (evenly spaced)."),
    config: Path | None = typer.Option(None, help="YAML/TOML file with evaluate settings."),
) -> None:
    """Score RUN on DATA as the paper does; write scores.json, figures and report.md/html."""
    from costmap_data.config import build_config
    from costmap_data.errors import ConfigError
    from costmap_data.evaluate.evaluate import EvaluateConfig, evaluate

    try:
        boxes = [int(b) for b in box.split(",") if b.strip()]
    except ValueError as err:
        raise ConfigError(f"--box {box!r} must be comma-separated integers, e.g. 6,10,20") from err
    cfg = build_config(EvaluateConfig, config, split=split, ablation=ablation or None, boxes=boxes,
                       device=device, max_frames=max_frames)
    if not run.is_dir():
        raise ConfigError("run folder not found", path=run, hint="pass the folder given to train --out")
    result = evaluate(run, data, cfg, out_dir)
    s = result.scores
    if result.skipped:
        console.print(f"evaluate: nothing to do, {result.out_dir} is up to date (score {s['score']:.3f})")
        return
    console.print(f"evaluate: {s['target']} score {s['score']:.3f} on {s['frames']} {s['split']} frames; "
                  f"report {result.out_dir / 'report.md'}")


@command
def compare_command(
    runs: list[Path] = typer.Argument(..., help="Evaluated run folders (or scores.json files)."),
    out_file: Path | None = typer.Option(None, "--out", help="Also write the table to this Markdown file."),
) -> None:
    """Side-by-side table of the runs' scores, and whether top-down beats image-plane."""
    from costmap_data.evaluate.compare import compare_table
    from costmap_data.io import atomic_write_text

    table, _ = compare_table(runs)
    out.print(table, markup=False)
    if out_file is not None:
        atomic_write_text(out_file, table)


def register(app: typer.Typer) -> None:
    """Attach ``evaluate`` and ``compare``."""
    app.command("evaluate")(evaluate_command)
    app.command("compare")(compare_command)
