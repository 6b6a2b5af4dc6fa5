"""``costmap-data synth``: write a synthetic AutoRally-like world (bags, survey, rig, truth)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from costmap_data.cli.common import command, console, parse_size


@command
def synth_command(
    out_dir: Path = typer.Argument(..., help="Output folder (bags/, survey/, rig/, truth/)."),
    runs: int | None = typer.Option(None, "--runs", help="Number of runs, one bag each (default 4)."),
    duration: float | None = typer.Option(None, "--duration", help="Seconds per run (default 30)."),
    camera_hz: float | None = typer.Option(None, "--camera-hz", help="Camera frame rate in Hz (default 40)."),
    fmt: str | None = typer.Option(None, "--format", help="ros1 (.bag, lz4), ros2 (sqlite3) or mcap (default ros1)."),
    seed: int | None = typer.Option(None, "--seed", help="Seed of everything random (default 0)."),
    track: Path | None = typer.Option(None, "--track", help="Survey to drive on (npz, GeoJSON, cost map)."),
    image_size: str | None = typer.Option(None, "--image-size", help="Camera image WIDTHxHEIGHT (default 1280x1024)."),
    workers: int | None = typer.Option(None, "--workers", help="Runs rendered at once (default: all cores)."),
    camera_offset_ms: float | None = typer.Option(
        None, "--camera-offset-ms", help="Inject a camera - IMU clock offset (ms) (default 0)."
    ),
    jpeg_quality: int | None = typer.Option(None, "--jpeg-quality", help="JPEG quality 10-100 (default 90)."),
    config: Path | None = typer.Option(None, "--config", help="YAML/TOML/JSON file with SynthConfig fields."),
) -> None:
    """Drive a simulated 1:5 car around a surveyed track and log it as real ROS bags, with the ground truth."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.table import Table

    from costmap_data.config import build_config
    from costmap_data.sim.synth import SynthConfig, SynthProgress, synth

    cfg = build_config(
        SynthConfig, config, runs=runs, duration_s=duration, camera_hz=camera_hz, format=fmt, seed=seed,
        track=track, image_size=parse_size(image_size, "--image-size") if image_size else None, workers=workers,
        camera_offset_ms=camera_offset_ms, jpeg_quality=jpeg_quality,
    )
    columns = (TextColumn("{task.description:<24}"), TextColumn("{task.fields[phase]:<8}"), BarColumn(),
               MofNCompleteColumn(), TextColumn("frames"), TextColumn("{task.fields[fps]}"), TimeElapsedColumn(),
               TimeRemainingColumn())
    tasks: dict[str, Any] = {}
    with Progress(*columns, console=console, transient=False) as bar:

        def show(p: SynthProgress) -> None:
            if p.run not in tasks:
                tasks[p.run] = bar.add_task(p.run, total=max(p.total, 1), phase=p.phase, fps="")
            task = tasks[p.run]
            elapsed = bar.tasks[task].elapsed or 0.0
            fps = f"{p.done / elapsed:5.1f} fr/s" if p.phase == "render" and elapsed > 0 and p.done else ""
            bar.update(task, total=max(p.total, 1), completed=p.done, phase=p.phase, fps=fps)

        result = synth(out_dir, cfg, progress=show)
    if result.skipped:
        console.print(result.message)
        return
    table = Table(title=f"synth: {out_dir}", show_edge=False)
    table.add_column("run", no_wrap=True)
    for col in ("frames", "target m/s", "mean m/s", "max m/s", "dist m"):
        table.add_column(col, justify="right")
    for r in result.runs:
        if r.skipped:
            table.add_row(r.name + " (kept)", str(r.frames), f"{r.target_speed:.1f}", "-", "-", "-")
        else:
            table.add_row(r.name, str(r.frames), f"{r.target_speed:.1f}", f"{r.mean_speed:.2f}",
                          f"{r.max_speed:.2f}", f"{r.distance_m:.0f}")
    console.print(table)
    for sub in ("bags", "survey", "rig", "truth"):
        console.print(f"  {sub + ':':<8} {out_dir / sub}", soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Attach ``synth``."""
    app.command("synth")(synth_command)
