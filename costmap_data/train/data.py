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

Mirror augmentation (train only, ``flip`` > 0, not in the paper): with probability ``flip`` the frame is replaced by
what the mirror-image world would show (see :meth:`LabeledDataset._mirrored`); drawn before the white balance from
the same per-key generator.

Augmentation (train only, the paper's white-balance perturbation): each BGR channel of the 0-255 image is
multiplied by a gain drawn from N(1, sigma) clipped to [1 - clip, 1 + clip] (0.9-1.1), the result clipped to
[0, 255], before normalisation. A key ``(frame, seed)`` (what :class:`StepBatchSampler` yields) draws the gains
from ``numpy.random.default_rng(seed)``, so augmentation does not depend on which worker loads the frame.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch.utils.data import Dataset

from costmap_data.errors import InputError
from costmap_data.imaging import decode_image
from costmap_data.label.manifest import Normalization, Split, read_manifest
from costmap_data.train.models import Target

if TYPE_CHECKING:
    from costmap_data.label.dataset import LabeledShard

TARGET_SIZE = (160, 128)
"""(width, height) of every target and mask."""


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
        flip: float = 0.0,
    ) -> None:
        self.data_dir = Path(data_dir)
        self.manifest = read_manifest(self.data_dir)
        self.split = Split(split)
        self.target = Target(target)
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.augment = augment
        self.wb_sigma = float(wb_sigma)
        self.wb_clip = float(wb_clip)
        self.flip = float(flip)
        self.norm = normalization or self.manifest.normalization
        self._mean = np.asarray(self.norm.mean, np.float32)
        self._std = np.asarray(self.norm.std, np.float32)
        self.paths = self.manifest.shards(self.split)
        counts = [self._inspect(p) for p in self.paths]
        self._cx = self._principal_x() if self.augment and self.flip > 0 else None
        self.offsets = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)]).astype(np.int64)
        self._rng = np.random.default_rng(seed)
        self._open: dict[int, LabeledShard] = {}
        self.cache_bytes = int(cache_mb * 2**20)
        self._cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self._cached_bytes = 0
        self._pid = os.getpid()

    # -------------------------------------------------------------- metadata
    def _inspect(self, path: Path) -> int:
        from costmap_data.label.dataset import open_labeled

        with open_labeled(path) as shard:
            shard.require(self.target.value, (TARGET_SIZE[1], TARGET_SIZE[0]))
            return shard.frames

    def _principal_x(self) -> float:
        """The principal point's x at the input size (px, pixel centres at integers), equal in every shard."""
        from costmap_data.label.dataset import open_labeled

        found = set()
        for path in self.paths:
            with open_labeled(path) as shard:
                a = shard.attrs
                if a.camera_K is None:
                    raise InputError("flip augmentation needs the camera calibration, which this shard lacks",
                                     path=path, hint="label with --camera, or train with flip: 0")
                scale = self.input_size[0] / a.input_size[0]  # pixel centres: (cx + 0.5) * scale - 0.5
                found.add(round((float(a.camera_K[0][2]) + 0.5) * scale - 0.5, 6))
        if len(found) != 1:
            raise InputError(f"the shards' principal points differ ({sorted(found)}); flip needs one camera",
                             path=self.data_dir / "manifest.json", hint="train with flip: 0")
        return found.pop()

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def locate(self, index: int) -> tuple[Path, int]:
        """(shard path, row in that shard) of dataset frame ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} out of range 0..{len(self) - 1}")
        k = int(np.searchsorted(self.offsets, index, side="right") - 1)
        return self.paths[k], int(index - self.offsets[k])

    # -------------------------------------------------------------- handles
    def _shard(self, k: int) -> LabeledShard:
        if self._pid != os.getpid():  # forked: drop the parent's cache, never use its handles
            self._open, self._pid = {}, os.getpid()
            self._cache, self._cached_bytes = {}, 0
        shard = self._open.get(k)
        if shard is None:
            from costmap_data.label.dataset import LabeledShard

            shard = self._open[k] = LabeledShard.open(self.paths[k])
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
    def _mirrored(self, cx: float, image: np.ndarray, target: np.ndarray, loss_mask: np.ndarray,
                  score_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The frame as a mirror-image world shows it: the image reflected about the principal point's column
        (``u -> 2 cx - u``, the exact mirror of a laterally centred pinhole camera with radial distortion; edge
        columns repeated), the top-down target left-right about the vehicle's axis, the image-plane target about
        ``cx`` at the target's scale."""
        import cv2

        w = self.input_size[0]

        def reflect(a: np.ndarray, c: float, nearest: bool) -> np.ndarray:
            m = np.array([[-1.0, 0.0, 2.0 * c], [0.0, 1.0, 0.0]])
            flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
            return cv2.warpAffine(a, m, (a.shape[1], a.shape[0]), flags=flags, borderMode=cv2.BORDER_REPLICATE)

        image = reflect(image, cx, nearest=False)
        if self.target is Target.topdown:
            return image, target[:, ::-1].copy(), loss_mask[:, ::-1].copy(), score_mask[:, ::-1].copy()
        ct = (cx + 0.5) * target.shape[1] / w - 0.5
        t = reflect(target.astype(np.float32), ct, nearest=False).astype(np.float16)
        lm = reflect(loss_mask.astype(np.uint8), ct, nearest=True) > 0
        sm = reflect(score_mask.astype(np.uint8), ct, nearest=True) > 0
        return image, t, lm, sm

    def read_raw(self, index: int) -> dict[str, Any]:
        """Undecoded frame: ``image`` bytes, ``target`` (128, 160) float32, masks uint8, ``run``/``frame_index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"frame {index} out of range 0..{len(self) - 1}")
        k = int(np.searchsorted(self.offsets, index, side="right") - 1)
        row = int(index - self.offsets[k])
        shard = self._shard(k)
        t = self.target.value
        loss_mask, score_mask = shard.masks_row(t, row)
        return {
            "image": shard.image_bytes(row),
            "target": np.asarray(shard.target_row(t, row), dtype=np.float32),
            "loss_mask": loss_mask,
            "score_mask": score_mask,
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
        if self._cx is not None and rng.random() < self.flip:
            decoded, target, loss_mask, score_mask = self._mirrored(self._cx, decoded, target, loss_mask, score_mask)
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
