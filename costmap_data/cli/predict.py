"""``costmap-data predict``: cost maps from a trained run for images, a shard or a DATA folder."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli._options import Device, Quiet, resolve_device
from costmap_data.cli.common import command, console
from costmap_data.progress import StageProgress


@command
def predict_command(
    run: Path = typer.Argument(..., help="Run folder written by costmap-data train."),
    source: Path = typer.Argument(..., help="An image, a folder of images, a shard (.h5) or a DATA folder."),
    out_dir: Path = typer.Option(..., "--out", "-o", help="Folder for <name>.png and <name>.npy cost maps."),
    device: Device = None,
    checkpoint: str = typer.Option("best", "--checkpoint", help="best, last or a path to a .pt file."),
    batch_size: int = typer.Option(16, "--batch-size", help="Images per forward pass."),
    quiet: Quiet = False,
) -> None:
    """Predict 160x128 cost maps (PNG: cost x 255, white = no track; NPY: float32 in [0, 1])."""
    from costmap_data.errors import ConfigError
    from costmap_data.train.predict import predict

    if device not in (None, "auto", "cpu", "cuda") and not device.startswith("cuda:"):
        raise ConfigError(f"--device {device!r} is not auto, cpu or cuda")
    with StageProgress(console, "predict", "images", transient=True) as bar:
        result = predict(run, source, out_dir, device=resolve_device(device), which=checkpoint,
                         batch_size=batch_size, progress=lambda n: bar.update("", n))
    console.print(f"wrote {result.count} cost maps (.png + .npy) to {out_dir}")


def register(app: typer.Typer) -> None:
    app.command("predict")(predict_command)
