"""``costmap-data export RUN --format onnx|torchscript --out FILE``: a deployable network."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli._options import Json, Quiet, emit_json
from costmap_data.cli.common import command, console


@command
def export_command(
    run: Path = typer.Argument(..., help="Run folder written by costmap-data train."),
    fmt: str = typer.Option(..., "--format", "-f", help="onnx (onnxruntime, TensorRT, C++) or torchscript (libtorch)."),
    out: Path = typer.Option(..., "--out", "-o", help="File to write (e.g. costmap.onnx); FILE.json describes it."),
    checkpoint: str = typer.Option("best", "--checkpoint", help="best, last or a path to a .pt file."),
    as_json: Json = False,
    quiet: Quiet = False,
) -> None:
    """Export the network with its normalisation: input 'image' uint8 (N, H, W, 3) BGR at the input size, output
    'cost' float32 (N, 128, 160) in [0, 1]; checked against predict (to 1e-4) before it is written."""
    from costmap_data.export import export_run

    with console.status(f"export: tracing {run} to {fmt}"):
        result = export_run(run, fmt, out, which=checkpoint)
    if as_json:
        emit_json({"path": result.path, "format": result.format, "input_shape": list(result.input_shape),
                   "output_shape": list(result.output_shape), "target": result.target,
                   "max_abs_diff": result.max_abs_diff, "sidecar": result.sidecar})
    n, h, w, c = result.input_shape
    _, oh, ow = result.output_shape
    console.print(f"export: {result.target} network -> {result.path} ({result.format}); input 'image' uint8 "
                  f"({n}, {h}, {w}, {c}) BGR, output 'cost' float32 ({n}, {oh}, {ow}) in [0, 1]; matches predict to "
                  f"{result.max_abs_diff:.1e}", soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Attach ``export``."""
    app.command("export")(export_command)
