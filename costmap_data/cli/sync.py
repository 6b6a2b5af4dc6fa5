"""``costmap-data sync``: one pose per camera frame in the survey's map frame, with quality flags."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli._options import ExecutorKind, Json, Quiet, RayAddress, cfg_option, emit_json, stage_executor
from costmap_data.cli.common import command, console
from costmap_data.progress import StageProgress

M = "costmap_data.sync.config:SyncConfig"


@command
def sync_command(
    data: Path = typer.Argument(..., help="Data folder holding raw/ (the output of extract)."),
    survey: Path = typer.Option(..., "--survey", help="Survey of the track: GeoJSON, or synth's OUT/survey/ folder."),
    camera_offset_ms: float | None = cfg_option(
        M, "camera_offset_ms", "0.0", "--camera-offset-ms",
        help="Camera − pose clock offset to remove from the camera stamps (ms)."),
    max_gap_ms: float | None = cfg_option(
        M, "max_gap_ms", "100.0", "--max-gap-ms",
        help="Frames whose bracketing pose samples are further apart are not usable (ms)."),
    estimate_offset: bool = typer.Option(
        False, "--estimate-offset", help="Estimate the camera offset from image motion vs the pose yaw."),
    extrinsics: Path | None = typer.Option(
        None, "--extrinsics", help="Rig extrinsics YAML: T_base_gps (antenna lever arm) and T_base_imu."),
    workers: int | None = cfg_option(M, "workers", "1", "--workers", help="Parallel processes across runs."),
    config: Path | None = typer.Option(None, "--config", help="YAML/TOML/JSON file with sync settings."),
    executor: ExecutorKind = None,
    ray_address: RayAddress = None,
    as_json: Json = False,
    quiet: Quiet = False,
) -> None:
    """Synchronise every run of DATA/raw into DATA/synced/<run>/ (poses.h5, sync_report.json, sync.png)."""
    import dataclasses

    from costmap_data.config import build_config
    from costmap_data.errors import ConfigError
    from costmap_data.sync.config import SyncConfig
    from costmap_data.sync.sync import sync

    if not data.is_dir():
        raise ConfigError("data folder not found", path=data, hint="pass the folder given to extract --out")
    if not survey.exists():
        raise ConfigError("--survey not found", path=survey)
    if extrinsics is not None and not extrinsics.is_file():
        raise ConfigError("--extrinsics file not found", path=extrinsics)
    cfg = build_config(SyncConfig, config, survey=survey, extrinsics=extrinsics, camera_offset_ms=camera_offset_ms,
                       max_gap_ms=max_gap_ms, estimate_offset=estimate_offset or None, workers=workers)

    with StageProgress(console, "sync", "runs") as bar:
        result = sync(data, cfg, lambda run, done, total: bar.update("", done, total, extra=run),
                      executor=stage_executor(executor, ray_address, cfg.workers))
    if as_json:
        emit_json({"out_dir": result.out_dir, "no_op": result.no_op, "failed": result.failed,
                   "runs": [dataclasses.asdict(r) for r in result.runs]})
    if result.no_op:
        console.print(f"sync: nothing to do, {len(result.runs)} run(s) up to date in {result.out_dir}")
        return
    for r in result.runs:
        if r.status == "skipped":
            console.print(f"  {r.run}: up to date")
            continue
        off = f"camera offset {r.camera_offset_ms:+.1f} ms"
        if r.offset_estimate is not None:
            off += f" (estimated ± {r.offset_estimate['sigma_ms']:.1f} ms)"
        rms = "" if r.odom_to_map_rms_m is None else f", odom→map RMS {100 * r.odom_to_map_rms_m:.1f} cm"
        flagged = ", ".join(f"{k} {v}" for k, v in r.reasons.items() if k != "ok" and v)
        console.print(f"  {r.run}: {r.usable}/{r.frames} frames usable ({flagged or 'none flagged'}); "
                      f"{r.pose_source}, {off}{rms}")
    console.print(f"sync: wrote {result.out_dir}")


def register(app: typer.Typer) -> None:
    """Attach ``sync``."""
    app.command("sync")(sync_command)
