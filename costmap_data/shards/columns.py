"""Per-frame dataset layouts ("columns"): inferred from the first frame, checked for every later frame."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from costmap_data.errors import ShardError
from costmap_data.shards import digest as dg
from costmap_data.shards.layout import StoragePolicy
from costmap_data.shards.packed import PackedWriter


@dataclass
class Column:
    """The layout of one per-frame dataset: kind, dtype and trailing shape, fixed by the first frame."""

    name: str
    kind: str
    dtype: np.dtype
    trail: tuple[int, ...]

    @property
    def row_bytes(self) -> int:
        return int(np.prod(self.trail, dtype=np.int64)) * self.dtype.itemsize if self.kind == dg.FIXED else 0

    def h5_dtype(self) -> Any:
        """The h5py dtype of a fixed or str column (bytes columns are packed: :mod:`costmap_data.shards.packed`)."""
        import h5py

        if self.kind == dg.STR:
            return h5py.string_dtype("utf-8")
        return self.dtype


def _immutable(v: memoryview) -> bool:
    """Whether a memoryview is a flat byte view of memory nobody can change through Python: of a ``bytes`` object
    or of a read-only memory map (e.g. a message's bytes inside a log being read)."""
    import mmap

    return (v.readonly and v.ndim == 1 and v.format == "B" and v.c_contiguous
            and isinstance(v.obj, bytes | mmap.mmap))


def _frozen(values: Any) -> list[Any]:
    """A list of the values with bytearray/memoryview copied to bytes: the writer hashes and writes them later
    (on another thread), so a caller reusing its buffer must not change what gets stored. A view of immutable
    bytes (:func:`_immutable`) is kept as it is: the blob write is then its only copy."""
    return [bytes(v) if isinstance(v, bytearray) or (isinstance(v, memoryview) and not _immutable(v)) else v
            for v in values]


def value_len(v: Any, kind: str) -> int:
    """Payload bytes of one bytes/str element (:func:`costmap_data.shards.digest.as_bytes`'s length, no copy)."""
    if isinstance(v, bytes):
        return len(v)
    if isinstance(v, memoryview):
        return v.nbytes
    return len(dg.as_bytes(v, kind))


def is_bytes(v: Any) -> bool:
    return isinstance(v, bytes | bytearray | memoryview)


def update_digest(h: Any, kind: str, values: Any) -> None:
    """:func:`costmap_data.shards.digest.update_digest` (the same digest) without copying bytes elements that are
    views: each element's length, then the element's buffer itself."""
    if kind != dg.BYTES:
        dg.update_digest(h, kind, values)
        return
    for v in values:
        if not (isinstance(v, bytes) or (isinstance(v, memoryview) and _immutable(v))):
            v = dg.as_bytes(v, kind)
        h.update(len(v).to_bytes(8, "little"))  # a flat byte view: len is its byte count
        h.update(v)


def payload_bytes(kind: str, values: Any) -> int:
    """:func:`costmap_data.shards.digest.payload_bytes` without copying views."""
    if kind == dg.FIXED:
        return dg.payload_bytes(kind, values)
    return sum(value_len(v, kind) for v in values)


def kind_of_value(name: str, value: Any) -> tuple[str, np.ndarray | None]:
    if is_bytes(value):
        return dg.BYTES, None
    if isinstance(value, str):
        return dg.STR, None
    arr = np.asarray(value)
    if arr.dtype.kind not in "biufc":
        raise ShardError(
            f"dataset {name!r}: values of dtype {arr.dtype} cannot be stored",
            hint="pass numeric/bool arrays, bytes (encoded data) or str",
        )
    return dg.FIXED, arr


def column_from_batch(name: str, values: Any) -> tuple[Column, Any, int]:
    """Infer a column from a batch; returns it, the normalised values and the row count."""
    if isinstance(values, list | tuple) and values and (is_bytes(values[0]) or isinstance(values[0], str)):
        kind = dg.BYTES if is_bytes(values[0]) else dg.STR
        return Column(name, kind, np.dtype(object), ()), _frozen(values), len(values)
    kind, arr = kind_of_value(name, values)
    if kind != dg.FIXED or arr is None or arr.ndim == 0:
        raise ShardError(f"dataset {name!r}: a batch needs a leading frame axis (an array or a list)")
    if 0 in arr.shape[1:]:
        raise ShardError(f"dataset {name!r}: per-frame shape {arr.shape[1:]} has a zero-size axis")
    return Column(name, dg.FIXED, arr.dtype, tuple(arr.shape[1:])), arr, int(arr.shape[0])


def normalise(col: Column, values: Any) -> tuple[Any, int]:
    """Check a batch against its column; returns values in the column's form and the row count."""
    if col.kind == dg.FIXED:
        arr = np.asarray(values)
        if arr.ndim == 0 or tuple(arr.shape[1:]) != col.trail:
            raise ShardError(
                f"dataset {col.name!r}: frame shape {tuple(arr.shape[1:]) if arr.ndim else ()} differs from the "
                f"first frame's {col.trail}",
                hint="every frame of a dataset must have the same shape; store variable-size data as bytes",
            )
        if arr.dtype != col.dtype:
            if not np.can_cast(arr.dtype, col.dtype, casting="same_kind"):
                raise ShardError(f"dataset {col.name!r}: dtype {arr.dtype} does not fit the first frame's {col.dtype}")
            arr = arr.astype(col.dtype)
        return arr, int(arr.shape[0])
    want = is_bytes if col.kind == dg.BYTES else (lambda v: isinstance(v, str))
    vals = _frozen(values)
    for v in vals:
        if not want(v):
            raise ShardError(f"dataset {col.name!r}: expected {col.kind} per frame, got {type(v).__name__}")
    return vals, len(vals)


def write_rows(ds: Any, a: int, col: Column, values: Any) -> None:
    """Write rows ``a : a + len(values)`` of ``ds`` (grown as needed): a :class:`PackedWriter` for bytes columns
    (appended in order), an h5py dataset otherwise (vlen strings through an object array)."""
    n = len(values)
    if n == 0:
        return
    if col.kind == dg.BYTES:
        ds.write(a, values)
        return
    if ds.shape[0] < a + n:
        ds.resize(a + n, axis=0)
    if col.kind == dg.FIXED:
        ds[a : a + n] = values
        return
    out = np.empty(n, dtype=object)
    out[:] = values
    ds[a : a + n] = out


def row_bytes_of(cols: Mapping[str, Column], batch: Mapping[str, Any], n: int) -> np.ndarray:
    per_row = np.full(n, sum(c.row_bytes for c in cols.values()), dtype=np.int64)
    for name, col in cols.items():
        if col.kind != dg.FIXED:
            per_row += np.fromiter((value_len(v, col.kind) for v in batch[name]), np.int64, count=n)
    return per_row


def create_dataset(group: Any, col: Column, policy: StoragePolicy, n: int) -> Any:
    """Create a dataset of ``n`` rows, resizable along the frame axis, chunked and filtered by ``policy``; for a
    bytes column the :class:`PackedWriter` of its extents and blob (0 rows: :func:`write_rows` appends them)."""
    if col.kind == dg.BYTES:
        return PackedWriter(group, col.name, policy)
    if col.kind == dg.FIXED:
        chunks = (policy.chunk_frames(col.row_bytes),) + col.trail
        kwargs = policy.filter_kwargs()
    else:
        chunks = (policy.vlen_chunk_frames,)
        kwargs = {}
    return group.create_dataset(
        col.name,
        shape=(n,) + col.trail,
        dtype=col.h5_dtype(),
        maxshape=(None,) + col.trail,
        chunks=chunks,
        **kwargs,
    )
