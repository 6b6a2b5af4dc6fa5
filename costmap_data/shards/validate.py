"""Validate shards: JSON Schema of their kind, recorded content checksums, frame counts, shard-set integrity.

Every problem is one line ``<file>: <where>: <what> …`` so a user sees the file and the place at once.
:func:`validate_shard` checks one file, :func:`validate_set` the numbered shards of one set, :func:`validate_path`
a file or a whole folder tree (what ``costmap-data shards validate`` runs).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import ShardError
from costmap_data.shards import digest as dg
from costmap_data.shards.describe import describe_h5
from costmap_data.shards.layout import (
    FRAMES,
    LABELED,
    RAW_FRAMES,
    SCHEMA_FILES,
    SHARD,
    TMP_SUFFIX,
    pattern_glob,
    pattern_regex,
)
from costmap_data.shards.packed import is_packed, kind_of, packed_digest, packed_problems, referenced_blobs
from costmap_data.shards.reader import RERUN, open_shard, py_value

BLOCK_BYTES = 32 << 20
"""Rows are read back in blocks of about this many bytes when checksums are recomputed."""
SET_PATTERNS = (FRAMES, SHARD)
"""Numbered shard-set templates whose sets :func:`validate_path` checks for completeness."""
_MAX_MESSAGE = 300


@cache
def load_schema(name: str) -> dict[str, Any]:
    """The JSON Schema document of shard kind ``name`` (read from the installed ``costmap_data/schemas``)."""
    try:
        text = resources.files("costmap_data").joinpath("schemas", SCHEMA_FILES[name]).read_text(encoding="utf-8")
    except (KeyError, FileNotFoundError) as err:
        raise ShardError(f"no JSON Schema for {name!r}", hint="reinstall costmap-data") from err
    return json.loads(text)


def _short(text: str) -> str:
    return text if len(text) <= _MAX_MESSAGE else text[: _MAX_MESSAGE - 1] + "…"


def schema_problems(path: Path, schema: str, doc: dict[str, Any]) -> list[str]:
    """JSON Schema errors of a description (see :mod:`costmap_data.shards.describe`)."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(load_schema(schema))
    out = []
    for err in sorted(validator.iter_errors(doc), key=lambda e: [str(p) for p in e.absolute_path]):
        where = "/".join(str(p) for p in err.absolute_path) or "<root>"
        out.append(f"{path}: {where}: {_short(err.message)} (JSON Schema {SCHEMA_FILES[schema]})")
    return out


def frame_problems(path: Path, doc: dict[str, Any]) -> list[str]:
    """Datasets whose first axis differs from the ``frames`` of their group or root."""
    out = []
    scopes = [("", doc["attrs"], doc["datasets"])] + [
        (f"{g}/", grp["attrs"], grp["datasets"]) for g, grp in doc["groups"].items()
    ]
    for prefix, attrs, datasets in scopes:
        frames = attrs.get("frames")
        if not isinstance(frames, int):
            if datasets or prefix:
                out.append(f"{path}: {prefix or '<root>'}: no integer 'frames' attribute")
            continue
        for name, d in datasets.items():
            if d["shape"] and d["shape"][0] != frames:
                out.append(
                    f"{path}: {prefix}{name}: {d['shape'][0]} rows but the {prefix or 'root '}frames is {frames}"
                )
    a = doc["attrs"]
    if "shard_index" in a and isinstance(a.get("shard_count"), int) and a["shard_index"] >= a["shard_count"]:
        out.append(f"{path}: <root>: shard_index {a['shard_index']} >= shard_count {a['shard_count']}")
    if all(isinstance(a.get(k), int) for k in ("frame_offset", "frames", "set_frames")):
        if a["frame_offset"] + a["frames"] > a["set_frames"]:
            out.append(f"{path}: <root>: frames {a['frame_offset']}..{a['frame_offset'] + a['frames']} pass set_frames")
    return out


