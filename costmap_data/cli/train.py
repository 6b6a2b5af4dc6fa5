"""``costmap-data train``: train the paper's cost-map network on labelled shards (or ``--describe`` the presets)."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli._options import REQUIRED, Device, Json, Quiet, cfg_option, emit_json, shown_default
from costmap_data.cli.common import command, console, out
from costmap_data.progress import StageProgress

M = "costmap_data.train.config:TrainConfig"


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
    target: str | None = cfg_option(M, "target", "topdown", "--target", help="topdown or imageplane."),
    run: Path | None = typer.Option(None, "--out", "-o", help="Run folder to write (config, checkpoints, metrics, "
                                    "tb/). " + REQUIRED + " (except with --describe)",
                                    show_default=False),
    preset: str | None = cfg_option(M, "preset", "demo", "--preset", help="paper (GPU), demo (CPU minutes) or tiny."),
    iterations: int | None = typer.Option(None, "--iterations", help="Optimiser steps. " + shown_default("the "
                                          "preset's")),
    batch_size: int | None = cfg_option(M, "batch_size", "10", "--batch-size", help="Frames per step and process."),
    lr: float | None = cfg_option(M, "lr", "0.001", "--lr", help="Adam learning rate."),
    device: Device = None,
    workers: int | None = cfg_option(M, "workers", "2", "--workers", help="DataLoader workers per process."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from checkpoints/last.pt."),
    config: Path | None = typer.Option(None, "--config", help="YAML/TOML/JSON file with TrainConfig fields."),
    describe: bool = typer.Option(False, "--describe", help="Print parameters, FLOPs and frame rates; no training."),
    as_json: Json = False,
    quiet: Quiet = False,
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

    from costmap_data.config import build_config
    from costmap_data.train.config import TrainConfig
    from costmap_data.train.loop import ProgressEvent, dist_from_env, train

    cfg = build_config(TrainConfig, config, target=target, preset=preset, iterations=iterations,
                       batch_size=batch_size, lr=lr, device=device, workers=workers)
    dist = dist_from_env()
    console.quiet = console.quiet or not dist.main  # one process of a torchrun job talks
    with StageProgress(console, "train", "steps") as bar:
        state: dict[str, str] = {"val": ""}

        def show(e: ProgressEvent) -> None:
            if e.phase == "val":
                state["val"] = f", val score {e.score:.3f}"
            bar.update(cfg.target.value, e.step, e.total,
                       extra=f"loss {e.loss:.4f}, {e.images_per_s:.1f} img/s{state['val']}")

        result = train(data, run, cfg, resume=resume, progress=show)
    if as_json and dist.main:
        emit_json({"run": run, "skipped": result.skipped, "steps": result.steps, "start_step": result.start_step,
                   "last_loss": result.last_loss, "best_score": result.best_score, "best_step": result.best_step,
                   "last_score": result.last_score, "world_size": result.world_size})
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
