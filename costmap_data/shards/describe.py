"""Describe a shard as plain data: root attributes, datasets (shape, dtype, chunks, codec, ratio), groups.

The description is what the JSON Schemas in ``costmap_data/schemas`` validate and what ``costmap-data shards
inspect`` prints. It reads metadata only (no dataset content).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from costmap_data.shards import digest as dg
from costmap_data.shards.packed import BLOBS, blob_path, is_packed, kind_of
from costmap_data.shards.reader import py_value

# HDF5 filter ids -> codec names (hdf5plugin registers the plugin ones)
FILTER_NAMES = {
    1: "gzip",
    2: "shuffle",
    3: "fletcher32",
    4: "szip",
    6: "scaleoffset",
    307: "bzip2",
    32001: "blosc",
    32004: "lz4",
    32008: "bitshuffle",
    32015: "zstd",
    32026: "blosc2",
}


def filters_of(ds: Any) -> list[str]:
    """Names of the filters in a dataset's pipeline, in order (``[]`` when stored raw)."""
    plist = ds.id.get_create_plist()
    names = []
    for i in range(plist.get_nfilters()):
        code = plist.get_filter(i)[0]
        names.append(FILTER_NAMES.get(code, f"filter-{code}"))
    return names


def codec_of(ds: Any) -> str:
    """The compression codec of a dataset (``none`` when stored raw); shuffle is shown as ``+shuffle``."""
    names = filters_of(ds)
    main = [n for n in names if n not in ("shuffle", "fletcher32")]
    text = "+".join(main) if main else "none"
    return text + ("+shuffle" if "shuffle" in names else "")


def _attrs(obj: Any) -> dict[str, Any]:
    return {k: py_value(v) for k, v in obj.attrs.items()}


def describe_dataset(ds: Any) -> dict[str, Any]:
    """``{"dtype", "shape", "chunks", "codec", "stored_bytes", "nbytes", "ratio", "attrs"}`` of one dataset.

    ``nbytes`` is the uncompressed payload recorded by the writer (for bytes and str: the bytes of every
    element); ``stored_bytes`` the space of its chunks in the file (for str only the heap references, so ``ratio``
    is ``None`` there: the text lives in the global heap). A packed bytes column is described as one dataset of
    dtype ``packed-uint8`` and shape ``[frames]``: ``chunks`` and ``codec`` are its blob's, ``stored_bytes`` those
    of the extents and the blob together, and ``blob`` names the blob.
    """
    if is_packed(ds):
        return _describe_packed(ds)
    attrs = _attrs(ds)
    kind = kind_of(ds)
    stored = int(ds.id.get_storage_size())
    nbytes = attrs.get("nbytes")
    if nbytes is None and kind == dg.FIXED:
        nbytes = int(ds.size * ds.dtype.itemsize)
    ratio = round(nbytes / stored, 3) if kind == dg.FIXED and stored and nbytes is not None else None
    return {
        "dtype": dg.dtype_name(ds.dtype),
        "shape": [int(s) for s in ds.shape],
        "chunks": [int(c) for c in ds.chunks] if ds.chunks else None,
        "codec": codec_of(ds),
        "stored_bytes": stored,
        "nbytes": int(nbytes) if nbytes is not None else None,
        "ratio": ratio,
        "attrs": attrs,
    }


def _describe_packed(ds: Any) -> dict[str, Any]:
    import h5py

    attrs = _attrs(ds)
    where = blob_path(ds)
    blob = ds.file.get(where) if where else None
    blob = blob if isinstance(blob, h5py.Dataset) else None  # validate reports a missing blob
    stored = int(ds.id.get_storage_size()) + (int(blob.id.get_storage_size()) if blob is not None else 0)
    nbytes = attrs.get("nbytes")
    return {
        "dtype": dg.dtype_name(ds.dtype, packed=True),
        "shape": [int(ds.shape[0])] if ds.shape else [],
        "chunks": [int(c) for c in blob.chunks] if blob is not None and blob.chunks else None,
        "codec": codec_of(blob) if blob is not None else "none",
        "stored_bytes": stored,
        "nbytes": int(nbytes) if nbytes is not None else None,
        "ratio": round(nbytes / stored, 3) if stored and isinstance(nbytes, int) else None,
        "blob": where,
        "attrs": attrs,
    }


def _members(group: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    import h5py

    datasets, groups = {}, {}
    for name, obj in group.items():
        if isinstance(obj, h5py.Dataset):
            datasets[name] = describe_dataset(obj)
        elif isinstance(obj, h5py.Group) and name != BLOBS:  # blobs are described with their packed columns
            sub_d, sub_g = _members(obj)
            groups[name] = {"attrs": _attrs(obj), "datasets": sub_d}
            if sub_g:
                groups[name]["groups"] = sub_g
    return datasets, groups


def describe_h5(h5: Any) -> dict[str, Any]:
    """Describe an open h5py.File (see the module docstring); ``config``/``inputs`` are parsed from JSON."""
    attrs = _attrs(h5)
    for key in ("config", "inputs"):
        if isinstance(attrs.get(key), str):
            try:
                attrs[key] = json.loads(attrs[key])
            except json.JSONDecodeError:
                pass  # left as text: the JSON Schema then reports the wrong type
    datasets, groups = _members(h5)
    return {"attrs": attrs, "datasets": datasets, "groups": groups}


def describe(path: Path | str) -> dict[str, Any]:
    """Describe the shard at ``path`` after checking it opens (see :func:`costmap_data.shards.reader.open_shard`)."""
    from costmap_data.shards.reader import open_shard

    p = Path(path)
    with open_shard(p) as shard:
        doc = describe_h5(shard.file)
    doc["path"] = str(p)
    doc["file_bytes"] = p.stat().st_size
    return doc
