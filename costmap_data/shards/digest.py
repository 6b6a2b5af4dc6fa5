"""Value kinds of shard datasets and the content digest stored with each of them.

A dataset is one of three kinds:

* ``fixed``: a numeric or bool numpy array, first axis = frame;
* ``bytes``: variable-length bytes per frame, e.g. encoded JPEG images, stored packed (schema major 2: an extents
  table and one uint8 blob, :mod:`costmap_data.shards.packed`; major 1 used ``h5py.vlen_dtype(np.uint8)``);
* ``str``: variable-length UTF-8 text per frame.

The digest of a dataset is a hash over its logical content in frame order: for ``fixed`` the little-endian
C-order bytes of the array in the dataset's dtype (bool as one byte 0/1); for ``bytes`` and ``str`` each element
as its length (8-byte little-endian) followed by its bytes (UTF-8 for ``str``). It does not depend on chunking or
compression nor on the bytes' layout, so it is computed while writing and re-computed by ``validate`` from what
``Shard.read`` returns.

The hash is BLAKE3 (schema minor version 1.1 and later; ~5-10x faster than sha256 on one core) or sha256 (1.0
files, or when the ``blake3`` package is missing). The dataset attribute's *name* records the algorithm: a
dataset carries ``blake3`` or ``sha256`` (64 hex digits) and readers accept either (:func:`stored_digest`).
Input records name theirs the same way (schema 1.2: ``{"path", "blake3", "size"}``; before: ``"sha256"``),
hashed by :func:`tree_digest`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

BLAKE3 = "blake3"
SHA256 = "sha256"
ALGORITHMS = (BLAKE3, SHA256)
"""Dataset digest algorithms, as the names of the dataset attribute that holds the hex digest."""

FIXED = "fixed"
BYTES = "bytes"
STR = "str"
PACKED_UINT8 = "packed-uint8"
"""dtype name of a packed bytes column (:mod:`costmap_data.shards.packed`)."""


def kind_of_dtype(dtype: np.dtype) -> str:
    """The kind of an h5py dataset dtype (a packed bytes column's extents are int64: its kind comes from its
    layout attribute, :func:`costmap_data.shards.packed.kind_of`)."""
    import h5py

    if h5py.check_string_dtype(dtype) is not None:
        return STR
    if h5py.check_vlen_dtype(dtype) is not None:
        return BYTES
    return FIXED


def dtype_name(dtype: np.dtype, *, packed: bool = False) -> str:
    """Stable dtype name used in descriptions and JSON Schemas: ``int64``, ``float16``, ``bool``, ``str``,
    ``packed-uint8`` (``packed``: the extents of a packed bytes column), ``vlen-uint8`` (schema 1 bytes)."""
    import h5py

    if packed:
        return PACKED_UINT8
    if h5py.check_string_dtype(dtype) is not None:
        return "str"
    base = h5py.check_vlen_dtype(dtype)
    if base is not None:
        return f"vlen-{np.dtype(base).name}"
    return np.dtype(dtype).name


def canonical_fixed(arr: np.ndarray) -> np.ndarray:
    """``arr`` as C-contiguous little-endian (no copy when it already is)."""
    if arr.dtype.byteorder == ">":
        arr = arr.astype(arr.dtype.newbyteorder("<"))
    return np.ascontiguousarray(arr)


def update_digest(h: Any, kind: str, values: Any) -> None:
    """Feed a block of rows of one dataset into hashlib object ``h`` (see the module docstring)."""
    if kind == FIXED:
        h.update(canonical_fixed(np.asarray(values)).reshape(-1).view(np.uint8).data)
        return
    for v in values:
        b = as_bytes(v, kind)
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)


def as_bytes(v: Any, kind: str) -> bytes:
    """One variable-length element as bytes (str -> UTF-8, uint8 array -> its bytes)."""
    if isinstance(v, str):
        return v.encode("utf-8")
    if isinstance(v, bytes | bytearray | memoryview):
        return bytes(v)
    return np.asarray(v, dtype=np.uint8).tobytes()


def default_algorithm() -> str:
    """The algorithm writers use: BLAKE3 when the ``blake3`` package is importable, else sha256."""
    try:
        import blake3  # noqa: F401
    except ImportError:
        return SHA256
    return BLAKE3


def new_hash(algorithm: str | None = None) -> Any:
    """A fresh hash object (``update``/``hexdigest``) of ``algorithm`` (default: :func:`default_algorithm`)."""
    algorithm = algorithm or default_algorithm()
    if algorithm == BLAKE3:
        import blake3

        return blake3.blake3(max_threads=1)  # one core: the SIMD kernel alone is ~5x sha256 here
    if algorithm == SHA256:
        return hashlib.sha256()
    raise ValueError(f"unknown digest algorithm {algorithm!r} (known: {', '.join(ALGORITHMS)})")


def file_digest(path: Path, algorithm: str | None = None) -> str:
    """Hex digest of a file's bytes (BLAKE3 reads it through a memory map; an empty file is hashed as b"")."""
    algorithm = algorithm or default_algorithm()
    h = new_hash(algorithm)
    if algorithm == BLAKE3 and Path(path).stat().st_size > 0:
        h.update_mmap(str(path))
        return str(h.hexdigest())
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
    return str(h.hexdigest())


def tree_digest(path: Path, algorithm: str | None = None) -> str:
    """Hex digest of a file, or of a folder: over its files' relative names and digests, sorted by name
    (``.tmp`` temporaries left out; with sha256 this is :func:`costmap_data.io.sha256_tree`)."""
    path = Path(path)
    if path.is_file():
        return file_digest(path, algorithm)
    h = new_hash(algorithm)
    for f in sorted(p for p in path.rglob("*") if p.is_file() and not p.name.endswith(".tmp")):
        h.update(str(f.relative_to(path)).encode())
        h.update(bytes.fromhex(file_digest(f, algorithm)))
    return str(h.hexdigest())


def stored_digest(attrs: Any) -> tuple[str, str] | None:
    """``(algorithm, hex digest)`` recorded in a dataset's attributes (BLAKE3 preferred), or None when neither."""
    for name in ALGORITHMS:
        value = attrs.get(name)
        if isinstance(value, bytes):
            value = value.decode("ascii", "replace")
        if isinstance(value, str):
            return name, value
    return None


def digest_of(kind: str, values: Any, algorithm: str | None = None) -> str:
    """Hex digest of one block holding a whole dataset."""
    h = new_hash(algorithm)
    update_digest(h, kind, values)
    return h.hexdigest()


def payload_bytes(kind: str, values: Sequence[Any] | np.ndarray) -> int:
    """Uncompressed payload of a block of rows (bytes)."""
    if kind == FIXED:
        return int(np.asarray(values).nbytes)
    return int(sum(len(as_bytes(v, kind)) for v in values))
