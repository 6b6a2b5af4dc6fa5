"""Read versioned HDF5 shards, refusing files this version of the package cannot read.

:func:`open_shard` checks, in this order, and raises with these texts (``<path>:`` first):

* missing file -> :class:`ShardError` ``shard not found``
* unreadable -> :class:`ShardError` ``truncated or not an HDF5 file: re-run the stage that wrote it``
* no schema -> :class:`ShardError` ``not a costmap-data shard (no 'schema' attribute) …``
* unknown name -> :class:`SchemaError` ``schema 'X' is not supported; expected one of … (upgrade costmap-data …)``
* other kind than asked -> :class:`SchemaError` ``schema 'X' is not supported; expected 'Y' (…)``
* newer major -> :class:`SchemaError` ``… (written by a newer costmap-data (schema 2.0); upgrade costmap-data)``
* older major -> :class:`SchemaError` ``… (written by an older costmap-data (schema 0.3); re-run the stage …)``
* no marker -> :class:`ShardError` ``incomplete shard (no 'complete' marker): … re-run the stage that wrote it``

A newer *minor* version of a known major is read (minor versions only add content).

DataLoader workers: a :class:`Shard` holds no HDF5 handle across ``fork`` or pickling. It reopens its file
lazily in whichever process first touches a dataset after a fork/unpickle, so pass ``Shard`` objects (or paths)
to a ``Dataset`` and let each worker open its own handle; never share one h5py handle between processes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from costmap_data.errors import SchemaError, ShardError
from costmap_data.shards import digest as dg
from costmap_data.shards.layout import (
    READ_CACHE_BYTES,
    READ_CACHE_SLOTS,
    SCHEMAS,
    format_version,
    parse_version,
    pattern_glob,
    pattern_regex,
)
from costmap_data.shards.packed import PackedReader, is_packed, kind_of

RERUN = "re-run the stage that wrote it"


def py_value(value: Any) -> Any:
    """An h5py attribute value as plain Python (bytes -> str, numpy -> list/scalar)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray):
        return [py_value(v) for v in value.tolist()] if value.dtype.kind in "OSU" else value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _h5open(path: Path) -> Any:
    import h5py
    import hdf5plugin  # noqa: F401  (registers the Zstd/LZ4 filters: without it compressed datasets do not read)

    return h5py.File(path, "r", rdcc_nbytes=READ_CACHE_BYTES, rdcc_nslots=READ_CACHE_SLOTS, locking=_locking())


def _locking() -> str | None:
    """HDF5 file locking of the reader: ``HDF5_USE_FILE_LOCKING`` when the user set it, else ``best-effort`` (lock
    where the file system can, never fail where it cannot). Both match a plain ``h5py.File(path)`` opened later in
    the same process; ``locking=False`` did not ("file locking flag values don't match")."""
    import os

    return None if "HDF5_USE_FILE_LOCKING" in os.environ else "best-effort"


def _json_attr(path: Path, attrs: dict[str, Any], key: str, default: Any) -> Any:
    raw = attrs.get(key)
    if raw is None:
        return default
    try:
        return json.loads(raw) if isinstance(raw, str) else raw
    except json.JSONDecodeError as err:
        raise ShardError(f"root attribute {key!r} is not valid JSON ({err}): {RERUN}", path=path) from err


def check_schema(path: Path, attrs: dict[str, Any], expected: str | None) -> tuple[str, tuple[int, int]]:
    """Check a root's ``schema``/``schema_version``/``complete`` attributes; returns ``(schema, version)``."""
    name = attrs.get("schema")
    if name is None:
        raise ShardError(
            "not a costmap-data shard (no 'schema' attribute): write it with costmap_data.shards or " + RERUN,
            path=path,
        )
    name = str(name)
    if name not in SCHEMAS:
        raise SchemaError(
            path,
            found=name,
            expected="one of " + ", ".join(sorted(SCHEMAS)),
            hint="written by another tool or a newer costmap-data; upgrade costmap-data",
        )
    if expected is not None and name != expected:
        raise SchemaError(
            path, found=name, expected=repr(expected), hint=f"this file holds {name} data; pass a {expected} file"
        )
    raw = attrs.get("schema_version")
    version = parse_version(raw) if raw is not None else None
    if version is None:
        raise ShardError(f"malformed or missing schema_version {raw!r} (expected 'MAJOR.MINOR'): {RERUN}", path=path)
    known = SCHEMAS[name]
    found = format_version(version)
    if version[0] > known[0]:
        raise SchemaError(
            path,
            found=f"{name} {found}",
            expected=f"{name} {known[0]}.x",
            hint=f"written by a newer costmap-data (schema {found}); upgrade costmap-data",
        )
    if version[0] < known[0]:
        raise SchemaError(
            path,
            found=f"{name} {found}",
            expected=f"{name} {known[0]}.x",
            hint=f"written by an older costmap-data (schema {found}); {RERUN} with this version",
        )
    if attrs.get("complete") is not True:
        raise ShardError(f"incomplete shard (no 'complete' marker): its writer was interrupted; {RERUN}", path=path)
    return name, version


