"""Writers of versioned HDF5 shards: numbered per-frame shard sets and single files. Every write is atomic.

:class:`ShardSetWriter` takes frames one by one (:meth:`~ShardSetWriter.append`) or in batches
(:meth:`~ShardSetWriter.append_batch`) and splits them into numbered files (``shard-00000.h5``, …) bounded by
``max_shard_bytes`` of uncompressed payload and optionally ``max_shard_frames``. Every shard of the set is
written under a temporary name (``.<name>.<random>.tmp``) and all of them are renamed into place by
:meth:`~ShardSetWriter.close`, after their ``complete`` marker is set; a process killed at any moment leaves only
temporaries, which no reader accepts and the next writer of the same set removes.

:func:`write_file` writes one whole file (``series.h5``, ``poses.h5``, truth) from arrays in memory.

Value kinds (see :mod:`costmap_data.shards.digest`): numpy arrays / numbers / bools -> fixed-size datasets whose
dtype and trailing shape come from the first frame; ``bytes`` -> a packed column (extents ``NAME`` plus the blob
``blobs/NAME``, :mod:`costmap_data.shards.packed`); ``str`` -> variable-length UTF-8.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from costmap_data.config import StageConfig
from costmap_data.errors import ShardError
from costmap_data.io import atomic_path, file_mode
from costmap_data.shards import digest as dg
from costmap_data.shards.columns import (
    Column,
    column_from_batch,
    create_dataset,
    kind_of_value,
    normalise,
    payload_bytes,
    row_bytes_of,
    update_digest,
    write_rows,
)
from costmap_data.shards.layout import DEFAULT_POLICY, TMP_SUFFIX, StoragePolicy, pattern_regex
from costmap_data.shards.meta import DATASET_ATTRS, RESERVED_ATTRS, InputRecord, attr_value, base_attrs

__all__ = ["DATASET_ATTRS", "RESERVED_ATTRS", "InputRecord", "ShardSetWriter", "remove_temporaries", "write_file"]


def _new_temp(final: Path) -> Path:
    """A temporary beside ``final`` named like :func:`costmap_data.io.atomic_path`'s (``.<name>.*.tmp``)."""
    fd, name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=TMP_SUFFIX, dir=final.parent)
    os.fchmod(fd, file_mode())  # mkstemp makes 0600: outputs get the umask's permissions like any new file
    os.close(fd)
    return Path(name)