def kind_problems(path: Path, schema: str, doc: dict[str, Any], h5: Any) -> list[str]:
    """Checks beyond JSON Schema: target grids against ``output_size``/``td_size`` ([width, height]), the raw
    frames a labelled shard's images are read from, raw frames sorted by ``stamp_ns``."""
    out = []
    attrs = doc["attrs"]
    if schema == LABELED:
        # image-plane targets have the network's output_size; top-down ones td_size when recorded, else the same
        for prefix, key in (
            ("imageplane", "output_size"),
            ("topdown", "td_size" if "td_size" in attrs else "output_size"),
        ):
            size = attrs.get(key)
            if not (isinstance(size, list) and len(size) == 2):
                continue
            want = [int(size[1]), int(size[0])]
            for name, d in doc["datasets"].items():
                if not (name.startswith(prefix) and len(d["shape"]) == 3):
                    continue
                if name == prefix and d["shape"][1:] != want:
                    out.append(f"{path}: {name}: grid {d['shape'][1:]} (rows, cols) differs from {key} {size}")
                elif name != prefix and (d["shape"][1:] != [want[0], -(-want[1] // 8)]
                                         or d["attrs"].get("width") != want[1]):
                    out.append(f"{path}: {name}: bit-packed mask {d['shape'][1:]} (rows, bytes) with width "
                               f"{d['attrs'].get('width')} does not fit {key} {size} (rows, ceil(cols / 8) bytes)")
    if schema == LABELED and "image" not in doc["datasets"] and "raw_frames" in attrs:
        out += _raw_reference_problems(path, attrs, h5)
    if schema == RAW_FRAMES and "stamp_ns" in doc["datasets"]:
        try:
            stamps = h5["stamp_ns"][...]
        except OSError as err:
            return out + [f"{path}: stamp_ns: unreadable ({err}): {RERUN}"]
        if stamps.size > 1 and np.any(np.diff(stamps.astype(np.int64)) < 0):
            out.append(f"{path}: stamp_ns: not sorted (raw frames must be sorted by stamp_ns)")
    return out


def _raw_reference_problems(path: Path, attrs: dict[str, Any], h5: Any) -> list[str]:
    """A labelled shard that references its images (schema 2, ``images: reference``): the raw shard set it names
    exists beside it, is the one it was labelled from (``raw_set_id``) and holds every ``frame_index``."""
    from costmap_data.shards.reader import list_shards

    raw_dir = (path.parent / str(attrs["raw_frames"])).resolve()
    fix = "keep DATA/raw beside DATA/labeled, or re-run costmap-data label (after a new extract)"
    raw = list_shards(raw_dir, FRAMES)
    if not raw:
        return [f"{path}: raw_frames: no raw frames in {raw_dir} (its images are read there); {fix}"]
    set_ids, frames = set(), 0
    for p in raw:
        with open_shard(p, RAW_FRAMES) as shard:
            set_ids.add(str(shard.attrs.get("set_id", "")))
            frames += shard.frames
    want = str(attrs.get("raw_set_id", ""))
    if set_ids != {want}:
        return [f"{path}: raw_set_id: {raw_dir} holds raw set {', '.join(sorted(set_ids))}, not {want}; {fix}"]
    index = h5["frame_index"][...] if "frame_index" in h5 else np.zeros(0, np.int64)
    if index.size and (int(index.min()) < 0 or int(index.max()) >= frames):
        return [f"{path}: frame_index: {int(index.min())}..{int(index.max())} outside the {frames} raw frames of "
                f"{raw_dir}; {fix}"]
    return []


def _walk(group: Any, prefix: str = "") -> Iterable[tuple[str, Any]]:
    import h5py

    for name, obj in group.items():
        if isinstance(obj, h5py.Dataset):
            yield prefix + name, obj
        elif isinstance(obj, h5py.Group):
            yield from _walk(obj, f"{prefix}{name}/")


def dataset_digest(ds: Any, algorithm: str = dg.SHA256) -> str:
    """Recompute a dataset's content digest (``blake3`` or ``sha256``) from what reads back (block by block); a
    packed bytes column through its blob (raises :class:`ShardError` when its extents are damaged)."""
    if is_packed(ds):
        return packed_digest(ds, algorithm, BLOCK_BYTES)
    kind = kind_of(ds)
    n = ds.shape[0] if ds.shape else 0
    if kind == dg.FIXED:
        row = int(np.prod(ds.shape[1:], dtype=np.int64)) * ds.dtype.itemsize
        block = max(1, BLOCK_BYTES // max(1, row))
    else:
        block = 4096
    h = dg.new_hash(algorithm)
    for a in range(0, n, block):
        dg.update_digest(h, kind, ds[a : a + block])
    return h.hexdigest()


def checksum_problems(path: Path, h5: Any, skip: Iterable[str] = ()) -> list[str]:
    """Datasets whose recorded digest (``blake3`` or ``sha256``) is missing or differs from their content. The
    blobs of packed columns are checked through their column's digest; ``skip``: datasets not to recompute (those
    already reported unsound)."""
    out = []
    blobs, skipped = referenced_blobs(h5), set(skip)
    for name, ds in _walk(h5):
        if name in blobs or name in skipped:
            continue
        recorded = dg.stored_digest({k: py_value(ds.attrs.get(k)) for k in dg.ALGORITHMS})
        if recorded is None:
            out.append(f"{path}: {name}: no recorded blake3 or sha256: cannot check its content; {RERUN}")
            continue
        algorithm, stored = recorded
        try:
            found = dataset_digest(ds, algorithm)
        except OSError as err:
            out.append(f"{path}: {name}: unreadable content ({_short(str(err))}): {RERUN}")
            continue
        except ShardError as err:
            out.append(err.message)
            continue
        if found != stored:
            out.append(
                f"{path}: {name}: content {algorithm} {found[:12]}… differs from the recorded {stored[:12]}…: "
                f"the file is corrupted; {RERUN}"
            )
    return out


@contextmanager
def quiet_filters() -> Iterator[None]:
    """Silence what HDF5 compression filters print to the process's stdout (hdf5plugin's LZ4 prints
    "decompressed size not the same: …" on a damaged block) while a damaged file is read; the problem is reported
    as a message instead. Python's own output is flushed first, C's buffered output is dropped."""
    import ctypes
    import sys

    sys.stdout.flush()
    try:
        saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    except OSError:  # pragma: no cover - no stdout to protect
        yield
        return
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        try:
            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):  # pragma: no cover - no C library to flush
            pass
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def validate_shard(path: Path | str, *, checksums: bool = True) -> list[str]:
    """Problems of one shard (``[]`` when valid): opens, JSON Schema, frame counts, content checksums."""
    with quiet_filters():
        return _validate_shard(path, checksums)


def _validate_shard(path: Path | str, checksums: bool) -> list[str]:
    p = Path(path)
    try:
        shard = open_shard(p)
    except ShardError as err:
        return [err.message]
    with shard:
        try:
            doc = describe_h5(shard.file)
        except OSError as err:
            return [f"{p}: unreadable metadata ({_short(str(err))}): {RERUN}"]
        problems = schema_problems(p, shard.schema, doc)
        problems += frame_problems(p, doc)
        problems += kind_problems(p, shard.schema, doc, shard.file)
        unsound = packed_problems(p, shard.file)
        problems += list(unsound.values())
        if checksums:
            problems += checksum_problems(p, shard.file, skip=unsound)
    return problems


def validate_set(folder: Path | str, pattern: str) -> list[str]:
    """Problems of the numbered shard set ``folder/pattern`` as a whole: missing or extra shards, shards of
    different writes mixed, frame offsets that do not join up. Per-file problems are :func:`validate_shard`'s."""
    folder = Path(folder)
    rx = pattern_regex(pattern)
    metas: dict[int, dict[str, Any]] = {}
    for p in sorted(folder.iterdir()):
        m = rx.match(p.name)
        if not m or not p.is_file():
            continue
        try:
            with open_shard(p) as s:
                metas[int(m.group("index"))] = dict(s.attrs, frames=s.frames, path=p)
        except ShardError:
            continue  # reported per file
    if not metas:
        return []
    where = f"{folder / pattern_glob(pattern)}"
    ids = {m.get("set_id") for m in metas.values()}
    if len(ids) > 1:
        return [f"{where}: shards of {len(ids)} different writes are mixed (set_id differs); {RERUN}"]
    counts = {m.get("shard_count") for m in metas.values()}
    count = next(iter(counts))
    if len(counts) != 1 or not isinstance(count, int):
        return [f"{where}: shards disagree on shard_count {sorted(map(str, counts))}; {RERUN}"]
    out = []
    missing = sorted(set(range(count)) - set(metas))
    extra = sorted(set(metas) - set(range(count)))
    if missing:
        out.append(f"{where}: missing shard(s) {missing} of {count}; {RERUN}")
    if extra:
        out.append(f"{where}: unexpected shard index(es) {extra} beyond shard_count {count}")
    offset = 0
    for i in range(count):
        if i not in metas:
            break
        if metas[i].get("frame_offset") != offset:
            out.append(
                f"{metas[i]['path']}: frame_offset {metas[i].get('frame_offset')} but the shards before hold {offset}"
            )
        offset += metas[i]["frames"]
    else:
        totals = {m.get("set_frames") for m in metas.values()}
        if not missing and totals != {offset}:
            out.append(f"{where}: shards hold {offset} frames but set_frames says {sorted(map(str, totals))}")
    return out


def _in_temporary(path: Path, root: Path) -> bool:
    """Whether ``path`` is (inside) a temporary file or folder below ``root``."""
    return any(part.startswith(".") and part.endswith(TMP_SUFFIX) for part in path.relative_to(root).parts)


def validate_path(path: Path | str, *, checksums: bool = True,
                  progress: Callable[[int, int], None] | None = None) -> dict[str, list[str]]:
    """Validate a shard file, or every ``*.h5`` under a folder plus its shard sets. Returns
    ``{file or set: problems}`` with an entry for every file checked (empty list = valid). Leftover temporaries
    (``.<name>.*.tmp`` files or folders of an interrupted write) are problems too. ``progress(done, total)`` is
    called after each file (re-reading every dataset for its checksum takes a while on a large DATA)."""
    p = Path(path)
    if p.is_file():
        return {str(p): validate_shard(p, checksums=checksums)}
    if not p.is_dir():
        raise ShardError("no such file or folder", path=p, hint="pass a shard file or a folder of shards")
    results: dict[str, list[str]] = {}
    files = sorted(f for f in p.rglob("*.h5") if f.is_file() and not _in_temporary(f, p))
    for tmp in sorted(t for t in p.rglob(".*" + TMP_SUFFIX) if not _in_temporary(t.parent, p)):
        results[str(tmp)] = [
            f"{tmp}: leftover temporary of an interrupted write (not a shard); {RERUN} (its next run removes it)"
        ]
    for k, f in enumerate(files):
        results[str(f)] = validate_shard(f, checksums=checksums)
        if progress is not None:
            progress(k + 1, len(files))
    for folder in sorted({f.parent for f in files}):
        for pattern in SET_PATTERNS:
            problems = validate_set(folder, pattern)
            if problems:
                results[str(folder / pattern_glob(pattern))] = problems
    return results
