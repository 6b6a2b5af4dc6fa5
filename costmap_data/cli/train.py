"""``costmap-data train``: train the paper's cost-map network on labelled shards (or ``--describe`` the presets)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from costmap_data.cli.common import command, console, out


def _describe(preset: str | None, target: str | None) -> None:
    from rich.table import Table

    from costmap_data.train.models import GPU_FLOPS_750TI, Preset, Target, describe

    presets = [preset] if preset else [p.value for p in Preset]
    targets = [target] if target else [t.value for t in Target]
    table = Table(title=f"cost-map networks (frame rates at {GPU_FLOPS_750TI / 1e12:.1f} TFLOP/s, GTX 750 Ti peak)",
                  show_edge=False)
    for col in ("preset", "target", "input", "native", "output", "params", "GFLOP/frame", "Hz @750Ti",
                "RF px", "sees all"):
        table.add_column(col, justify="left" if col in ("preset", "target") else "right")
    for p in presets:
        for t in targets:
            d = describe(p, t)
            table.add_row(d.preset, d.target, "x".join(map(str, d.input_size)), "x".join(map(str, d.native_size)),
                          "x".join(map(str, d.output_size)), f"{d.params:,}", f"{d.flops / 1e9:.2f}",
                          f"{d.hz_750ti:,.0f}", str(d.receptive_field), "yes" if d.covers_input else "NO")
    from rich.console import Console

    Console(highlight=False, width=max(out.width, 124)).print(table)  # stdout, wide enough when piped


@command
def train_command(
    data: Path | None = typer.Argument(None, help="Labelled DATA folder (with manifest.json)."),
    target: str | None = typer.Option(None, "--target", help="topdown or imageplane (default topdown)."),
    run: Path | None = typer.Option(None, "--out", help="Run folder to write (config, checkpoints, metrics, tb/)."),
    preset: str | None = typer.Option(None, "--preset", help="paper (GPU), demo (CPU minutes) or tiny (default demo)."),
    iterations: int | None = typer.Option(None, "--iterations", help="Optimiser steps (default: the preset's)."),
    batch_size: int | None = typer.Option(None, "--batch-size", help="Frames per step and process (default 10)."),
    lr: float | None = typer.Option(None, "--lr", help="Adam learning rate (default 1e-3)."),
    device: str | None = typer.Option(None, "--device", help="auto, cpu or cuda (default auto)."),
    workers: int | None = typer.Option(None, "--workers", help="DataLoader workers per process (default 2)."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from checkpoints/last.pt."),
    config: Path | None = typer.Option(None, "--config", help="YAML/TOML/JSON file with TrainConfig fields."),
    describe: bool = typer.Option(False, "--describe", help="Print parameters, FLOPs and frame rates; no training."),
) -> None:
    """Train a cost-map network (L1 over the loss mask, Adam); under torchrun, DistributedDataParallel."""
    from costmap_data.errors import ConfigError

    if describe:
        from costmap_data.train.models import net_config

        if preset or target:
            net_config(preset or "paper", target or "topdown")  # validates the names (ConfigError)
        _describe(preset, target)
        return
    if data is None or run is None:
        raise ConfigError("train needs a DATA folder and --out RUN", hint="costmap-data train DATA --out RUN")

    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from costmap_data.config import build_config
    from costmap_data.train.config import TrainConfig
    from costmap_data.train.loop import ProgressEvent, dist_from_env, train

    cfg = build_config(TrainConfig, config, target=target, preset=preset, iterations=iterations,
                       batch_size=batch_size, lr=lr, device=device, workers=workers)
    dist = dist_from_env()
    columns = (TextColumn("train {task.fields[what]}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TimeRemainingColumn(), TextColumn("loss {task.fields[loss]}  {task.fields[ips]}  {task.fields[score]}"))
    with Progress(*columns, console=console, transient=False, disable=not dist.main) as bar:
        task: dict[str, Any] = {}

        def show(e: ProgressEvent) -> None:
            if "id" not in task:
                task["id"] = bar.add_task("train", total=e.total, completed=e.step - 1, what=cfg.target.value,
                                          loss="", ips="", score="")
            if e.phase == "val":
                bar.update(task["id"], score=f"val score {e.score:.3f}")
            else:
                bar.update(task["id"], completed=e.step, loss=f"{e.loss:.4f}", ips=f"{e.images_per_s:.1f} img/s")

        result = train(data, run, cfg, resume=resume, progress=show)
    if dist.main and result.skipped:
        score = f", best val score {result.best_score:.4f} at step {result.best_step}" if result.best_score else ""
        console.print(f"up to date: {run} already holds this run ({result.steps} steps{score}); "
                      "nothing to do (pass --resume --iterations N to train further)")
    elif dist.main:
        best = f"best val score {result.best_score:.4f} at step {result.best_step}" if result.best_score is not None \
            else "empty val split: best.pt is the last checkpoint"
        console.print(f"trained {result.steps} steps (from {result.start_step}), last loss {result.last_loss:.4f}; "
                      f"{best}; checkpoints in {run / 'checkpoints'}")


def register(app: typer.Typer) -> None:
    app.command("train")(train_command)
