"""Option conventions shared by every command: config-backed defaults shown in ``--help``, ``--quiet``, ``--json``.

A config-backed option defaults to ``None`` (so a ``--config`` file's value is not overridden by a literal CLI
default) and its help shows the config model's default. The model is not imported here (``--help`` must not pay for
torch); instead every option records ``(model, field, shown)`` in :data:`CONFIG_DEFAULTS` and a test checks each
shown value against the model.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

CONFIG_DEFAULTS: list[tuple[str, str, str]] = []
"""``("package.module:Model", "field", "shown text")`` for every config-backed option, checked by the tests."""


def shown_default(text: str) -> str:
    """The ``[default: …]`` suffix in typer's own style (dim), for help texts that state a default themselves."""
    return f"[dim]\\[default: {text}][/dim]"


REQUIRED = "[dim red]\\[required][/dim red]"
"""typer's ``[required]`` mark, for options that are required but cannot be declared so (an alias, a mode)."""


def cfg_option(model: str, field: str, shown: str, *decls: str, help: str, **kwargs: Any) -> Any:
    """A ``typer.Option(None, …)`` whose help ends with the config model's default ``shown``.

    ``model`` is ``"costmap_data.x.y:ModelName"``; ``field`` the model field the option overrides.
    """
    CONFIG_DEFAULTS.append((model, field, shown))
    return typer.Option(None, *decls, help=f"{help} {shown_default(shown)}", **kwargs)


QUIET_HELP = "Print nothing but errors (and --json output): no progress, no summary lines."
JSON_HELP = "Print one JSON document to stdout; human-readable lines go to stderr."
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help=QUIET_HELP)]
Json = Annotated[bool, typer.Option("--json", help=JSON_HELP)]
Device = Annotated[str | None, typer.Option("--device", help="auto (cuda when available), cpu, cuda or cuda:N. "
                                            + shown_default("auto"))]


def out_folder(option: Path | None, positional: Path | None, command_name: str) -> Path:
    """The output folder from ``--out``, or from the deprecated positional OUT (with a warning on stderr)."""
    from costmap_data.cli.common import console
    from costmap_data.errors import ConfigError

    if option is not None and positional is not None and option != positional:
        raise ConfigError(f"{command_name}: give the output folder once, as --out (got {positional} and {option})")
    if option is None and positional is None:
        raise ConfigError(f"{command_name} needs an output folder", hint=f"costmap-data {command_name} --out OUT")
    if option is None:
        console.print(f"[yellow]warning:[/yellow] `{command_name} OUT` is deprecated; write `{command_name} --out "
                      "OUT`", soft_wrap=True)
        assert positional is not None
        return positional
    return option


def resolve_device(name: str | None) -> str:
    """``auto`` (or None) → ``cuda`` when torch sees a GPU, else ``cpu`` (one rule for every command)."""
    from costmap_data.inference import resolve_device as inference_resolve

    return inference_resolve(name or "auto")


def emit_json(doc: Any) -> None:
    """Write ``doc`` as ONE JSON document on stdout (paths and enums as strings)."""
    import json

    typer.echo(json.dumps(doc, indent=2, sort_keys=True, default=str))


def emit_text(text: str) -> None:
    """Write ``text`` (Markdown tables) on stdout exactly as given: never wrapped, whatever the width or pipe."""
    typer.echo(text.rstrip("\n"))


EXECUTOR_HELP = ("Where the per-run (and per-chunk) work runs: local (this machine's process pool) or ray (a Ray "
                 "cluster; every node must see the input and output paths). " + shown_default("local"))
RAY_ADDRESS_HELP = ("Ray cluster to use with --executor ray: auto (the cluster this machine joined with `ray start`), "
                    "HOST:PORT of the head, or unset (RAY_ADDRESS, else a private cluster on this machine).")
ExecutorKind = Annotated[str | None, typer.Option("--executor", help=EXECUTOR_HELP)]
RayAddress = Annotated[str | None, typer.Option("--ray-address", help=RAY_ADDRESS_HELP)]


def stage_executor(kind: str | None, address: str | None, workers: int | None = None) -> Any:
    """The executor the stage gets: ``None`` for ``local`` (the stage's own process pool), a Ray executor else."""
    from costmap_data.errors import ConfigError

    kind = kind or "local"
    if kind not in ("local", "ray"):
        raise ConfigError(f"--executor must be local or ray, not {kind!r}")
    if kind == "local":
        if address:
            raise ConfigError("--ray-address needs --executor ray")
        return None
    from costmap_data.executor import make_executor

    return make_executor("ray", workers or 0, address)