class Shard:
    """A read-only, validated view of one shard file; a context manager.

    Attributes: ``path``, ``schema``, ``schema_version`` ``(major, minor)``, ``producer_version``, ``frames``,
    ``config`` (dict), ``inputs`` (list of ``{"path", "blake3" or "sha256", "size"}``), ``attrs`` (every root
    attribute as plain Python). The HDF5 handle is opened per process (see the module docstring).
    """

    def __init__(self, path: Path | str, schema: str | None = None) -> None:
        self.path = Path(path)
        self._expected = schema
        self._file: Any = None
        self._handles: dict[str, tuple[Any, str]] = {}
        self._pid = -1
        h5 = self._open()
        try:
            attrs = {k: py_value(v) for k, v in h5.attrs.items()}
            self.schema, self.schema_version = check_schema(self.path, attrs, schema)
            self.config: dict[str, Any] = _json_attr(self.path, attrs, "config", {})
            self.inputs: list[dict[str, Any]] = _json_attr(self.path, attrs, "inputs", [])
        except BaseException:
            self.close()  # a refused file must not stay open (it would block writers and tests)
            raise
        self.attrs = attrs
        self.producer_version = str(attrs.get("producer_version", ""))
        self.frames = int(attrs.get("frames", 0))

    def _open(self) -> Any:
        if not self.path.is_file():
            raise ShardError("shard not found", path=self.path, hint="check the path or " + RERUN)
        try:
            self._file = _h5open(self.path)
        except OSError as err:
            raise ShardError(f"truncated or not an HDF5 file: {RERUN} [{err}]", path=self.path) from err
        self._pid = os.getpid()
        self._handles = {}
        return self._file

    @property
    def file(self) -> Any:
        """The h5py.File of this process (reopened after a fork or unpickling)."""
        if self._file is None or self._pid != os.getpid():
            self._file = None
            self._open()
        return self._file

    def __getitem__(self, name: str) -> Any:
        try:
            obj = self.file[name]
        except KeyError as err:
            raise ShardError(f"no dataset {name!r}; it has {sorted(self.keys())}", path=self.path) from err
        import h5py

        if not isinstance(obj, h5py.Dataset):
            raise ShardError(f"{name!r} is a group, not a dataset; use .group({name!r})", path=self.path)
        return obj

    def __contains__(self, name: str) -> bool:
        return name in self.file

    def keys(self) -> list[str]:
        """Names of the root's datasets and groups."""
        return list(self.file.keys())

    def datasets(self) -> list[str]:
        """Names of the root's datasets."""
        import h5py

        return [k for k, v in self.file.items() if isinstance(v, h5py.Dataset)]

    def group(self, name: str) -> Any:
        """The h5py.Group ``name``."""
        import h5py

        obj = self.file.get(name)
        if not isinstance(obj, h5py.Group):
            raise ShardError(f"no group {name!r}; it has {sorted(self.keys())}", path=self.path)
        return obj

    def _dataset(self, name: str) -> tuple[Any, str]:
        """Cached (dataset, kind) of this process's handle: per-frame reads skip the name lookup. For a bytes
        column the dataset is its :class:`~costmap_data.shards.packed.PackedReader` (extents loaded once)."""
        if self._file is None or self._pid != os.getpid():
            self.file  # noqa: B018  (reopens and clears the cache)
        hit = self._handles.get(name)
        if hit is None:
            ds = self[name]
            kind = kind_of(ds)
            if kind == dg.BYTES:
                if not is_packed(ds):
                    raise ShardError(f"{name}: bytes stored as HDF5 vlen (the schema 1 layout), not packed: {RERUN}",
                                     path=self.path)
                ds = PackedReader(ds, self.path)
            hit = self._handles[name] = (ds, kind)
        return hit

    def read(self, name: str, index: Any = slice(None)) -> Any:
        """Read ``name[index]``: a numpy array, or ``bytes``/``list[bytes]`` (bytes), ``str``/``list[str]``.

        ``index``: an int, a slice, or a list / 1-D array of ints in any order and with repeats (a sampler's batch);
        h5py itself only takes increasing indices, so those are read sorted and put back in the asked order.
        Bytes columns read a contiguous run of frames with one blob read (:mod:`costmap_data.shards.packed`).
        """
        ds, kind = self._dataset(name)
        if kind == dg.BYTES:
            return ds.read(index)
        if isinstance(index, list) or (isinstance(index, np.ndarray) and index.ndim == 1 and index.dtype.kind in "iu"):
            rows = np.asarray(index, dtype=np.int64)
            if rows.size and (rows.min() < -ds.shape[0] or rows.max() >= ds.shape[0]):
                raise ShardError(f"{name}: index out of range for {ds.shape[0]} frames", path=self.path)
            rows = np.where(rows < 0, rows + ds.shape[0], rows)
            uniq, back = np.unique(rows, return_inverse=True)
            got = self._read(ds, kind, uniq if uniq.size else slice(0, 0))
            return got[back] if kind == dg.FIXED else [got[i] for i in back]
        return self._read(ds, kind, index)

    @staticmethod
    def _read(ds: Any, kind: str, index: Any) -> Any:
        if kind == dg.FIXED:
            return ds[index]
        data = ds.asstr()[index]
        return data if isinstance(data, str) else list(data)

    def __len__(self) -> int:
        return self.frames

    def close(self) -> None:
        """Close this process's handle (a later access reopens it)."""
        if self._file is not None and self._pid == os.getpid():
            self._file.close()
        self._file = None
        self._handles = {}

    def __enter__(self) -> Shard:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_file"], state["_pid"], state["_handles"] = None, -1, {}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def __repr__(self) -> str:
        return f"Shard({str(self.path)!r}, {self.schema} {format_version(self.schema_version)}, frames={self.frames})"


