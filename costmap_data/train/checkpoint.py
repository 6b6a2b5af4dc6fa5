"""Run checkpoints: everything needed to continue a run exactly, loadable with ``torch.load(weights_only=True)``.

A checkpoint (``RUN/checkpoints/{last,best}.pt``) is a dict of tensors and plain Python values only:
``model`` (state dict), ``optimizer`` (state dict), ``step`` (completed optimiser steps), ``rng`` (torch CPU and
CUDA states as uint8 tensors, numpy's MT19937 state as an int64 tensor plus ints, Python's ``random`` state as
lists), ``config`` (the resolved TrainConfig as JSON-able dict), ``model_config`` (NetConfig dict),
``normalization`` (mean/std dict), ``best_score`` / ``best_step`` and ``format`` (:data:`FORMAT`).
"""

from __future__ import annotations

import pickle
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from costmap_data.errors import TrainError
from costmap_data.io import atomic_path

FORMAT = "costmap-data/checkpoint-1"
CHECKPOINTS = "checkpoints"
LAST = "last.pt"
BEST = "best.pt"


def rng_state() -> dict[str, Any]:
    """Torch, CUDA, numpy and Python RNG states as tensors and lists (weights_only-safe)."""
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": {"kind": str(kind), "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached": float(cached)},
        "python": {"version": int(version), "state": [int(v) for v in internal],
                   "gauss_next": None if gauss_next is None else float(gauss_next)},
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what :func:`rng_state` captured."""
    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    p = state["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss_next"]))


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` atomically (a crash never leaves a half-written checkpoint at ``path``)."""
    with atomic_path(path) as tmp:
        torch.save({"format": FORMAT, **payload}, tmp)


def load_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint with ``weights_only=True``; raises :class:`TrainError` naming the file.

    Whatever the file holds, the error is one line saying what it is: not a PyTorch file, a bare pickle or a
    file holding Python objects (not safe to load: unpickling it could run code), corrupt, or another format.
    Nothing in it is ever unpickled beyond tensors and plain containers.
    """
    path = Path(path)
    if not path.is_file():
        raise TrainError("checkpoint not found", path=path, hint="train first, or pass the RUN folder of a run")
    hint = "pass best.pt or last.pt of a costmap-data training run"
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as err:
        raise TrainError(f"checkpoint cannot be read ({err.strerror})", path=path, hint=hint) from err
    if head != b"PK\x03\x04":  # torch.save writes a zip archive; anything else is not ours
        what = ("a bare Python pickle, which is not safe to load (unpickling it could run code)"
                if head[:1] == b"\x80" else "not a PyTorch file" if head else "an empty file")
        raise TrainError(f"not a costmap-data checkpoint: {what}", path=path, hint=hint)
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        raise TrainError("not a costmap-data checkpoint and not safe to load: it holds Python objects other than "
                         "tensors and plain data (unpickling them could run code from the file)",
                         path=path, hint=hint) from err
    except Exception as err:  # noqa: BLE001 - torch's errors on damaged archives vary (RuntimeError, EOFError...)
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        if "weights_only" in first:  # never relay torch's advice to disable the safe loader
            first = type(err).__name__
        raise TrainError(f"checkpoint is corrupt or truncated ({first.split('. ')[0]})", path=path,
                         hint="copy it again, or " + hint) from err
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise TrainError(f"not a costmap-data checkpoint (format {found!r})",
                         path=path, hint=f"expected format {FORMAT}")
    return ckpt
