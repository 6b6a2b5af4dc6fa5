"""Packed storage of variable-length bytes columns (schema major 2): one byte blob plus a table of extents.

A ``bytes`` column ``NAME`` (e.g. raw frames' ``image``, the encoded JPEG of every frame) is two datasets:

``NAME``            int64 ``(frames, 2)``; row ``i`` = ``[start, stop)``, the byte range of frame ``i`` in the
                    blob. Attributes ``layout = "packed-bytes"``, ``blob`` (the blob's path from the file root),
                    the digest (``blake3``) and ``nbytes`` like every dataset.
``blobs/NAME``      uint8 ``(total bytes,)``: every frame's bytes concatenated in frame order, chunked
                    (``StoragePolicy.blob_chunk_bytes``), unfiltered (JPEG does not compress), resizable.

Frames are contiguous in frame order: row 0 starts at 0, each stop is the next start, the last stop is the blob's
length; empty elements are rows with ``start == stop``. The digest keeps its logical definition (each element's
8-byte little-endian length, then its bytes; :mod:`costmap_data.shards.digest`), so it does not depend on this
layout. Writing is one contiguous blob slice per flush instead of one HDF5 global-heap object per frame
(BENCHMARKS.md ``## shards``, "JPEG bytes"), and a read of a run of frames is one blob read.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import ShardError
from costmap_data.shards import digest as dg
from costmap_data.shards.layout import StoragePolicy

LAYOUT_ATTR = "layout"
"""Dataset attribute naming a non-plain layout."""
BLOB_ALIGN = 4096
"""A blob's chunk is ``StoragePolicy.blob_chunk_bytes``, or its first write rounded up to this when smaller (a
chunk is allocated whole: a 2-byte column must not take a MiB)."""
PACKED = "packed-bytes"
"""Value of :data:`LAYOUT_ATTR` on the extents dataset of a packed bytes column."""
BLOB_ATTR = "blob"
"""Attribute of the extents dataset: the path of its blob dataset from the file root."""
BLOBS = "blobs"
"""Group (beside the extents dataset) holding the blobs."""
RERUN = "re-run the stage that wrote it"


def _text(value: Any) -> str | None:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return value if isinstance(value, str) else None


def is_packed(ds: Any) -> bool:
    """Whether an h5py dataset is the extents table of a packed bytes column."""
    return _text(ds.attrs.get(LAYOUT_ATTR)) == PACKED


def kind_of(ds: Any) -> str:
    """The value kind (``fixed`` / ``bytes`` / ``str``) of a shard dataset: ``bytes`` for a packed column (from its
    layout attribute), otherwise from its dtype (:func:`costmap_data.shards.digest.kind_of_dtype`)."""
    if is_packed(ds):
        return dg.BYTES
    return dg.kind_of_dtype(ds.dtype)


def blob_path(ds: Any) -> str | None:
    """The blob path recorded on a packed extents dataset (``None`` when missing)."""
    return _text(ds.attrs.get(BLOB_ATTR))


def referenced_blobs(h5: Any) -> set[str]:
    """Paths (from the root, no leading ``/``) of every blob a packed dataset of ``h5`` refers to."""
    import h5py

    found: set[str] = set()

    def visit(_name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset) and is_packed(obj):
            path = blob_path(obj)
            if path:
                found.add(path.lstrip("/"))

    h5.visititems(visit)
    return found


# --------------------------------------------------------------------------------------------------- writing
class PackedWriter:
    """The two datasets of one packed column while it is written; :meth:`write` appends or fills rows."""

    def __init__(self, group: Any, name: str, policy: StoragePolicy) -> None:
        self.group, self.name, self.policy = group, name, policy
        self.extents = group.create_dataset(
            name,
            shape=(0, 2),
            dtype=np.int64,
            maxshape=(None, 2),
            chunks=(policy.chunk_frames(16), 2),
            **policy.filter_kwargs(),
        )
        self.extents.attrs[LAYOUT_ATTR] = PACKED
        self.extents.attrs[BLOB_ATTR] = f"{group.name.rstrip('/')}/{BLOBS}/{name}".lstrip("/")
        self.blob: Any = None  # created by the first write of rows (the writers never leave a column without rows):
        # a shard smaller than a chunk gets a smaller chunk
        self.end = 0  # bytes in the blob so far
        self.tail = b""  # the bytes of the blob's last chunk when it is partial (stored padded, see _write_chunks)
        self._buf = bytearray()  # where each write's chunks are assembled

    def _create_blob(self, first_bytes: int) -> Any:
        chunk = min(int(self.policy.blob_chunk_bytes), max(1, -(-first_bytes // BLOB_ALIGN)) * BLOB_ALIGN)
        return self.group.require_group(BLOBS).create_dataset(
            self.name, shape=(0,), dtype=np.uint8, maxshape=(None,), chunks=(max(1, chunk),)
        )

    @property
    def attrs(self) -> Any:
        return self.extents.attrs

    def write(self, a: int, values: Sequence[Any], digest: Any = None) -> None:
        """Write rows ``a : a + len(values)``, which must follow the rows written so far (frames stay in order).

        ``values`` are ``bytes`` or flat read-only byte views. ``digest`` (a hash object), when given, is fed
        the rows' logical digest (:mod:`costmap_data.shards.digest`: each row's 8-byte length, then its bytes),
        each row hashed right after it is copied, while it is in the CPU cache."""
        n = len(values)
        if a != self.extents.shape[0]:
            raise ShardError(f"packed column {self.extents.name!r}: rows must be appended in order (at {a})")
        if n == 0:
            return
        lengths = np.fromiter((len(v) for v in values), np.int64, count=n)
        stops = self.end + np.cumsum(lengths)
        extents = np.empty((n, 2), np.int64)
        extents[:, 1] = stops
        extents[0, 0] = self.end
        extents[1:, 0] = stops[:-1]
        total = int(stops[-1])
        self.extents.resize(a + n, axis=0)
        self.extents[a : a + n] = extents
        if self.blob is None:
            self.blob = self._create_blob(total)
        if total > self.end:
            self.blob.resize(total, axis=0)
            self._write_chunks(values, total - self.end, digest)
        elif digest is not None:  # rows that are all empty
            for v in values:
                digest.update(len(v).to_bytes(8, "little"))
        self.end = total

    def _write_chunks(self, values: Sequence[Any], nbytes: int, digest: Any) -> None:
        """Store the blob from the start of its last partial chunk on (``tail``, then ``values``) as whole
        chunks written straight to the file (``write_direct_chunk``: no copy through HDF5's chunk cache; the blob
        is unfiltered, so a stored chunk is its bytes), assembled in one buffer reused from write to write. The
        last chunk goes out zero-padded and its bytes stay in ``tail``: the next write stores it again, filled
        further."""
        chunk = int(self.blob.chunks[0])
        keep = len(self.tail)
        used = keep + nbytes
        room = used - used % chunk + chunk
        if len(self._buf) < room:
            self._buf = bytearray(max(room, 2 * len(self._buf)))
        buf = memoryview(self._buf)
        buf[:keep] = self.tail
        pos = keep
        for v in values:
            size = len(v)
            buf[pos : pos + size] = v
            if digest is not None:
                digest.update(size.to_bytes(8, "little"))
                digest.update(buf[pos : pos + size])
            pos += size
        base = self.end - keep  # a chunk boundary
        full = used - used % chunk
        for k in range(0, full, chunk):
            self.blob.id.write_direct_chunk((base + k,), buf[k : k + chunk])
        self.tail = bytes(buf[full:used])
        if used > full:
            buf[used : full + chunk] = bytes(full + chunk - used)
            self.blob.id.write_direct_chunk((base + full,), buf[full : full + chunk])


# --------------------------------------------------------------------------------------------------- reading
def extent_problem(extents: np.ndarray, blob_len: int) -> str | None:
    """What is wrong with an extents table against its blob's length (``None`` when it is sound)."""
    if extents.ndim != 2 or extents.shape[1:] != (2,):
        return f"extents have shape {list(extents.shape)}, expected [frames, 2]"
    if extents.dtype != np.int64:
        return f"extents have dtype {extents.dtype}, expected int64"
    if not extents.shape[0]:
        return None if blob_len == 0 else f"no frames but the blob holds {blob_len} bytes"
    starts, stops = extents[:, 0], extents[:, 1]
    if starts[0] != 0:
        return f"row 0 starts at byte {int(starts[0])}, not 0"
    bad = np.flatnonzero(stops < starts)
    if bad.size:
        i = int(bad[0])
        return f"row {i} ends before it starts ([{int(starts[i])}, {int(stops[i])}))"
    gap = np.flatnonzero(starts[1:] != stops[:-1])
    if gap.size:
        i = int(gap[0]) + 1
        return f"row {i} starts at byte {int(starts[i])} but row {i - 1} ends at {int(stops[i - 1])}"
    if int(stops[-1]) != blob_len:
        return f"the last row ends at byte {int(stops[-1])} but the blob holds {blob_len}"
    return None


