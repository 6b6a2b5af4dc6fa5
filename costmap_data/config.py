"""Typed stage configurations.

Every stage config is a pydantic model deriving from :class:`StageConfig`: each field has a type, a default and a
one-line ``description``. A config is built once, before any heavy work, from (lowest to highest priority) the
defaults, an optional YAML/TOML file, and command-line overrides; unknown keys are errors. The resolved config is
saved as JSON next to the stage's output and into every shard it writes.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from costmap_data.errors import ConfigError

C = TypeVar("C", bound="StageConfig")


class StageConfig(BaseModel):
    """Base class of stage configs: strict about unknown keys, validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)

    def to_json(self) -> str:
        """The resolved config as canonical JSON (sorted keys), as stored in outputs and fingerprints."""
        return json.dumps(self.model_dump(mode="json"), sort_keys=True)

    def save(self, path: Path) -> None:
        """Write the resolved config as pretty JSON, atomically."""
        from costmap_data.io import atomic_write_text

        atomic_write_text(path, json.dumps(self.model_dump(mode="json"), indent=2, sort_keys=True) + "\n")


def read_config_file(path: Path) -> dict[str, Any]:
    """Read a YAML (``.yaml``/``.yml``), TOML (``.toml``) or JSON config file into a dict."""
    if not path.is_file():
        raise ConfigError("config file not found", path=path, hint="pass an existing YAML or TOML file")
    suffix = path.suffix.lower()
    try:
        text = path.read_text(encoding="utf-8")
        if suffix in (".yaml", ".yml"):
            data = yaml.safe_load(text)
        elif suffix == ".toml":
            data = tomllib.loads(text)
        elif suffix == ".json":
            data = json.loads(text)
        else:
            raise ConfigError(
                f"unknown config file type {suffix!r}", path=path, hint="use .yaml, .yml, .toml or .json"
            )
    except (yaml.YAMLError, tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"cannot parse config file: {err}", path=path) from err
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("config file must hold a mapping of field names to values", path=path)
    return data


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def build_config(cls: type[C], file: Path | None = None, **overrides: Any) -> C:
    """Build and validate a config: defaults < ``file`` < ``overrides`` (``None`` overrides are ignored).

    Raises :class:`ConfigError` naming the field and the problem when validation fails.
    """
    data: dict[str, Any] = read_config_file(file) if file is not None else {}
    data = _merge(data, {k: v for k, v in overrides.items() if v is not None})
    try:
        return cls.model_validate(data)
    except ValidationError as err:
        given = {k for k, v in overrides.items() if v is not None}
        problems = "; ".join(f"{_where(e['loc'], given)}: {e['msg']}" for e in err.errors())
        from_file = file is not None and any(not e["loc"] or e["loc"][0] not in given for e in err.errors())
        raise ConfigError(f"invalid {cls.__name__}: {problems}", path=file if from_file else None) from err


def _where(loc: tuple[Any, ...], given: set[str]) -> str:
    """The field's dotted name, or ``--flag`` when its bad value came from a command-line option (an override):
    the error then blames the option, not the config file."""
    if loc and loc[0] in given and len(loc) == 1:
        return f"--{str(loc[0]).replace('_', '-')}"
    return ".".join(str(p) for p in loc) or "<root>"
