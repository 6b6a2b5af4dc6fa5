"""A PyTorch Dataset over the labelled shards of one split of ``DATA/manifest.json``.

Each item is a dict of float32 tensors: ``image`` (3, H_in, W_in) BGR normalised by the manifest's mean/std
(0-255 scale), ``target`` (1, 128, 160) cost in [0, 1], ``loss_mask`` and ``score_mask`` (1, 128, 160) in {0, 1}.

Fork safety: the dataset holds shard *paths* and frame counts only. Construction opens each shard briefly to read
its frame count and attributes and closes it again; an item access opens the shard in the calling process (a
DataLoader worker) and keeps it open there. The per-process handle cache is dropped on pickling and whenever
the process id changes, so no HDF5 handle ever crosses a fork.

With ``cache_mb`` > 0 each process keeps decoded frames (uint8 image at the input size, float16 target, boolean
masks; ~140 kB per frame at 160x128) up to that budget, so later epochs skip the shard read and the JPEG decode;
the cache, like the handles, never crosses a fork or pickling.

JPEG bytes are decoded straight at the input size with OpenCV's reduced decode (``IMREAD_REDUCED_COLOR_2/4/8``)
when the source is an exact 2x/4x/8x multiple of it, else decoded in full and resized with ``INTER_AREA``.

Augmentation (train only, the paper's white-balance perturbation): each BGR channel of the 0-255 image is
multiplied by a gain drawn from N(1, sigma) clipped to [1 - clip, 1 + clip] (0.9-1.1), the result clipped to
[0, 255], before normalisation. A key ``(frame, seed)`` (what :class:`StepBatchSampler` yields) draws the gains
from ``numpy.random.default_rng(seed)``, so augmentation does not depend on which worker loads the frame.
"""

from __future__ import annotations

import json
import os
import random
import struct
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from costmap_data.errors import InputError
from costmap_data.train.models import Target

MANIFEST = "manifest.json"
MANIFEST_SCHEMA = "costmap-data/manifest"
LABELED_SCHEMA = "costmap-data/labeled"
TARGET_SIZE = (160, 128)
"""(width, height) of every target and mask."""


class Split(str, Enum):
    """Which runs of the manifest to read."""

    train = "train"
    test = "test"


@dataclass(frozen=True)
class Normalization:
    """Per-channel BGR mean and std on the 0-255 scale: ``x = (pixel - mean) / std``."""

    mean: tuple[float, float, float]
    std: tuple[float, float, float]

    def to_dict(self) -> dict[str, Any]:
        return {"mean": list(self.mean), "std": list(self.std), "channel_order": "bgr", "scale": "0-255"}

    @classmethod
    def from_dict(cls, d: dict[str, Any], path: Path | None = None) -> Normalization:
        try:
            mean = tuple(float(v) for v in d["mean"])
            std = tuple(float(v) for v in d["std"])
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"normalization needs 3 'mean' and 3 'std' values: {err}", path=path) from err
        if len(mean) != 3 or len(std) != 3 or min(std) <= 0:
            raise InputError(f"normalization mean {mean} / std {std} must be 3 values each, std > 0", path=path)
        if str(d.get("channel_order", "bgr")).lower() != "bgr":
            raise InputError(f"normalization channel_order {d.get('channel_order')!r} is not 'bgr'", path=path)
        return cls((mean[0], mean[1], mean[2]), (std[0], std[1], std[2]))

    def apply(self, images_bgr: np.ndarray) -> np.ndarray:
        """(N, H, W, 3) or (H, W, 3) BGR 0-255 (any dtype) -> (N, 3, H, W) / (3, H, W) float32 normalised."""
        x = np.asarray(images_bgr, dtype=np.float32)
        y = (x - np.asarray(self.mean, np.float32)) / np.asarray(self.std, np.float32)
        return np.ascontiguousarray(np.moveaxis(y, -1, -3), dtype=np.float32)


@dataclass(frozen=True)
class Manifest:
    """The parts of ``DATA/manifest.json`` training reads."""

    path: Path
    runs: dict[str, dict[str, Any]]
    splits: dict[str, list[str]]
    normalization: Normalization

    def shards(self, split: Split | str) -> list[Path]:
        """Absolute shard paths of the runs in ``split``, in manifest order."""
        out: list[Path] = []
        for run in self.splits.get(Split(split).value, []):
            entry = self.runs.get(run)
            if entry is None:
                raise InputError(f"split lists run {run!r} that is not in 'runs'", path=self.path,
                                 hint="re-run costmap-data label")
            out += [self.path.parent / s for s in entry.get("shards", [])]
        return out


