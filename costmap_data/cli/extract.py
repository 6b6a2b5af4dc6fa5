"""``costmap-data extract BAGS... --out DATA``: logs -> ``DATA/raw/<run>/`` raw frame and series shards."""

from __future__ import annotations

from pathlib import Path

import typer

from costmap_data.cli._options import ExecutorKind, Quiet, RayAddress, stage_executor
from costmap_data.cli._topics import (
    CameraInfoTopic,
    CameraTopic,
    ChassisTopic,
    ExcludeTopics,
    GpsTopic,
    ImuTopic,
    IncludeTopics,
    OdomTopic,
    OptionalTypestore,
    TopicMap,
    globs,
    topic_roles,
)
from costmap_data.cli.common import command
from costmap_data.progress import StageProgress


def register(app: typer.Typer) -> None:
    """Attach the ``extract`` command."""

    @app.command("extract")
    @command
    def extract(
        bags: list[Path] = typer.Argument(..., help="Bag files and/or folders (searched recursively)."),
        out: Path = typer.Option(..., "--out", "-o", help="Data folder; runs go to OUT/raw/<run>/."),
        workers: int | None = typer.Option(None, "--workers", "-j", help="Parallel processes (0: one per core)."),
        config_file: Path | None = typer.Option(None, "--config", help="YAML/TOML file with extract settings."),
        typestore: OptionalTypestore = None,
        use_log_time: bool | None = typer.Option(
            None, "--use-log-time/--use-header-stamp", help="Stamp with the log time instead of header.stamp."
        ),
        image_check: str | None = typer.Option(
            None, "--image-check", help="decode (default: decode every JPEG/PNG once, strictly), full (decode and "
            "a full-resolution test for garbage blocks: slower, for when no corrupt frame may pass) or header "
            "(parse only)."
        ),
        camera_topic: CameraTopic = None,
        camera_info_topic: CameraInfoTopic = None,
        imu_topic: ImuTopic = None,
        gps_topic: GpsTopic = None,
        odom_topic: OdomTopic = None,
        chassis_topic: ChassisTopic = None,
        topic_map: TopicMap = None,
        include_topics: IncludeTopics = None,
        exclude_topics: ExcludeTopics = None,
        start: float | None = typer.Option(
            None, "--start", help="Keep messages from this time: seconds after the log's first message, or an "
            "absolute UNIX time in seconds (>= 1e9). [dim]\\[default: the log's start][/dim]"),
        end: float | None = typer.Option(
            None, "--end", help="Keep messages up to this time (units as --start). [dim]\\[default: the log's "
            "end][/dim]"),
        keep_going: bool = typer.Option(
            False, "--keep-going",
            help="Exit 0 even if some logs failed. Without it every log is still tried and the good ones are "
            "written, but the exit code is 9 when any failed.",
        ),
        executor: ExecutorKind = None,
        ray_address: RayAddress = None,
        quiet: Quiet = False,
    ) -> None:
        """Extract camera frames (JPEG bytes kept as logged) and IMU/GPS/odometry/chassis/camera_info series."""
        from rich.markup import escape

        from costmap_data.bags.config import ExtractConfig, default_workers
        from costmap_data.bags.discover import discover
        from costmap_data.bags.errors import BagsFailed
        from costmap_data.bags.extract import extract as run_extract
        from costmap_data.cli.common import console
        from costmap_data.config import build_config, read_config_file
        from costmap_data.errors import ConfigError

        base = read_config_file(config_file) if config_file else {}
        cameras = None
        if camera_topic and "," in camera_topic:  # several cameras: the first is the camera role, one set each
            camera_topic, *more = [t.strip() for t in camera_topic.split(",") if t.strip()]
            cameras = more
        roles = topic_roles(base.get("topics"), topic_map, camera=camera_topic, camera_info=camera_info_topic,
                            imu=imu_topic, gps=gps_topic, odom=odom_topic, chassis=chassis_topic)
        config = build_config(ExtractConfig, config_file, typestore=typestore, use_log_time=use_log_time,
                              image_check=image_check, topics=roles.model_dump(), start=start, end=end,
                              cameras=cameras,
                              include_topics=globs(include_topics), exclude_topics=globs(exclude_topics))
        n_workers = default_workers() if not workers else workers  # 0, as for synth/sync/label: one per core
        if n_workers < 1:
            raise ConfigError(f"--workers must be 0 (one per core) or more, got {n_workers}")
        sources = discover(bags)
        console.print(f"extract: {len(sources)} log(s) -> {out / 'raw'} with {n_workers} worker(s)", soft_wrap=True)
        with StageProgress(console, "extract", "msgs") as bar:
            result = run_extract(bags, out, config, workers=n_workers, progress=bar.update, sources=sources,
                                 executor=stage_executor(executor, ray_address, workers))
            for run in result.runs:
                if run.status != "done":
                    bar.update(run.run_id, 1, 1)
        for run in result.runs:
            if run.status == "failed":
                console.print(f"[bold red]FAILED[/bold red]  {escape(run.error)}", soft_wrap=True)
                continue
            if run.status == "skipped":
                console.print(f"skipped {escape(run.run_id)}: up to date in {escape(run.out_dir)}")
                continue
            series = ", ".join(f"{k} {v}" for k, v in sorted(run.series.items())) or "no series"
            console.print(f"done    {escape(run.run_id)}: {run.frames} frames, {series} -> {escape(run.out_dir)}")
            for warning in run.warnings:
                console.print(f"  [yellow]warning:[/yellow] {escape(warning)}", soft_wrap=True)
        failed = result.failed
        if failed and not keep_going:
            raise BagsFailed("extract", failed, total=len(result.runs))
        if failed:
            console.print(f"extract: {len(failed)} log(s) failed; exit status 0 because of --keep-going")