def _rows(index: Any, n: int, name: str, path: Path) -> np.ndarray:
    rows = np.asarray(index, dtype=np.int64).reshape(-1)
    if rows.size and (rows.min() < -n or rows.max() >= n):
        raise ShardError(f"{name}: index out of range for {n} frames", path=path)
    return np.where(rows < 0, rows + n, rows)


class PackedReader:
    """Reads one packed column of an open file; the extents table is loaded (and checked) on first use."""

    def __init__(self, ds: Any, path: Path) -> None:
        self.ds = ds
        self.path = path
        self.name = ds.name.lstrip("/")
        where = blob_path(ds)
        try:
            blob = ds.file[where] if where else None
        except KeyError:
            blob = None
        if blob is None:
            raise ShardError(f"{self.name}: its blob {where!r} is missing: {RERUN}", path=path)
        self.blob: Any = blob
        self._extents: np.ndarray | None = None

    @property
    def frames(self) -> int:
        return int(self.ds.shape[0])

    @property
    def extents(self) -> np.ndarray:
        if self._extents is None:
            ext = self.ds[...]
            problem = extent_problem(ext, int(self.blob.shape[0]) if self.blob.ndim == 1 else -1)
            if problem is not None:
                raise ShardError(f"{self.name}: damaged extents table ({problem}): {RERUN}", path=self.path)
            self._extents = ext
        return self._extents

    def _span(self, lo: int, hi: int) -> np.ndarray:
        """Blob bytes ``[lo, hi)`` as a uint8 array (one read)."""
        if hi <= lo:
            return np.empty(0, np.uint8)
        return np.asarray(self.blob[lo:hi])

    def read(self, index: Any) -> bytes | list[bytes]:
        """``bytes`` for an int, ``list[bytes]`` for a slice or a list / 1-D int array (any order, repeats)."""
        n = self.frames
        if isinstance(index, int | np.integer):
            i = int(_rows([index], n, self.name, self.path)[0])
            start, stop = (int(v) for v in self.extents[i])
            return self._span(start, stop).tobytes()
        if isinstance(index, slice):
            a, b, step = index.indices(n)
            if step == 1:
                return self.run(a, max(a, b))
            index = np.arange(a, b, step)
        elif isinstance(index, np.ndarray) and index.dtype == bool:  # a frame mask, as h5py takes it
            if index.shape != (n,):
                raise ShardError(f"{self.name}: a mask of shape {index.shape} for {n} frames", path=self.path)
            index = np.flatnonzero(index)
        return self.take(_rows(index, n, self.name, self.path))

    def run(self, a: int, b: int) -> list[bytes]:
        """Frames ``a .. b-1`` (a contiguous run): one blob read."""
        if b <= a:
            return []
        ext = self.extents[a:b]
        lo = int(ext[0, 0])
        buf = self._span(lo, int(ext[-1, 1]))
        return [buf[s - lo : e - lo].tobytes() for s, e in ext.tolist()]

    def take(self, rows: np.ndarray) -> list[bytes]:
        """Frames ``rows`` (in range, any order, repeats): one blob read per run of consecutive rows."""
        if not rows.size:
            return []
        uniq, back = np.unique(rows, return_inverse=True)
        breaks = np.flatnonzero(np.diff(uniq) != 1) + 1
        got: list[bytes] = []
        for run in np.split(uniq, breaks):
            got += self.run(int(run[0]), int(run[-1]) + 1)
        return [got[i] for i in back.reshape(-1)]


