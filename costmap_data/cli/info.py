"""``costmap-data info BAG...``: what each log holds and which topics ``extract`` would use."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from costmap_data.cli._options import Quiet
from costmap_data.cli._topics import (
    CameraInfoTopic,
    CameraTopic,
    ChassisTopic,
    ExcludeTopics,
    GpsTopic,
    ImuTopic,
    IncludeTopics,
    OdomTopic,
    TopicMap,
    Typestore,
    globs,
    topic_roles,
)
from costmap_data.cli.common import command

if TYPE_CHECKING:
    from costmap_data.bags.info import BagInfo



def _fmt_ns(ns: int | None) -> str:
    return "-" if ns is None else f"{ns * 1e-9:.3f}"


def register(app: typer.Typer) -> None:
    """Attach the ``info`` command."""

    @app.command("info")
    @command
    def info(
        bags: list[Path] = typer.Argument(..., help="Bag files and/or folders (searched recursively)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON document to stdout instead of tables."),
        typestore: Typestore = "auto",
        camera_topic: CameraTopic = None,
        camera_info_topic: CameraInfoTopic = None,
        imu_topic: ImuTopic = None,
        gps_topic: GpsTopic = None,
        odom_topic: OdomTopic = None,
        chassis_topic: ChassisTopic = None,
        topic_map: TopicMap = None,
        include_topics: IncludeTopics = None,
        exclude_topics: ExcludeTopics = None,
        gap_factor: float = typer.Option(5.0, "--gap-factor", help="A gap is a pause > this many median periods."),
        quiet: Quiet = False,
    ) -> None:
        """Per topic: type, count, rate, time span and gaps; and the topics chosen for each role."""
        import json

        from rich.markup import escape

        from costmap_data.bags.config import InfoConfig
        from costmap_data.bags.discover import discover
        from costmap_data.bags.errors import BagsFailed
        from costmap_data.bags.info import bag_info
        from costmap_data.cli.common import console, out
        from costmap_data.config import build_config
        from costmap_data.errors import BagError
        from costmap_data.progress import StageProgress

        roles = topic_roles(None, topic_map, camera=camera_topic, camera_info=camera_info_topic,
                            imu=imu_topic, gps=gps_topic, odom=odom_topic, chassis=chassis_topic)
        config = build_config(InfoConfig, None, typestore=typestore, gap_factor=gap_factor,
                              topics=roles.model_dump(), include_topics=globs(include_topics),
                              exclude_topics=globs(exclude_topics))
        sources = discover(bags)
        infos: list[BagInfo] = []
        failed: dict[str, str] = {}
        with StageProgress(console, "info", "msgs", transient=True) as bar:
            for source in sources:

                def progress(done: int, total: int, run_id: str = source.run_id) -> None:
                    bar.update(run_id, done, max(total, done))

                try:
                    infos.append(bag_info(source, config, progress))
                except BagError as err:
                    failed[source.run_id] = err.message
                    console.print(f"[bold red]SKIPPED[/bold red] {escape(err.message)}", soft_wrap=True)
        if as_json:
            out.print_json(json.dumps({"bags": [i.to_dict() for i in infos], "failed": failed}))
        else:
            _print_tables(infos)
        if failed:
            raise BagsFailed("info", failed, total=len(sources))


def _print_tables(infos: list[BagInfo]) -> None:
    from rich.markup import escape
    from rich.table import Table

    from costmap_data.cli.common import out

    for info in infos:
        table = Table(title=f"{info.source}  (run {info.run_id}, {info.kind})", title_justify="left")
        for col in ("topic", "type", "count", "rate Hz", "start s", "span s", "gaps", "max gap s"):
            table.add_column(col, justify="left" if col in ("topic", "type") else "right", overflow="fold")
        for t in info.topics:
            span = None if t.start_ns is None or t.end_ns is None else t.end_ns - t.start_ns
            table.add_row(
                t.topic, t.msgtype, f"{t.messages}" if t.read == t.messages else f"{t.read}/{t.messages}",
                "-" if t.rate_hz is None else f"{t.rate_hz:.2f}", _fmt_ns(t.start_ns), _fmt_ns(span),
                str(t.gaps), _fmt_ns(t.max_gap_ns),
            )
        out.print(table)
        for role, choice in info.roles.items():
            others = [c for c in choice["candidates"] if c != choice["topic"]]
            extra = f"  (also: {', '.join(others)})" if others else ""
            out.print(escape(f"  {role:12s} {choice['topic'] or '-'}  [{choice['how']}]{extra}"))
        for warning in info.warnings:
            out.print(f"  [yellow]warning:[/yellow] {escape(warning)}", soft_wrap=True)
