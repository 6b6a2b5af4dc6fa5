"""``costmap-data label``: project the surveyed track into image-plane and top-down targets."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import typer

from costmap_data.cli._options import (
    ExecutorKind,
    Json,
    Quiet,
    RayAddress,
    cfg_option,
    emit_json,
    shown_default,
    stage_executor,
)
from costmap_data.cli.common import command, console, parse_size
from costmap_data.progress import StageProgress

M = "costmap_data.label.config:LabelConfig"


@command
def label_command(
    data: Path = typer.Argument(..., help="Data folder holding raw/ and synced/ (output of extract + sync)."),
    homography: bool = typer.Option(True, "--homography/--no-homography",
                                    help="Use the paper's flat-ground homography projection (the only method)."),
    survey: Path | None = typer.Option(None, help="Survey: GeoJSON, AutoRally boundaries/cost-map .npz or "
                                       "track_data.txt. " + shown_default("the built-in track")),
    camera: Path = typer.Option(..., help="ROS camera_info YAML of the logged camera."),
    extrinsics: Path = typer.Option(..., help="Rig extrinsics YAML (T_base_camera, T_base_imu, T_base_gps)."),
    input_size: str | None = cfg_option(M, "input_size", "640x512", "--input-size",
                                        help="Network input size WIDTHxHEIGHT (targets: a quarter of it)."),
    td_resolution: float | None = cfg_option(M, "td_resolution", "0.1", "--td-resolution",
                                             help="Top-down target resolution, metres per pixel."),
    split_by: str | None = cfg_option(M, "split_by", "run", "--split-by", help="Split unit: run or day."),
    test_fraction: float | None = cfg_option(M, "test_fraction", "0.2", "--test-fraction",
                                             help="Fraction of runs (or days) held out for test."),
    val_fraction: float | None = cfg_option(M, "val_fraction", "0.2", "--val-fraction",
                                            help="Fraction of runs (or days) that choose the checkpoint."),
    workers: int | None = cfg_option(M, "workers", "0", "--workers", help="Parallel processes across runs "
                                     "(0: cores)."),
    images: str | None = cfg_option(M, "images", "reference", "--images",
                                    help="reference: read each frame's image from DATA/raw (nothing copied; keep "
                                    "raw/ beside labeled/); copy: store the image bytes in the labelled shards too."),
    config: Path | None = typer.Option(None, help="YAML/TOML file with label settings."),
    allow_missing: bool = typer.Option(False, "--allow-missing",
                                       help="Label the synced runs even if some extracted runs have no complete "
                                       "synced output (they are listed in a warning)."),
    truth: Path | None = typer.Option(None, help="A synth world's truth/ folder: report the label error per frame."),
    executor: ExecutorKind = None,
    ray_address: RayAddress = None,
    as_json: Json = False,
    quiet: Quiet = False,
) -> None:
    """Label every synced run of DATA into DATA/labeled/<run>/ shards and write DATA/manifest.json."""
    from costmap_data.config import build_config
    from costmap_data.errors import ConfigError
    from costmap_data.label.config import LabelConfig
    from costmap_data.label.label import LabelInputs, label

    if not homography:
        raise ConfigError("only the homography method is implemented; drop --no-homography")
    sizes = {}
    if input_size is not None:
        w, h = parse_size(input_size, "--input-size")
        sizes = {"input_size": (w, h), "output_size": (w // 4, h // 4)}
    cfg = build_config(LabelConfig, config, **sizes,
                       td_resolution=td_resolution, split_by=split_by, test_fraction=test_fraction,
                       val_fraction=val_fraction, images=images,
                       workers=workers)
    for path, what in ((camera, "--camera"), (extrinsics, "--extrinsics")):
        if not path.is_file():
            raise ConfigError(f"{what} file not found", path=path)
    if survey is not None and not survey.exists():
        raise ConfigError("--survey file not found", path=survey)
    if not data.is_dir():
        raise ConfigError("data folder not found", path=data, hint="pass the folder given to extract --out")
    if truth is not None and not truth.is_dir():
        raise ConfigError("--truth folder not found", path=truth, hint="pass the truth/ folder of a synth world")

    with StageProgress(console, "label", "frames") as bar:
        result = label(LabelInputs(data, survey, camera, extrinsics, truth=truth), cfg, bar.update,
                       allow_missing=allow_missing, executor=stage_executor(executor, ray_address, cfg.workers))
    if as_json:
        emit_json({"manifest": result.manifest, "labelled": result.labelled, "skipped_frames": result.skipped_frames,
                   "up_to_date": result.up_to_date, "no_op": result.no_op,
                   "label_error": {e.run: asdict(e) for e in result.label_error}})
    for e in result.label_error:
        console.print(f"label error {e.run}: median {e.median_m:.3f} m, 90th percentile {e.p90_m:.3f} m "
                      f"(worst frame {e.worst_p90_m:.3f} m), median {e.median_px:.1f} px over {e.matched}/{e.frames} "
                      f"frames; per frame in {e.csv}")
    if result.no_op:
        console.print(f"label: nothing to do, {len(result.up_to_date)} run(s) up to date ({result.manifest})")
        return
    total = sum(result.labelled.values())
    skipped = sum(result.skipped_frames.values())
    console.print(f"label: {total} frames in {len(result.labelled)} run(s), {skipped} unusable frame(s) left "
                  f"out, {len(result.up_to_date)} run(s) already done; manifest {result.manifest}")


@command
def show_command(
    data: Path = typer.Argument(..., help="Data folder with labeled/ shards."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for the PNG sheets."),
    run: list[str] | None = typer.Option(None, "--run", help="Run id (repeatable). " + shown_default("all runs")),
    frames: int = typer.Option(4, min=1, help="Sheets per run, evenly spaced."),
    quiet: Quiet = False,
) -> None:
    """Write PNG sheets (camera + projected track | image-plane target | top-down target + FOV)."""
    from costmap_data.label.show import show

    with StageProgress(console, "show", "sheets", transient=True) as bar:
        result = show(data, out, list(run) if run else None, frames, progress=bar.update)
    n = sum(len(v) for v in result.sheets.values())
    console.print(f"show: {n} sheet(s) in {out}")


def register(app: typer.Typer) -> None:
    """Attach ``label`` and ``show``."""
    app.command("label")(label_command)
    app.command("show")(show_command)
