"""Provenance of a shard: the contract attributes of its root and the records of its inputs."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data import __version__
from costmap_data.config import StageConfig
from costmap_data.errors import ShardError
from costmap_data.shards.digest import BLAKE3, default_algorithm, stored_digest, tree_digest
from costmap_data.shards.layout import SCHEMAS, format_version
from costmap_data.stage import config_json

RESERVED_ATTRS = frozenset(
    {
        "schema", "schema_version", "producer", "producer_version", "config", "inputs", "frames", "created_ns",
        "complete", "shard_index", "shard_count", "frame_offset", "set_frames", "set_id",
    }
)  # fmt: skip
"""Root attributes the writers own; caller ``attrs`` must not use these names."""

DATASET_ATTRS = frozenset({"blake3", "sha256", "nbytes", "layout", "blob"})
"""Dataset attributes the writers own."""


@dataclass(frozen=True)
class InputRecord:
    """One input a shard was made from: its absolute path, a digest of its content and its size in bytes.

    ``algorithm`` names the digest (:data:`~costmap_data.shards.digest.BLAKE3` from schema 1.2, ``sha256``
    before); the shard stores the record as ``{"path", <algorithm>: <hex digest>, "size"}`` (:meth:`as_json`).
    For a folder input (a rosbag2 directory) the digest is :func:`~costmap_data.shards.digest.tree_digest` and
    ``size`` the sum of its files' sizes.
    """

    path: str
    digest: str
    size: int
    algorithm: str = BLAKE3

    @classmethod
    def of(cls, path: Path | str, algorithm: str | None = None) -> InputRecord:
        """Hash ``path`` (cached per process by path, size and mtime, so a bag is hashed once per run)."""
        p = Path(path)
        if not p.exists():
            raise ShardError("input not found", path=p, hint="pass existing input files to the shard writer")
        if p.is_file():
            st = p.stat()
            size, mtime = st.st_size, st.st_mtime_ns
        else:
            files = [f for f in p.rglob("*") if f.is_file()]
            size = sum(f.stat().st_size for f in files)
            mtime = max((f.stat().st_mtime_ns for f in files), default=0)
        algorithm = algorithm or default_algorithm()
        # recorded absolute: a path relative to the writer's working directory means nothing anywhere else
        # (label records inputs inside DATA relative to DATA instead: costmap_data/paths.py)
        return cls(p.absolute().as_posix(), _hash_cached(str(p.resolve()), size, mtime, algorithm), size, algorithm)

    @classmethod
    def from_json(cls, record: Mapping[str, Any]) -> InputRecord:
        """A record as a shard stores it (either algorithm; BLAKE3 preferred when both are present)."""
        found = stored_digest(record)
        if found is None or "path" not in record or "size" not in record:
            raise ShardError(f"input record {dict(record)} has no path, size and blake3 or sha256 digest")
        return cls(str(record["path"]), found[1], int(record["size"]), found[0])

    def as_json(self) -> dict[str, Any]:
        """``{"path", <algorithm>, "size"}``, as stored in a shard's ``inputs``."""
        return {"path": self.path, self.algorithm: self.digest, "size": self.size}


@lru_cache(maxsize=256)
def _hash_cached(path: str, size: int, mtime_ns: int, algorithm: str) -> str:
    return tree_digest(Path(path), algorithm)


def _records(inputs: Sequence[InputRecord | Path | str]) -> list[InputRecord]:
    return [i if isinstance(i, InputRecord) else InputRecord.of(i) for i in inputs]


def attr_value(name: str, value: Any) -> Any:
    """A caller attribute as HDF5 can store it: scalars and numeric arrays as they are, anything else as JSON."""
    if isinstance(value, str | bytes | bool | int | float | np.generic):
        return value
    if isinstance(value, np.ndarray) and value.dtype.kind in "biuf":
        return value
    if (
        isinstance(value, list | tuple)
        and value
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        return np.asarray(value)
    try:
        return json.dumps(value, sort_keys=True)
    except TypeError as err:
        raise ShardError(f"attribute {name!r} of type {type(value).__name__} cannot be stored: {err}") from err


def _created_ns(given: int | None, records: Sequence[InputRecord] = ()) -> int:
    if given is not None:
        return int(given)
    epoch = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if epoch.isdigit():
        return int(epoch) * 1_000_000_000
    newest = inputs_time_ns([r.path for r in records])
    return newest if newest is not None else time.time_ns()


def inputs_time_ns(paths: Sequence[Path | str]) -> int | None:
    """The newest time of ``paths`` (a folder: of the files under it), ``None`` if none exist.

    A shard's time is its own ``created_ns`` (so a stage's output depends on its inputs' content, not on when
    they were copied), any other file's its modification time.
    """
    stamps: list[int] = []
    for path in map(Path, paths):
        files = [path] if path.is_file() else sorted(f for f in path.rglob("*") if f.is_file()) if path.is_dir() else []
        stamps.extend(_file_time_ns(f) for f in files if not f.name.endswith(".tmp"))
    return max(stamps) if stamps else None


def _file_time_ns(path: Path) -> int:
    if path.suffix == ".h5":
        import h5py

        try:
            with h5py.File(path, "r") as h5:
                value = h5.attrs.get("created_ns")
            if value is not None:
                return int(value)
        except (OSError, ValueError, TypeError):
            pass
    return path.stat().st_mtime_ns


def base_attrs(
    schema: str,
    config: StageConfig | Mapping[str, Any],
    inputs: Sequence[InputRecord | Path | str],
    attrs: Mapping[str, Any] | None,
    created_ns: int | None = None,
) -> dict[str, Any]:
    """The contract attributes of a shard root (without ``frames``/``complete``) plus the caller's ``attrs``.

    ``created_ns`` is, in order: the caller's stamp; ``SOURCE_DATE_EPOCH`` (the reproducible-builds convention,
    seconds since the epoch) when set; the newest time of the inputs (:func:`inputs_time_ns`), so the same inputs
    and config give byte-identical files; the wall-clock time of writing only for a shard without inputs on disk.
    """
    if schema not in SCHEMAS:
        raise ShardError(f"unknown schema {schema!r}; known: {', '.join(sorted(SCHEMAS))}")
    records = _records(inputs)
    out: dict[str, Any] = {
        "schema": schema,
        "schema_version": format_version(SCHEMAS[schema]),
        "producer": f"costmap-data {__version__}",
        "producer_version": __version__,
        "config": config_json(config),
        "inputs": json.dumps([r.as_json() for r in records]),
        "created_ns": _created_ns(created_ns, records),
    }
    for key, value in (attrs or {}).items():
        if key in RESERVED_ATTRS:
            raise ShardError(f"attribute {key!r} is reserved for the shard contract; choose another name")
        out[key] = attr_value(key, value)
    return out