def _fsync(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


def _finish_datasets(
    group: Any, cols: Mapping[str, Column], digests: Mapping[str, Any], nbytes: Mapping[str, int]
) -> None:
    for name in cols:
        group[name].attrs[digests[name].name] = digests[name].hexdigest()
        group[name].attrs["nbytes"] = int(nbytes[name])


@dataclass
class _Open:
    """The shard being written: its temporary, open h5py file, frame count and digests."""

    tmp: Path
    final: Path
    index: int
    frame_offset: int
    h5: Any = None
    frames: int = 0
    written: int = 0
    payload: int = 0
    digests: dict[str, Any] | None = None
    hashing: list[Future[None]] | None = None
    nbytes: dict[str, int] | None = None
    datasets: dict[str, Any] | None = None  # open handles (PackedWriter for bytes): a lookup costs ~0.5 ms
    complete: bool = False  # set attrs and the complete marker written (the last shard, before its close)


CONCAT_BYTES = 1 << 20
"""A fixed column's buffered pieces holding at most this many bytes are written as one concatenated block (an
HDF5 write costs ~50 us: extract's per-frame stamps and sizes); larger ones piece by piece at their rows (no copy
of e.g. label's images)."""


class ShardSetWriter:
    """Write per-frame datasets (first axis = frame) into numbered shards ``folder/pattern``.

    ``pattern`` is a template with an ``{index}`` field (:data:`~costmap_data.shards.layout.SHARD`,
    :data:`~costmap_data.shards.layout.FRAMES`). ``inputs`` are :class:`InputRecord` or paths (hashed here).
    A shard closes when adding a frame would pass ``max_shard_bytes`` of uncompressed payload or
    ``max_shard_frames`` frames (a single frame larger than the bound gets a shard of its own). Use as a context
    manager: on an exception every temporary is removed and nothing that reads as a shard is left.
    ``close()`` also removes shards of an earlier write of the same set whose index is past the new count.
    ``dataset_attrs`` (``{dataset: {key: value}}``) are set on the datasets of every shard.
    """

    def __init__(
        self,
        folder: Path,
        pattern: str,
        schema: str,
        *,
        config: StageConfig | Mapping[str, Any],
        inputs: Sequence[InputRecord | Path | str],
        max_shard_bytes: int = 256 << 20,
        max_shard_frames: int | None = None,
        attrs: Mapping[str, Any] | None = None,
        created_ns: int | None = None,
        dataset_attrs: Mapping[str, Mapping[str, Any]] | None = None,
        policy: StoragePolicy = DEFAULT_POLICY,
        buffer_bytes: int = 8 << 20,
    ) -> None:
        if "{index" not in pattern:
            raise ShardError(f"shard name pattern {pattern!r} has no {{index}} field")
        if max_shard_bytes <= 0 or (max_shard_frames is not None and max_shard_frames <= 0):
            raise ShardError("max_shard_bytes and max_shard_frames must be positive")
        self.folder = Path(folder)
        self.pattern = pattern
        self.schema = schema
        self.max_shard_bytes = int(max_shard_bytes)
        self.max_shard_frames = int(max_shard_frames) if max_shard_frames else None
        self.policy = policy
        self.buffer_bytes = int(buffer_bytes)
        self.digest_algorithm = dg.default_algorithm()
        self._attrs = base_attrs(schema, config, inputs, attrs, created_ns)
        # derived from what the set is made of (not random), so the same inputs and config give the same bytes
        self._attrs["set_id"] = hashlib.sha256(
            json.dumps(self._attrs, sort_keys=True, default=str).encode()).hexdigest()[:32]
        self._dataset_attrs = {k: dict(v) for k, v in (dataset_attrs or {}).items()}
        self._cols: dict[str, Column] | None = None
        self._pending: list[tuple[dict[str, Any], int]] = []
        self._pending_bytes = 0
        self._cur: _Open | None = None
        self._done: list[_Open] = []
        self._frames = 0
        self._closed = False
        self._pool: ThreadPoolExecutor | None = None
        self.folder.mkdir(parents=True, exist_ok=True)
        remove_temporaries(self.folder, pattern)

    # ------------------------------------------------------------------ public
    @property
    def frames(self) -> int:
        """Frames appended so far."""
        return self._frames

    def append(self, frame: Mapping[str, Any]) -> None:
        """Append one frame: ``{name: array | number | bool | bytes | str}``; the same names every time."""
        batch: dict[str, Any] = {}
        for name, value in frame.items():
            kind, arr = kind_of_value(name, value)
            batch[name] = [value] if kind != dg.FIXED else np.asarray(arr)[None]
        self.append_batch(batch)

    def append_batch(self, batch: Mapping[str, Any]) -> None:
        """Append frames given as arrays with a leading frame axis and/or lists of bytes/str of equal length."""
        self._check_open()
        if not batch:
            raise ShardError("a frame needs at least one dataset")
        if self._cols is None:
            cols, norm, counts = {}, {}, set()
            for name, values in batch.items():
                col, vals, n = column_from_batch(name, values)
                cols[name], norm[name] = col, vals
                counts.add(n)
            if len(counts) != 1:
                raise ShardError(f"batch datasets have different frame counts {sorted(counts)}")
            if counts == {0}:
                return
            self._cols = cols  # the first non-empty batch fixes every dataset's dtype and frame shape
        else:
            if set(batch) != set(self._cols):
                missing, extra = sorted(set(self._cols) - set(batch)), sorted(set(batch) - set(self._cols))
                raise ShardError(f"frame datasets differ from the first frame's: missing {missing}, unexpected {extra}")
            norm, counts = {}, set()
            for name, values in batch.items():
                norm[name], n = normalise(self._cols[name], values)
                counts.add(n)
        if len(counts) != 1:
            raise ShardError(f"batch datasets have different frame counts {sorted(counts)}")
        n = counts.pop()
        if n:
            self._add(norm, n)

    def close(self) -> list[Path]:
        """Finish the last shard, mark every shard complete and rename them into place; returns their paths."""
        self._check_open()
        self._closed = True
        try:
            self._flush()
            if self._cur is not None and self._cur.frames:
                self._finish_current(last=True)  # marked complete before it is closed: no reopening
            self._stop_hasher()
            count = len(self._done)
            for shard in self._done:
                import h5py

                if not shard.complete:
                    with h5py.File(shard.tmp, "r+") as h5:
                        h5.attrs["shard_count"] = count
                        h5.attrs["set_frames"] = self._frames
                        h5.attrs["complete"] = True
                _fsync(shard.tmp)
        except OSError as err:
            self._abort()
            raise _write_error(self.folder / self.pattern, err) from err
        except BaseException:
            self._abort()
            raise
        paths = []
        for shard in self._done:
            os.replace(shard.tmp, shard.final)
            paths.append(shard.final)
        rx = pattern_regex(self.pattern)
        for old in self.folder.iterdir():
            m = rx.match(old.name)
            if m and int(m.group("index")) >= len(paths):
                old.unlink()
        return paths

    def abort(self) -> None:
        """Drop everything written so far (temporaries removed, nothing renamed)."""
        if not self._closed:
            self._closed = True
            self._abort()

    def __enter__(self) -> ShardSetWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is not None:
            self.abort()
        elif not self._closed:
            self.close()

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise ShardError("shard writer is already closed")

    def _hasher(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="shard-digest")
        return self._pool

    def _stop_hasher(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _abort(self) -> None:
        self._stop_hasher()
        shards = self._done + ([self._cur] if self._cur is not None else [])
        for shard in shards:
            if shard.h5 is not None:
                try:
                    shard.h5.close()
                except (OSError, RuntimeError, ValueError):  # the file is being thrown away anyway
                    pass
                shard.h5 = shard.datasets = None
            shard.tmp.unlink(missing_ok=True)
        self._done, self._cur, self._pending = [], None, []

    def _add(self, batch: dict[str, Any], n: int) -> None:
        assert self._cols is not None
        rb = row_bytes_of(self._cols, batch, n)
        start = 0
        while start < n:
            cur = self._cur
            if (
                cur is not None
                and cur.frames
                and (
                    (self.max_shard_frames and cur.frames + 1 > self.max_shard_frames)
                    or cur.payload + int(rb[start]) > self.max_shard_bytes
                )
            ):
                self._flush()
                self._finish_current()
                cur = None
            if cur is None:
                cur = self._start_shard()
            room = np.cumsum(rb[start:]) <= self.max_shard_bytes - cur.payload
            fit = int(np.count_nonzero(room))
            if self.max_shard_frames:
                fit = min(fit, self.max_shard_frames - cur.frames)
            fit = max(1, min(fit, n - start))
            piece = {k: v[start : start + fit] for k, v in batch.items()}
            size = int(rb[start : start + fit].sum())
            self._pending.append((piece, fit))
            self._pending_bytes += size
            cur.frames += fit
            cur.payload += size
            self._frames += fit
            start += fit
            if self._pending_bytes >= self.buffer_bytes:
                self._flush()

    def _start_shard(self) -> _Open:
        index = len(self._done)
        final = self.folder / self.pattern.format(index=index)
        self._cur = _Open(tmp=_new_temp(final), final=final, index=index, frame_offset=self._frames)
        return self._cur

    def _flush(self) -> None:
        try:
            self._flush_pending()
        except OSError as err:
            raise _write_error(self._cur.final if self._cur else self.folder, err) from err

    def _flush_pending(self) -> None:
        cur, cols = self._cur, self._cols
        if not self._pending or cur is None or cols is None:
            return
        import h5py

        if cur.h5 is None:
            cur.h5 = h5py.File(cur.tmp, "w", libver=("v110", "latest"))
            for key, value in self._attrs.items():
                cur.h5.attrs[key] = value
            cur.h5.attrs["shard_index"] = cur.index
            cur.h5.attrs["frame_offset"] = cur.frame_offset
            cur.datasets = {name: create_dataset(cur.h5, col, self.policy, 0) for name, col in cols.items()}
            cur.digests = {name: dg.new_hash(self.digest_algorithm) for name in cols}
            cur.nbytes = dict.fromkeys(cols, 0)
        assert cur.digests is not None and cur.nbytes is not None and cur.datasets is not None
        n = sum(k for _, k in self._pending)
        a, b = cur.written, cur.written + n
        for name, col in cols.items():
            parts = [piece[name] for piece, _ in self._pending]
            ds = cur.datasets[name]
            if col.kind == dg.FIXED and sum(p.nbytes for p in parts) <= CONCAT_BYTES:
                parts = [np.concatenate(parts)]  # small columns (stamps, sizes): one HDF5 write costs less
            if col.kind == dg.FIXED:  # piece by piece at its rows: no concatenated copy (same bytes, same digest)
                if ds.shape[0] < b:
                    ds.resize(b, axis=0)
            else:
                parts = [[v for p in parts for v in p]]
            at = a
            for values in parts:
                if col.kind == dg.BYTES and self.digest_algorithm == dg.BLAKE3:  # hashed as the blob is assembled
                    ds.write(at, values, cur.digests[name])
                elif self.digest_algorithm == dg.BLAKE3:  # ~5 GB/s: inline costs less than a thread hand-off
                    write_rows(ds, at, col, values)
                    update_digest(cur.digests[name], col.kind, values)
                else:  # sha256 releases the GIL: a helper thread overlaps the HDF5 write (one thread: in order)
                    write_rows(ds, at, col, values)
                    cur.hashing = (cur.hashing or []) + [
                        self._hasher().submit(update_digest, cur.digests[name], col.kind, values)
                    ]
                at += len(values)
                cur.nbytes[name] += payload_bytes(col.kind, values)
        cur.written = b
        self._pending, self._pending_bytes = [], 0

    def _finish_current(self, last: bool = False) -> None:
        """Close the current shard; the ``last`` of the set also gets the set's final count and ``complete``."""
        cur = self._cur
        if cur is None or cur.h5 is None or self._cols is None:
            return
        assert cur.digests is not None and cur.nbytes is not None
        for job in cur.hashing or []:
            job.result()
        cur.hashing = None
        try:
            _finish_datasets(cur.h5, self._cols, cur.digests, cur.nbytes)
            _set_dataset_attrs(cur.h5, self._dataset_attrs)
            cur.h5.attrs["frames"] = cur.written
            if last:
                cur.h5.attrs["shard_count"] = len(self._done) + 1
                cur.h5.attrs["set_frames"] = self._frames
                cur.h5.attrs["complete"] = True  # still a temporary: renamed only when every shard is complete
                cur.complete = True
            cur.h5.close()
        except OSError as err:
            raise _write_error(cur.final, err) from err
        cur.h5 = cur.datasets = None
        self._done.append(cur)
        self._cur = None


def _write_error(path: Path, err: OSError) -> ShardError:
    return ShardError(f"cannot write shard ({err})", path=path, hint="check free disk space and permissions")


def remove_temporaries(folder: Path, pattern: str) -> list[Path]:
    """Remove leftover temporaries (``.<name>.*.tmp``) of shards named by ``pattern`` in ``folder``."""
    rx = pattern_regex(pattern)
    removed = []
    for p in Path(folder).glob(".*" + TMP_SUFFIX):
        stem = p.name[1:].rsplit(".", 2)[0]
        if rx.match(stem):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


# --------------------------------------------------------------------------------------------------- one file
def _write_group(group: Any, data: Mapping[str, Any], policy: StoragePolicy, frames: int | None, where: str) -> int:
    """Write whole datasets into ``group``; returns their common first-axis length (checked)."""
    cols: dict[str, Column] = {}
    norm: dict[str, Any] = {}
    lengths: dict[str, int] = {}
    for name, values in data.items():
        if isinstance(values, list | tuple) and not values:
            raise ShardError(f"{where}dataset {name!r} is an empty list: pass a typed empty array instead")
        col, vals, n = column_from_batch(name, values)
        cols[name], norm[name], lengths[name] = col, vals, n
    found = set(lengths.values())
    if frames is not None and found - {frames}:
        raise ShardError(f"{where}datasets must have {frames} rows (frames): got {lengths}")
    if len(found) > 1:
        raise ShardError(f"{where}datasets have different first-axis lengths: {lengths}")
    for name, col in cols.items():
        ds = create_dataset(group, col, policy, lengths[name])
        write_rows(ds, 0, col, norm[name])
        algorithm = dg.default_algorithm()
        ds.attrs[algorithm] = dg.digest_of(col.kind, norm[name], algorithm)
        ds.attrs["nbytes"] = dg.payload_bytes(col.kind, norm[name])
    return found.pop() if found else (frames or 0)


def write_file(
    path: Path,
    schema: str,
    *,
    config: StageConfig | Mapping[str, Any],
    inputs: Sequence[InputRecord | Path | str],
    datasets: Mapping[str, Any] | None = None,
    groups: Mapping[str, Mapping[str, Any]] | None = None,
    attrs: Mapping[str, Any] | None = None,
    group_attrs: Mapping[str, Mapping[str, Any]] | None = None,
    frames: int | None = None,
    dataset_attrs: Mapping[str, Mapping[str, Any]] | None = None,
    policy: StoragePolicy = DEFAULT_POLICY,
    created_ns: int | None = None,
) -> Path:
    """Write a single-file shard atomically and return ``path``.

    ``datasets`` are root datasets sharing a first axis of length ``frames`` (inferred when ``None``);
    ``groups`` map group name -> datasets (each group's datasets share a first axis; the group gets attr
    ``frames``); ``group_attrs`` add attributes to groups (e.g. ``topic``, ``frame_id``); ``dataset_attrs``
    add attributes to datasets, keyed ``"name"`` or ``"group/name"`` (e.g. ``{"reason": {"reason_codes": …}}``).
    """
    path = Path(path)
    root_attrs = base_attrs(schema, config, inputs, attrs, created_ns)
    for gname in group_attrs or {}:
        if gname not in (groups or {}):
            raise ShardError(f"group_attrs names group {gname!r} that is not in groups")
    try:
        with atomic_path(path) as tmp:
            _write_single(tmp, root_attrs, datasets, groups, group_attrs, dataset_attrs, frames, policy)
    except OSError as err:
        raise _write_error(path, err) from err
    return path


def _write_single(
    tmp: Path,
    root_attrs: Mapping[str, Any],
    datasets: Mapping[str, Any] | None,
    groups: Mapping[str, Mapping[str, Any]] | None,
    group_attrs: Mapping[str, Mapping[str, Any]] | None,
    dataset_attrs: Mapping[str, Mapping[str, Any]] | None,
    frames: int | None,
    policy: StoragePolicy,
) -> None:
    import h5py

    with h5py.File(tmp, "w", libver=("v110", "latest")) as h5:
        for key, value in root_attrs.items():
            h5.attrs[key] = value
        h5.attrs["frames"] = _write_group(h5, datasets or {}, policy, frames, "")
        for gname, gdata in (groups or {}).items():
            g = h5.create_group(gname)
            g.attrs["frames"] = _write_group(g, gdata, policy, None, f"group {gname!r}: ")
            for key, value in (group_attrs or {}).get(gname, {}).items():
                if key == "frames":
                    raise ShardError(f"group {gname!r}: attribute 'frames' is reserved")
                g.attrs[key] = attr_value(key, value)
        _set_dataset_attrs(h5, dataset_attrs)
        h5.attrs["complete"] = True
    _fsync(tmp)


def _set_dataset_attrs(h5: Any, dataset_attrs: Mapping[str, Mapping[str, Any]] | None) -> None:
    for name, values in (dataset_attrs or {}).items():
        if name not in h5:
            raise ShardError(f"dataset_attrs names dataset {name!r} that is not written")
        for key, value in values.items():
            if key in DATASET_ATTRS:
                raise ShardError(f"dataset attribute {key!r} of {name!r} is reserved for the shard contract")
            h5[name].attrs[key] = attr_value(key, value)