def read_manifest(data_dir: Path | str) -> Manifest:
    """Read and check ``DATA/manifest.json`` (raises :class:`InputError` naming the file and the fix)."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise InputError("data folder not found", path=data_dir, hint="pass the DATA folder written by label")
    path = data_dir / MANIFEST
    if not path.is_file():
        raise InputError("no manifest.json in the data folder", path=data_dir,
                         hint="run `costmap-data label` first; it writes DATA/manifest.json")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"manifest is not valid JSON: {err}", path=path) from err
    if not isinstance(doc, dict) or doc.get("schema") != MANIFEST_SCHEMA:
        found = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(f"not a costmap-data manifest (schema {found!r})",
                         path=path, hint="re-run costmap-data label")
    major = str(doc.get("schema_version", "")).split(".")[0]
    if major != "1":
        raise InputError(f"manifest schema_version {doc.get('schema_version')!r} is not supported (expected 1.x)",
                         path=path, hint="upgrade costmap-data or re-run label with this version")
    for key in ("runs", "splits", "normalization"):
        if not isinstance(doc.get(key), dict):
            raise InputError(f"manifest has no {key!r} mapping", path=path, hint="re-run costmap-data label")
    splits = {k: [str(r) for r in v] for k, v in doc["splits"].items()}
    return Manifest(path, doc["runs"], splits, Normalization.from_dict(doc["normalization"], path))


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF or a PNG's IHDR header without decoding; None when not found."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return int(w), int(h)
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return int(w), int(h)
        i += 2 + length
    return None


def decode_image(data: bytes, size: tuple[int, int]) -> np.ndarray:
    """Decode JPEG/PNG bytes to uint8 BGR ``(h, w, 3)`` at ``size = (w, h)``.

    Uses ``IMREAD_REDUCED_COLOR_{2,4,8}`` when the source is exactly that multiple of ``size`` (checked on the
    decoded shape), else decodes in full and resizes with ``INTER_AREA``. Raises ``ValueError`` on bad bytes.
    """
    import cv2

    w, h = size
    flag = cv2.IMREAD_COLOR
    src = image_size(data)
    if src is not None:
        for factor, reduced in ((2, cv2.IMREAD_REDUCED_COLOR_2), (4, cv2.IMREAD_REDUCED_COLOR_4),
                                (8, cv2.IMREAD_REDUCED_COLOR_8)):
            if src == (w * factor, h * factor):
                flag = reduced
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if img is None:
        raise ValueError("image bytes could not be decoded")
    if img.shape[:2] != (h, w):
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    return img


def white_balance_gains(rng: np.random.Generator, sigma: float, clip: float) -> np.ndarray:
    """(3,) float32 per-channel gains ~ N(1, sigma), clipped to [1 - clip, 1 + clip]."""
    return np.clip(rng.normal(1.0, sigma, size=3), 1.0 - clip, 1.0 + clip).astype(np.float32)


def seed_worker(worker_id: int) -> None:
    """DataLoader ``worker_init_fn``: seed numpy and ``random`` from torch's per-worker seed."""
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)
    info = torch.utils.data.get_worker_info()
    if info is not None and isinstance(info.dataset, LabeledDataset):
        info.dataset.reseed(seed)


