"""Shard file names, the known schemas and the storage policy (chunking, compression) of every shard.

File names are path templates (``SHARD.format(index=3) == "shard-00003.h5"``). A shard's root carries:

``schema``            str, e.g. ``"costmap-data/labeled"`` (a key of :data:`SCHEMAS`)
``schema_version``    str ``"MAJOR.MINOR"`` (e.g. ``"1.0"``; both parts integers). The reader also accepts a
                      2-integer array. A new *minor* adds optional content old readers may ignore; a new *major*
                      changes the meaning or layout and old readers refuse it.
``producer``          str ``"costmap-data <version>"``; ``producer_version`` the bare version string
``config``            str, the resolved stage config as canonical JSON
``inputs``            str, JSON list of ``{"path", "blake3", "size"}`` of the files it was made from (schema 1.2;
                      1.0 and 1.1 files: ``"sha256"`` instead of ``"blake3"``)
``frames``            int, the length of the first axis of every root dataset (0 when the root has none)
``created_ns``        int, ns since the epoch: SOURCE_DATE_EPOCH, else the newest input's mtime (reproducible), else now
``complete``          bool ``True``, written last, just before the atomic rename

Numbered shard sets (:class:`~costmap_data.shards.writer.ShardSetWriter`) add ``shard_index``, ``shard_count``,
``frame_offset`` (index of this shard's first frame within the set), ``set_frames`` and ``set_id`` (one id per
set, a digest of its attributes: shards of writes from other inputs or config are never mixed, and the same
write repeated gives the same bytes). Every dataset carries ``blake3`` (schema 1.1; 1.0
files: ``sha256``), the digest of its logical content (see :mod:`costmap_data.shards.digest`), and ``nbytes``
(its uncompressed payload).
Groups (``series.h5``, truth) carry ``frames`` too: the common first-axis length of their datasets.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import Enum
from typing import Any

FRAMES = "frames-{index:05d}.h5"
"""raw-frames shards of one run: ``DATA/raw/<run>/frames-00000.h5`` …"""
SERIES = "series.h5"
"""raw sensor series of one run (single file, one group per sensor)."""
POSES = "poses.h5"
"""synced poses of one run (single file, one row per camera frame)."""
SHARD = "shard-{index:05d}.h5"
"""labeled shards of one run: ``DATA/labeled/<run>/shard-00000.h5`` …"""
TRUTH = "{run}.h5"
"""synthetic ground truth of one run: ``OUT/truth/<run>.h5``."""

RAW_FRAMES = "costmap-data/raw-frames"
RAW_SERIES = "costmap-data/raw-series"
SYNCED = "costmap-data/synced"
LABELED = "costmap-data/labeled"
TRUTH_SCHEMA = "costmap-data/truth"

LABELED_TARGETS = ("topdown", "imageplane")
"""The two targets of a labelled frame, each with a score mask and a known mask (the names below are the only
spelling of those columns: the writer, the reader ``label/dataset.py`` and the schema use them). Schema 2: the
masks are stored bit-packed (``label/masks.py: pack_masks``; dataset attribute ``width``), and the loss mask is
not stored: it is the score mask dilated by the config's ``loss_band_px`` (the reader derives it)."""


def labeled_target_columns(target: str) -> tuple[str, str, str]:
    """(target, score mask, known mask) column names of a labelled ``target``."""
    return target, f"{target}_score_mask", f"{target}_known"


SCHEMAS: dict[str, tuple[int, int]] = {
    RAW_FRAMES: (2, 0),
    RAW_SERIES: (1, 2),
    SYNCED: (1, 2),
    LABELED: (2, 0),
    TRUTH_SCHEMA: (1, 2),
}
"""Schema name -> (major, minor) this version of the package writes and reads. Minor 1: dataset digests are
BLAKE3 (attribute ``blake3``) instead of sha256 (``sha256``, 1.0). Minor 2: the input records' digests are
BLAKE3 too (``{"path", "blake3", "size"}``; 1.0 and 1.1: ``"sha256"``). Readers and ``validate`` accept both.

Major 2 (raw-frames and labeled, the schemas whose shards hold a bytes column, ``image``): bytes columns are
stored packed, an int64 ``(frames, 2)`` table of ``[start, stop)`` extents plus one uint8 blob ``blobs/NAME``
(:mod:`costmap_data.shards.packed`) instead of HDF5 variable-length uint8; the digests and the 1.2 input records
are unchanged. Major-1 files of those schemas are refused (re-run the stage); the others, which hold no bytes
column, stay at 1.2."""

SCHEMA_FILES: dict[str, str] = {name: name.split("/", 1)[1] + ".schema.json" for name in SCHEMAS}
"""Schema name -> JSON Schema file name inside the ``costmap_data/schemas`` package folder."""

TMP_SUFFIX = ".tmp"
"""Temporaries are ``.<final name>.<random>.tmp`` (see :func:`costmap_data.io.atomic_path`)."""


def format_version(version: tuple[int, int]) -> str:
    """``(1, 0)`` -> ``"1.0"``."""
    return f"{int(version[0])}.{int(version[1])}"


