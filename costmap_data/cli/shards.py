"""``costmap-data shards inspect|validate PATH``: look inside HDF5 shards and check them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from costmap_data.cli._options import Quiet
from costmap_data.cli.common import command, console, out

PATH_HELP = "A shard file (.h5) or a folder; folders are searched recursively for *.h5 files."


def _files(path: Path) -> list[Path]:
    from costmap_data.errors import ShardError

    if path.is_file():
        return [path]
    if path.is_dir():
        files = sorted(p for p in path.rglob("*.h5") if p.is_file())
        if not files:
            raise ShardError(
                "no .h5 files in this folder", path=path, hint="pass a shard file or a stage output folder"
            )
        return files
    raise ShardError("no such file or folder", path=path, hint="pass a shard file or a folder of shards")


def _size(n: int | None) -> str:
    if n is None:
        return "-"
    for unit in ("B", "KB", "MB", "GB"):
        if abs(n) < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n = n / 1000  # type: ignore[assignment]
    return str(n)


def _when(ns: Any) -> str:
    import datetime

    if not isinstance(ns, int):
        return "?"
    return datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _print_description(doc: dict[str, Any]) -> None:
    from rich.table import Table

    a = doc["attrs"]
    head = f"{a.get('schema')} {a.get('schema_version')}   frames {a.get('frames')}"
    if "shard_index" in a:
        first = a.get("frame_offset", 0)
        head += (
            f"   (shard {a['shard_index']} of {a.get('shard_count')}: frames {first}..{first + a.get('frames', 0) - 1}"
            f" of {a.get('set_frames')})"
        )
    out.print(f"[bold]{doc['path']}[/bold]", soft_wrap=True)
    out.print(f"  schema    {head}", soft_wrap=True, markup=False)
    out.print(
        f"  producer  {a.get('producer')}, written {_when(a.get('created_ns'))}, {_size(doc['file_bytes'])} on disk",
        soft_wrap=True,
        markup=False,
    )
    inputs = a.get("inputs") if isinstance(a.get("inputs"), list) else []
    for i, rec in enumerate(inputs or [{}]):
        label = "inputs  " if i == 0 else "        "
        alg = "blake3" if "blake3" in rec else "sha256"
        text = f"{rec.get('path')}  {alg} {str(rec.get(alg))[:16]}  {_size(rec.get('size'))}" if rec else "-"
        out.print(f"  {label}  {text}", soft_wrap=True, markup=False)
    out.print(f"  config    {json.dumps(a.get('config'), sort_keys=True)}", soft_wrap=True, markup=False)
    extra = {k: v for k, v in a.items() if k not in _CONTRACT}
    if extra:
        out.print(f"  attrs     {json.dumps(extra, sort_keys=True, default=str)}", soft_wrap=True, markup=False)
    table = Table(show_edge=False, pad_edge=False, box=None, header_style="bold")
    for col, justify in (("dataset", "left"), ("shape", "left"), ("dtype", "left"), ("chunks", "left"),
                         ("codec", "left"), ("payload", "right"), ("stored", "right"), ("ratio", "right")):  # fmt: skip
        table.add_column(col, justify=justify, no_wrap=True)  # type: ignore[arg-type]
    rows = [("", doc["datasets"])] + [(f"{g}/", grp["datasets"]) for g, grp in doc["groups"].items()]
    for prefix, datasets in rows:
        for name, d in datasets.items():
            table.add_row(
                prefix + name,
                "(" + ", ".join(map(str, d["shape"])) + ")",
                d["dtype"],
                "(" + ", ".join(map(str, d["chunks"])) + ")" if d["chunks"] else "contiguous",
                d["codec"],
                _size(d["nbytes"]),
                "(heap)" if d["dtype"] == "str" or d["dtype"].startswith("vlen") else _size(d["stored_bytes"]),
                f"{d['ratio']:.2f}x" if d["ratio"] is not None else "-",
            )
    # piped or captured output defaults to 80 columns, which would elide shapes and codecs: render wider
    from rich.console import Console

    Console(file=out.file, width=max(out.width, 132), highlight=False).print(table)


_CONTRACT = {
    "schema", "schema_version", "producer", "producer_version", "config", "inputs", "frames", "created_ns",
    "complete", "shard_index", "shard_count", "frame_offset", "set_frames", "set_id",
}  # fmt: skip


def register(app: typer.Typer) -> None:
    """Attach the ``shards`` command group."""
    shards_app = typer.Typer(help="Inspect and validate versioned HDF5 shards.", no_args_is_help=True)

    @shards_app.command("inspect")
    @command
    def inspect_cmd(
        path: Path = typer.Argument(..., help=PATH_HELP),
        as_json: bool = typer.Option(False, "--json", help="Print the descriptions as JSON on stdout."),
        quiet: Quiet = False,
    ) -> None:
        """Show schema, version, frames, datasets (shape, dtype, chunks, codec, ratio) and provenance."""
        from costmap_data.errors import ShardError
        from costmap_data.shards.describe import describe

        docs, failed = [], []
        for f in _files(path):
            try:
                docs.append(describe(f))
            except ShardError as err:
                failed.append(err.message)
        if as_json:
            typer.echo(json.dumps(docs, indent=2, sort_keys=True, default=str))
        else:
            for doc in docs:
                _print_description(doc)
        if failed:
            raise ShardError(f"{len(failed)} file(s) could not be read: " + " | ".join(failed))

    @shards_app.command("validate")
    @command
    def validate_cmd(
        path: Path = typer.Argument(..., help=PATH_HELP),
        no_checksums: bool = typer.Option(
            False, "--no-checksums", help="Skip re-reading every dataset to compare its sha256 (metadata only)."
        ),
        quiet: Quiet = False,
    ) -> None:
        """Check every shard against its JSON Schema, frame counts and recorded checksums; exit non-zero listing
        the problems."""
        from costmap_data.errors import ShardError
        from costmap_data.progress import StageProgress
        from costmap_data.shards.validate import validate_path

        with StageProgress(console, "validate", "files", transient=True) as bar:
            results = validate_path(path, checksums=not no_checksums, progress=bar.callback())
        bad = {k: v for k, v in results.items() if v}
        for name, problems in results.items():
            if problems:
                for line in problems:
                    out.print(f"FAIL {line}", soft_wrap=True, markup=False)
            else:
                out.print(f"OK   {name}", soft_wrap=True, markup=False)
        if not results:
            raise ShardError(
                "no .h5 files in this folder", path=path, hint="pass a shard file or a stage output folder"
            )
        if bad:
            count = sum(len(v) for v in bad.values())
            raise ShardError(f"{count} problem(s) in {len(bad)} of {len(results)} checked file(s)/set(s); see above")
        console.print(f"{len(results)} file(s) valid", soft_wrap=True)

    app.add_typer(shards_app, name="shards")
