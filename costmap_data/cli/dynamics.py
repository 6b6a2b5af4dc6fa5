"""``costmap-data fit-dynamics``: a 6-32-32-4 dynamics network (AutoRally's format) fitted to synth truth files."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli._options import Json, Quiet, emit_json
from costmap_data.cli.common import command, console


@command
def fit_dynamics_command(
    synth_out: Path = typer.Argument(..., help="Output folder of `costmap-data synth` (reads truth/*.h5)."),
    out_file: Path = typer.Option(..., "--out", "-o", help="Network file to write (.npz; a .json report beside)."),
    epochs: int = typer.Option(60, "--epochs", help="Training epochs.", min=1),
    seed: int = typer.Option(0, "--seed", help="Seed of the initialisation and the batch order."),
    as_json: Json = False,
    quiet: Quiet = False,
) -> None:
    """Fit MPPI's dynamics network to logged synthetic driving; report one-step and 1.5 s rollout errors."""
    from costmap_data.control.fit import fit_dynamics, summary_lines

    report = fit_dynamics(synth_out, out_file, epochs=epochs, seed=seed, log=None if quiet else console.print)
    if as_json:
        emit_json(report)
        return
    for line in summary_lines(report):
        console.print(line)
    console.print(f"fit-dynamics: wrote {out_file} and {out_file.with_suffix('.json')}")


def register(app: typer.Typer) -> None:
    app.command("fit-dynamics")(fit_dynamics_command)
