"""Shard contents for comparing two builds of the same data: every dataset and every attribute that does not
record when or where the files were written. A packed bytes column counts as its elements (each one's 8-byte
length, then its bytes: the digest's definition), not as its extents and blob, whose byte offsets depend on how
frames fall into shards."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

VOLATILE = {"created_ns"}
"""Root attributes that differ between two writes of the same content."""


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _datasets(h5: h5py.File) -> list[Any]:
    found: list[Any] = []
    h5.visititems(lambda _name, obj: found.append(obj) if isinstance(obj, h5py.Dataset) else None)
    return found


def shard_contents(folder: Path, glob: str = "**/*.h5") -> dict[str, Any]:
    """``{relative path: {"attrs": {...}, "datasets": {name: (attrs, bytes of the content)}}}`` of every shard."""
    out: dict[str, Any] = {}
    for path in sorted(Path(folder).glob(glob)):
        if any(part.startswith(".") for part in path.relative_to(folder).parts):
            continue
        with h5py.File(path, "r") as h5:
            entry: dict[str, Any] = {"attrs": {k: _plain(v) for k, v in h5.attrs.items() if k not in VOLATILE}}
            datasets: dict[str, Any] = {}
            blobs = {str(obj.attrs["blob"]) for obj in _datasets(h5) if obj.attrs.get("layout") == "packed-bytes"}

            def visit(name: str, obj: Any, datasets: dict[str, Any] = datasets, blobs: set[str] = blobs) -> None:
                if isinstance(obj, h5py.Dataset) and name not in blobs:
                    data = obj[...]
                    if obj.attrs.get("layout") == "packed-bytes":
                        blob = obj.file[obj.attrs["blob"]][...].tobytes()
                        raw = b"".join(len(blob[a:b]).to_bytes(8, "little") + blob[a:b] for a, b in data.tolist())
                    elif data.dtype == object:
                        raw = b"".join(bytes(np.asarray(v).tobytes()) if not isinstance(v, bytes) else v
                                       for v in data)
                    else:
                        raw = np.ascontiguousarray(data).tobytes()
                    datasets[name] = ({k: _plain(v) for k, v in obj.attrs.items()}, raw)

            h5.visititems(visit)
            entry["datasets"] = datasets
            out[str(path.relative_to(folder))] = entry
    return out