def open_shard(path: Path | str, schema: str | None = None) -> Shard:
    """Open and check a shard (``schema``: the kind the caller needs, or any known kind)."""
    return Shard(path, schema)


def list_shards(folder: Path | str, pattern: str, *, strict: bool = False) -> list[Path]:
    """Complete shards named by ``pattern`` in ``folder``, sorted by index; never temporaries.

    A file with a matching name that is unreadable or lacks the ``complete`` marker is left out. With
    ``strict=True`` such a file raises :class:`ShardError`, and so does a numbered set that is not whole (an index
    missing, a count that differs from the recorded ``shard_count``, shards of two different writes); ``validate``
    reports the same problems.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    rx = pattern_regex(pattern)
    found: list[tuple[int, Path, Any, Any]] = []
    for p in folder.iterdir():
        m = rx.match(p.name)
        if not m or not p.is_file():
            continue
        meta = _set_meta(p)
        if meta is None:
            if strict:
                raise ShardError(f"incomplete or unreadable shard: {RERUN}", path=p)
            continue
        found.append((int(m.group("index")) if m.groupdict().get("index") else 0, p, *meta))
    found.sort(key=lambda f: f[0])
    if strict and found and "{index" in pattern:
        indices = [f[0] for f in found]
        counts, ids = {f[2] for f in found}, {f[3] for f in found}
        if len(ids) > 1 or len(counts) > 1 or indices != list(range(len(found))) or counts != {len(found)}:
            raise ShardError(
                f"shard set {pattern_glob(pattern)} is not whole: indices {indices}, "
                f"shard_count {sorted(map(str, counts))}, {len(ids)} write(s); {RERUN}",
                path=folder,
            )
    return [f[1] for f in found]


def _set_meta(path: Path) -> tuple[Any, Any] | None:
    """``(shard_count, set_id)`` of a complete shard (``None`` entries for single files); ``None`` if the file is
    unreadable or incomplete."""
    try:
        with _h5open(path) as h5:
            if py_value(h5.attrs.get("complete")) is not True:
                return None
            return py_value(h5.attrs.get("shard_count")), py_value(h5.attrs.get("set_id"))
    except OSError:
        return None
