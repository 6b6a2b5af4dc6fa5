"""``costmap-data synth``: write a synthetic AutoRally-like world (bags, survey, rig, truth)."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli._options import (
    REQUIRED,
    ExecutorKind,
    Quiet,
    RayAddress,
    cfg_option,
    out_folder,
    shown_default,
    stage_executor,
)
from costmap_data.cli.common import command, console, parse_size

M = "costmap_data.sim.synth:SynthConfig"


@command
def synth_command(
    out_arg: Path | None = typer.Argument(None, metavar="[OUT]", help="Deprecated spelling of --out OUT."),
    out_opt: Path | None = typer.Option(None, "--out", "-o", help="Output folder (bags/, survey/, rig/, truth/). "
                                        + REQUIRED, show_default=False),
    runs: int | None = cfg_option(M, "runs", "4", "--runs", help="Number of runs, one bag each."),
    duration: float | None = cfg_option(M, "duration_s", "30.0", "--duration", help="Seconds per run."),
    camera_hz: float | None = cfg_option(M, "camera_hz", "40.0", "--camera-hz", help="Camera frame rate in Hz."),
    fmt: str | None = cfg_option(M, "format", "ros1", "--format", help="ros1 (.bag, lz4), ros2 (sqlite3) or mcap."),
    seed: int | None = cfg_option(M, "seed", "0", "--seed", help="Seed of everything random."),
    track: Path | None = typer.Option(None, "--track", help="Survey to drive on (npz, GeoJSON, cost map). "
                                      + shown_default("the built-in track")),
    tracks: str | None = cfg_option(M, "tracks", "builtin", "--tracks", help="builtin: every run on one track "
                                    "(--track or the built-in); random: a procedural track per run, surveys in "
                                    "OUT/survey/<run>/."),
    image_size: str | None = cfg_option(M, "image_size", "1280x1024", "--image-size",
                                        help="Camera image WIDTHxHEIGHT."),
    workers: int | None = cfg_option(M, "workers", "0", "--workers", help="Runs rendered at once (0: all cores)."),
    camera_offset_ms: float | None = cfg_option(M, "camera_offset_ms", "0.0", "--camera-offset-ms",
                                                help="Inject a camera - IMU clock offset (ms)."),
    jpeg_quality: int | None = cfg_option(M, "jpeg_quality", "90", "--jpeg-quality", help="JPEG quality 10-100."),
    config: Path | None = typer.Option(None, "--config", help="YAML/TOML/JSON file with SynthConfig fields."),
    executor: ExecutorKind = None,
    ray_address: RayAddress = None,
    quiet: Quiet = False,
) -> None:
    """Drive a simulated 1:5 car around a surveyed track and log it as real ROS bags, with the ground truth."""
    from rich.table import Table

    from costmap_data.config import build_config
    from costmap_data.progress import StageProgress
    from costmap_data.sim.synth import SynthConfig, SynthProgress, synth

    out_dir = out_folder(out_opt, out_arg, "synth")

    cfg = build_config(
        SynthConfig, config, runs=runs, duration_s=duration, camera_hz=camera_hz, format=fmt, seed=seed,
        track=track, tracks=tracks, image_size=parse_size(image_size, "--image-size") if image_size else None,
        workers=workers,
        camera_offset_ms=camera_offset_ms, jpeg_quality=jpeg_quality,
    )
    with StageProgress(console, "synth", "frames") as bar:

        def show(p: SynthProgress) -> None:
            bar.update(p.run, p.done, max(p.total, 1), extra=p.phase)

        result = synth(out_dir, cfg, progress=show, executor=stage_executor(executor, ray_address, cfg.workers))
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
