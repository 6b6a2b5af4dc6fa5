"""``costmap-data drive`` (closed-loop MPPI laps, one setting or a sweep) and ``costmap-data table1``."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli._options import Device, Json, Quiet, cfg_option, emit_json, emit_text, shown_default
from costmap_data.cli.common import command, console
from costmap_data.progress import StageProgress

M = "costmap_data.control.drive:DriveConfig"
MPPI = "costmap_data.control.config:MPPIConfig"


def _floats(text: str, what: str) -> list[float]:
    from costmap_data.errors import ConfigError

    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError as err:
        raise ConfigError(f"{what} {text!r} must be comma-separated numbers, e.g. 5,6,7,8") from err


@command
def drive_command(
    run: Path | None = typer.Argument(None, help="Training run folder (for --costmap model)."),
    costmap: str | None = cfg_option(M, "costmap", "truth", "--costmap",
                                     help="Map MPPI plans on: truth, model, oracle-topdown or oracle-imageplane."),
    speed: float | None = cfg_option(M, "target_speed", "6.0", "--speed", help="Target speed (m/s)."),
    laps: int | None = cfg_option(M, "laps", "10", "--laps", help="Laps to attempt."),
    direction: str | None = cfg_option(M, "direction", "ccw", "--direction", help="ccw or cw."),
    sweep: str | None = typer.Option(None, help="Comma-separated target speeds, e.g. 5,6,7,8 (overrides --speed)."),
    directions: str | None = typer.Option(None, help="Comma-separated directions for a sweep, e.g. ccw,cw."),
    track: Path | None = typer.Option(None, help="Survey to drive on. " + shown_default("the built-in track")),
    world_seed: int | None = cfg_option(M, "world_seed", "0", "--world-seed",
                                        help="Synth seed of the world the network was trained in."),
    rollouts: int | None = cfg_option(MPPI, "rollouts", "1920", "--rollouts", help="MPPI rollouts (as AutoRally)."),
    horizon: int | None = cfg_option(MPPI, "horizon", "75", "--horizon",
                                     help="MPPI horizon steps of 0.02 s (the paper's 1.5 s)."),
    controller_model: str | None = cfg_option(M, "controller_model", "nn", "--controller-model",
                                              help="Model MPPI plans with: nn, bicycle-mismatch or bicycle-nominal."),
    dynamics_model: Path | None = typer.Option(None, "--dynamics-model", help="Network .npz for --controller-model "
                                               "nn (AutoRally's format). " + shown_default("the shipped fit")),
    map_latency_ms: float | None = typer.Option(None, "--map-latency-ms", help="Age of a map when it arrives. "
                                                + shown_default("measured inference time; 0 for an oracle")),
    seed: int | None = cfg_option(M, "seed", "0", "--seed", help="Seed of the noise, lighting and mismatch."),
    seeds: str | None = typer.Option(None, help="Comma-separated seeds for a sweep, e.g. 0,1,2 (overrides --seed)."),
    device: Device = None,
    out_dir: Path | None = typer.Option(None, "--out", "-o", help="Output folder. "
                                        + shown_default("RUN/drive or ./drive")),
    config: Path | None = typer.Option(None, help="YAML/TOML DriveConfig file (mppi settings under 'mppi')."),
    as_json: Json = False,
    quiet: Quiet = False,
) -> None:
    """Drive laps with MPPI on the truth map or a network's maps; write laps.csv, summary.json, a PNG."""
    from costmap_data.config import build_config, read_config_file
    from costmap_data.control.drive import DriveConfig, run_drive
    from costmap_data.control.table import write_sweep_summary, write_table

    base = read_config_file(config) if config is not None else {}
    mppi = dict(base.get("mppi", {}))
    if rollouts is not None:
        mppi["rollouts"] = rollouts
    if horizon is not None:
        mppi["horizon"] = horizon
    cfg = build_config(DriveConfig, config, costmap=costmap, target_speed=speed, laps=laps, direction=direction,
                       track=track, world_seed=world_seed, device=device, mppi=mppi or None,
                       controller_model=controller_model, dynamics_model=dynamics_model,
                       map_latency_ms=map_latency_ms, seed=seed)
    speeds = _floats(sweep, "--sweep") if sweep else [cfg.target_speed]
    dirs = [d.strip() for d in directions.split(",")] if directions else [cfg.direction.value]
    seed_list = [int(v) for v in _floats(seeds, "--seeds")] if seeds else [cfg.seed]
    root = out_dir or (run / "drive" if run is not None else Path("drive"))
    summaries = []
    settings = [(d, v, k) for k in seed_list for d in dirs for v in speeds]
    for d, v, k in settings:
        one = build_config(DriveConfig, None, **{**cfg.model_dump(), "target_speed": v, "direction": d,
                                                  "seed": k})
        name = f"{one.costmap.value}-{one.direction.value}-{v:g}mps" + (f"-seed{k}" if len(seed_list) > 1 else "")
        folder = root / name if (len(settings) > 1 or out_dir is None) else root
        with StageProgress(console, "drive", "laps", transient=True) as bar:

            def progress(done: int, total: int, t: float, bar: StageProgress = bar, name: str = name) -> None:
                bar.update(name, done, total, extra=f"{t:.0f} s simulated")

            result, s = run_drive(one, run, folder, progress)
        if result is None:
            console.print(f"drive {name}: nothing to do, {folder} is up to date")
        avg = f"{s['avg_lap_s']:.2f} s" if s["avg_lap_s"] else "–"
        console.print(f"drive {name}: {s['laps_completed']}/{s['laps_attempted']} laps, {s['failures']} "
                      f"failure(s), avg lap {avg}, top speed {s['top_speed_mps']:.2f} m/s -> {folder}")
        summaries.append(s)
    if len(summaries) > 1:
        write_sweep_summary(root / "sweep.json", summaries)
        write_table(root / "table1.md", summaries)
        console.print(f"drive: table {root / 'table1.md'}")
    if as_json:
        emit_json({"out_dir": root, "summaries": summaries})


@command
def table1_command(
    folders: list[Path] = typer.Argument(..., help="Drive output folders (searched for summary.json)."),
    out_file: Path | None = typer.Option(None, "--out", "-o", help="Also write the Markdown table here."),
    as_json: Json = False,
    quiet: Quiet = False,
) -> None:
    """The paper's Table 1 (avg lap time and top speed per method, speed, direction) from drive outputs."""
    import json

    from costmap_data.control.table import table1
    from costmap_data.errors import InputError
    from costmap_data.io import atomic_write_text

    paths = sorted({p for f in folders for p in ([f] if f.name == "summary.json" else f.rglob("summary.json"))})
    if not paths:
        raise InputError("no summary.json found", path=folders[0], hint="run `costmap-data drive` first")
    summaries = [json.loads(p.read_text(encoding="utf-8")) for p in paths]
    table = table1(summaries)
    if as_json:
        emit_json({"summaries": {str(p): s for p, s in zip(paths, summaries, strict=True)}, "markdown": table})
    else:
        emit_text(table)
    if out_file is not None:
        atomic_write_text(out_file, table)


def register(app: typer.Typer) -> None:
    """Attach ``drive`` and ``table1``."""
    app.command("drive")(drive_command)
    app.command("table1")(table1_command)