_VERSION_RE = re.compile(r"^\s*(\d+)\.(\d+)\s*$")


def parse_version(value: Any) -> tuple[int, int] | None:
    """Parse a stored ``schema_version`` (``"1.0"``, ``b"1.0"`` or ``[1, 0]``); ``None`` when malformed."""
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, str):
        m = _VERSION_RE.match(value)
        return (int(m.group(1)), int(m.group(2))) if m else None
    try:
        parts = [int(v) for v in value]
    except (TypeError, ValueError):
        return None
    return (parts[0], parts[1]) if len(parts) == 2 else None


def pattern_glob(pattern: str) -> str:
    """The template as a user reads it: ``"shard-{index:05d}.h5"`` -> ``"shard-*.h5"`` (also a glob)."""
    return re.sub(r"\{index(?::0?\d+d)?\}", "*", pattern)


def pattern_regex(pattern: str) -> re.Pattern[str]:
    """Regex matching the final names of a template such as ``"shard-{index:05d}.h5"`` (group ``index``).

    Only ``{index}`` / ``{index:0Nd}`` fields are supported; a template without a field matches itself.
    """
    out = []
    pos = 0
    for m in re.finditer(r"\{index(?::0?(\d+)d)?\}", pattern):
        out.append(re.escape(pattern[pos : m.start()]))
        width = m.group(1)
        out.append(rf"(?P<index>\d{{{width},}})" if width else r"(?P<index>\d+)")
        pos = m.end()
    out.append(re.escape(pattern[pos:]))
    return re.compile("^" + "".join(out) + "$")


class Codec(str, Enum):
    """Compression of fixed-size datasets (the blobs of packed bytes are stored as they come)."""

    none = "none"
    lz4 = "lz4"
    zstd = "zstd"
    gzip = "gzip"


@dataclass(frozen=True)
class StoragePolicy:
    """How the writers chunk and compress datasets. The defaults are chosen in BENCHMARKS.md (## shards).

    Rows (one frame of a dataset) of at least ``frame_chunk_bytes`` get one chunk per frame: a random read
    decodes exactly one frame. Smaller rows (scalars, poses, 3x3 homographies) are packed
    ``chunk_bytes // row_bytes`` frames to a chunk, capped at ``max_chunk_frames``. ``vlen_chunk_frames``: frames
    per chunk of variable-length strings (a chunk holds only heap references; the text lives in the file's global
    heap). ``blob_chunk_bytes``: chunk of the blob of a packed bytes column (:mod:`costmap_data.shards.packed`),
    stored unfiltered: JPEG bytes do not compress further. 256 KiB: HDF5 reads a whole chunk for any part of it,
    so a random single-frame read of ~120 KB JPEG took 0.08-0.10 ms at 64-256 KiB, 0.2 ms at 1 MiB, 0.6 ms at 4
    MiB, while writing ran at the same ~1 GB/s from 128 KiB to 1 MiB (BENCHMARKS.md ``## extract``, round 5).

    Defaults (BENCHMARKS.md ``## shards``): LZ4 without shuffle, one frame per chunk for 160x128 targets. It wrote
    and random-read faster than uncompressed h5py on target data, at a ratio of ~8.6; Zstd reached ~15 but wrote
    3-4x slower and read 5x slower, and targets are a small part of a shard next to the JPEG bytes.
    """

    codec: Codec = Codec.lz4
    level: int = 3
    shuffle: bool = False
    chunk_bytes: int = 64 << 10
    frame_chunk_bytes: int = 4 << 10
    max_chunk_frames: int = 4096
    vlen_chunk_frames: int = 64
    blob_chunk_bytes: int = 256 << 10

    def filter_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for ``h5py.Group.create_dataset`` implementing the codec."""
        kwargs: dict[str, Any] = {}
        if self.codec is Codec.zstd:
            import hdf5plugin

            kwargs.update(hdf5plugin.Zstd(clevel=self.level))
        elif self.codec is Codec.lz4:
            import hdf5plugin

            kwargs.update(hdf5plugin.LZ4())
        elif self.codec is Codec.gzip:
            kwargs.update(compression="gzip", compression_opts=self.level)
        if self.shuffle and self.codec is not Codec.none:
            kwargs["shuffle"] = True
        return kwargs

    def chunk_frames(self, row_bytes: int) -> int:
        """Frames per chunk for rows of ``row_bytes`` uncompressed bytes."""
        if row_bytes >= self.frame_chunk_bytes:
            return 1
        return int(max(1, min(self.max_chunk_frames, self.chunk_bytes // max(1, row_bytes))))


DEFAULT_POLICY = StoragePolicy()

READ_CACHE_BYTES = 4 << 20
"""Chunk cache per open dataset for readers (``rdcc_nbytes``). With one frame per chunk a random read needs no
cache; 4 MB keeps the packed scalar chunks (32 KB each) of a whole shard resident, and bounds memory per worker
(the cache is per dataset). Multi-frame chunks of large rows would need >= 16 MB (see BENCHMARKS.md)."""
READ_CACHE_SLOTS = 10007
"""Hash slots of the chunk cache (a prime ~100× the chunks that fit)."""
