"""Check that two trees of costmap-data extract the same output from the same logs.

Runs ``extract`` on every INPUT with the code of OLD_TREE and of NEW_TREE (each on ``PYTHONPATH``, in its own
process) for each image check, then compares, file by file under ``raw/``: every HDF5 dataset's attributes
(the ``blake3`` dataset digest and ``nbytes`` included), shape and dtype, the bytes of every unfiltered dataset
read back (blobs too), the root and group attributes (times left out), ``extract_report.json`` whole, and the
runs that failed. Exit status 1 on any difference. Usage::

    python scripts/check_extract_same.py OLD_TREE NEW_TREE INPUT... [--checks header,decode,full]

e.g. ``git worktree add /tmp/old <commit>`` and ``python scripts/check_extract_same.py /tmp/old . bags/``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np

SKIP_ATTRS = {"created_ns", "created", "created_at", "stage_seconds"}
"""Attributes that record when, not what."""


def run(tree: Path, inp: Path, out: Path, check: str) -> str:
    """Extract ``inp`` into ``out`` with the code in ``tree``; returns the failed runs as JSON."""
    env = dict(os.environ, PYTHONPATH=str(tree.resolve()))
    code = ("import json; from pathlib import Path; from costmap_data.bags.config import ExtractConfig; "
            "from costmap_data.bags.extract import extract; "
            f"r = extract([Path({str(inp)!r})], Path({str(out)!r}), ExtractConfig(image_check={check!r})); "
            "print(json.dumps(r.failed, sort_keys=True))")
    done = subprocess.run([sys.executable, "-c", code], env=env, check=True, cwd=tempfile.gettempdir(),
                          capture_output=True, text=True)
    return done.stdout


def _dataset(name: str, obj: Any) -> dict[str, str]:
    found = {k: repr(v) for k, v in obj.attrs.items() if k not in SKIP_ATTRS}
    found["_shape"], found["_dtype"] = repr(obj.shape), repr(obj.dtype)
    if obj.compression is None:  # filtered ones are covered by their digest attribute
        v = obj[...]
        raw = repr(v.tolist()).encode() if v.dtype.kind == "O" else np.asarray(v).tobytes()
        found["_data"] = hashlib.sha256(raw).hexdigest()
    return found


def dump(root: Path) -> dict[str, Any]:
    """What is compared, per file under ``root``."""
    out: dict[str, Any] = {}
    for f in sorted(root.rglob("*")) if root.exists() else []:
        rel = str(f.relative_to(root))
        if f.name == "extract_report.json":
            out[rel] = json.loads(f.read_text())
        elif f.suffix == ".h5":
            with h5py.File(f, "r") as h5:
                d: dict[str, Any] = {"/": {k: repr(v) for k, v in h5.attrs.items() if k not in SKIP_ATTRS}}

                def visit(name: str, obj: Any, d: dict[str, Any] = d) -> None:
                    if isinstance(obj, h5py.Dataset):
                        d[name] = _dataset(name, obj)
                    else:
                        d[name] = {k: repr(v) for k, v in obj.attrs.items() if k not in SKIP_ATTRS}

                h5.visititems(visit)
            out[rel] = d
    return out


def _report(tag: str, old: dict[str, Any], new: dict[str, Any]) -> None:
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        print(f"DIFF {tag} {key}")
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b)):
                if a.get(k) != b.get(k):
                    print(f"    {k}: {str(a.get(k))[:200]} | {str(b.get(k))[:200]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("inputs", type=Path, nargs="+")
    ap.add_argument("--checks", default="header,decode", help="image checks to run (header, decode, full)")
    args = ap.parse_args()
    bad = 0
    with tempfile.TemporaryDirectory(prefix="check-extract-") as tmp:
        for inp in args.inputs:
            for check in args.checks.split(","):
                tag = f"{inp} [{check}]"
                got = {}
                for name, tree in (("old", args.old), ("new", args.new)):
                    out = Path(tmp) / name
                    shutil.rmtree(out, ignore_errors=True)
                    failed = run(tree, inp, out, check)
                    got[name] = {**dump(out / "raw"), "_failed": failed}
                same = got["old"] == got["new"]
                if not same:
                    bad += 1
                    _report(tag, got["old"], got["new"])
                print(f"{tag}: {'same' if same else 'DIFFERENT'} ({len(got['new']) - 1} files)")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