class LabeledDataset(Dataset[dict[str, torch.Tensor]]):
    """Frames of one split of a labelled DATA folder, for one target, at the network's input size."""

    def __init__(
        self,
        data_dir: Path | str,
        split: Split | str,
        target: Target | str,
        input_size: tuple[int, int],
        *,
        augment: bool = False,
        wb_sigma: float = 0.05,
        wb_clip: float = 0.1,
        normalization: Normalization | None = None,
        seed: int = 0,
        cache_mb: float = 0.0,
    ) -> None:
        self.data_dir = Path(data_dir)
        self.manifest = read_manifest(self.data_dir)
        self.split = Split(split)
        self.target = Target(target)
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.augment = augment
        self.wb_sigma = float(wb_sigma)
        self.wb_clip = float(wb_clip)
        self.norm = normalization or self.manifest.normalization
        self._mean = np.asarray(self.norm.mean, np.float32)
        self._std = np.asarray(self.norm.std, np.float32)
        self.paths = self.manifest.shards(self.split)
        counts = [self._inspect(p) for p in self.paths]
        self.offsets = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int64)
        self._rng = np.random.default_rng(seed)
        self._open: dict[int, Any] = {}
        self.cache_bytes = int(cache_mb * 2**20)
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._cached_bytes = 0
        self._pid = os.getpid()

    # -------------------------------------------------------------- metadata
    def _inspect(self, path: Path) -> int:
        from costmap_data.shards.reader import open_shard

        names = [self.target.value, f"{self.target.value}_loss_mask", f"{self.target.value}_score_mask", "image"]
        with open_shard(path, LABELED_SCHEMA) as shard:
            missing = [n for n in names if n not in shard]
            if missing:
                raise InputError(f"labelled shard lacks {missing}", path=path, hint="re-run costmap-data label")
            shape = tuple(shard[self.target.value].shape[1:])
            if shape != (TARGET_SIZE[1], TARGET_SIZE[0]):
                raise InputError(f"{self.target.value} frames are {shape}, expected (128, 160)", path=path,
                                 hint="label with output_size 160x128")
            return int(shard.frames)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def locate(self, index: int) -> tuple[Path, int]:
        """(shard path, row in that shard) of dataset frame ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} out of range 0..{len(self) - 1}")
        k = int(np.searchsorted(self.offsets, index, side="right") - 1)
        return self.paths[k], int(index - self.offsets[k])

    # -------------------------------------------------------------- handles
    def _shard(self, k: int) -> Any:
        if self._pid != os.getpid():  # forked: drop the parent's cache, never use its handles
            self._open, self._pid = {}, os.getpid()
            self._cache, self._cached_bytes = {}, 0
        shard = self._open.get(k)
        if shard is None:
            from costmap_data.shards.reader import open_shard

            shard = self._open[k] = open_shard(self.paths[k], LABELED_SCHEMA)
        return shard

    def close(self) -> None:
        """Close this process's shard handles."""
        if self._pid == os.getpid():
            for shard in self._open.values():
                shard.close()
        self._open = {}

    def open_handles(self) -> int:
        """Number of shard files this process holds open through this dataset."""
        return len(self._open) if self._pid == os.getpid() else 0

    def reseed(self, seed: int) -> None:
        """Reseed the generator used for integer keys (called per worker by :func:`seed_worker`)."""
        self._rng = np.random.default_rng(seed)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_open"] = {}
        state["_cache"], state["_cached_bytes"] = {}, 0
        return state

    # -------------------------------------------------------------- items
    def read_raw(self, index: int) -> dict[str, Any]:
        """Undecoded frame: ``image`` bytes, ``target`` (128, 160) float32, masks uint8, ``run``/``frame_index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} out of range 0..{len(self) - 1}")
        k = int(np.searchsorted(self.offsets, index, side="right") - 1)
        row = int(index - self.offsets[k])
        shard = self._shard(k)
        t = self.target.value
        return {
            "image": shard.read("image", row),
            "target": np.asarray(shard[t][row], dtype=np.float32),
            "loss_mask": np.asarray(shard[f"{t}_loss_mask"][row]),
            "score_mask": np.asarray(shard[f"{t}_score_mask"][row]),
            "path": self.paths[k],
            "row": row,
        }

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, torch.Tensor]:
        if isinstance(key, tuple):
            index, seed = int(key[0]), int(key[1])
            rng = np.random.default_rng(seed)
        else:
            index, rng = int(key), self._rng
        entry = self._cache.get(index)
        if entry is None:
            raw = self.read_raw(index)
            try:
                decoded = decode_image(raw["image"], self.input_size)
            except ValueError as err:
                raise InputError(f"frame {raw['row']}: {err}", path=raw["path"], hint="re-run label") from err
            entry = (decoded, raw["target"].astype(np.float16), raw["loss_mask"] > 0, raw["score_mask"] > 0)
            size = sum(a.nbytes for a in entry)
            if self._cached_bytes + size <= self.cache_bytes:
                self._cache[index] = entry
                self._cached_bytes += size
        decoded, target, loss_mask, score_mask = entry
        img = decoded.astype(np.float32)
        if self.augment:
            img = np.clip(img * white_balance_gains(rng, self.wb_sigma, self.wb_clip), 0.0, 255.0)
        x = ((img - self._mean) / self._std).transpose(2, 0, 1)
        return {
            "image": torch.from_numpy(np.ascontiguousarray(x)),
            "target": torch.from_numpy(target[None].astype(np.float32)),
            "loss_mask": torch.from_numpy(loss_mask[None].astype(np.float32)),
            "score_mask": torch.from_numpy(score_mask[None].astype(np.float32)),
        }