def blocks(extents: np.ndarray, block_bytes: int) -> list[tuple[int, int]]:
    """Row ranges ``[a, b)`` covering every row, each holding at most ``block_bytes`` (or one larger row)."""
    out: list[tuple[int, int]] = []
    n, a = int(extents.shape[0]), 0
    stops = extents[:, 1] if n else np.empty(0, np.int64)
    while a < n:
        b = int(np.searchsorted(stops, int(extents[a, 0]) + block_bytes, side="right"))
        b = min(n, max(b, a + 1))
        out.append((a, b))
        a = b
    return out


def packed_problems(path: Path, h5: Any) -> dict[str, str]:
    """``{dataset: problem line}`` of every packed column of ``h5`` whose blob or extents are unsound (the frames
    could not be cut from the blob); sound columns are left out."""
    import h5py

    out: dict[str, str] = {}

    def visit(name: str, obj: Any) -> None:
        if not (isinstance(obj, h5py.Dataset) and is_packed(obj)):
            return
        where = blob_path(obj)
        blob = h5.get(where) if where else None
        if not isinstance(blob, h5py.Dataset):
            out[name] = f"{path}: {name}: its blob {where!r} is missing: {RERUN}"
            return
        if blob.ndim != 1 or blob.dtype != np.uint8:
            out[name] = f"{path}: {where}: blob of {name} is {blob.dtype} {list(blob.shape)}, not 1-D uint8: {RERUN}"
            return
        try:
            ext = obj[...]
        except OSError as err:
            out[name] = f"{path}: {name}: unreadable extents ({str(err).splitlines()[0]}): {RERUN}"
            return
        problem = extent_problem(ext, int(blob.shape[0]))
        if problem is not None:
            out[name] = (f"{path}: {name}: damaged extents table: {problem} (its frames cannot be cut from {where}); "
                         f"{RERUN}")

    h5.visititems(visit)
    return out


def packed_digest(ds: Any, algorithm: str, block_bytes: int) -> str:
    """The logical digest of a packed column recomputed from what reads back (raises ShardError if unsound)."""
    reader = PackedReader(ds, Path(ds.file.filename))
    h = dg.new_hash(algorithm)
    for a, b in blocks(reader.extents, block_bytes):
        dg.update_digest(h, dg.BYTES, reader.run(a, b))
    return str(h.hexdigest())
