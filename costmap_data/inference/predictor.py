"""A trained run's network with its normalisation: images in, clipped cost maps out.

Images whose size differs from the network input are resized with ``INTER_AREA`` (the training loader decodes
exact 2x/4x/8x JPEG reductions in the DCT domain instead; both are area averages); encoded frames (JPEG/PNG
bytes, as stored in shards) go through :meth:`Predictor.decode`, which uses that reduced decode.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from costmap_data.errors import InputError, TrainError

if TYPE_CHECKING:
    from costmap_data.label.manifest import Normalization
    from costmap_data.train.models import CostmapNet

WHICH = ("best", "last")
"""Checkpoints a run holds: ``best`` (falls back to ``last`` when the run never validated) and ``last``."""


def checkpoint_path(run_dir: Path, which: str = "best") -> Path:
    """The ``.pt`` file ``which`` names: ``best``, ``last`` (in ``RUN/checkpoints/``) or a path to a ``.pt``."""
    from costmap_data.train.checkpoint import BEST, CHECKPOINTS, LAST

    if which.endswith(".pt"):
        return Path(which)
    if which not in WHICH:
        raise TrainError(f"unknown checkpoint {which!r}", hint="use best, last or a path to a .pt file")
    path = run_dir / CHECKPOINTS / (BEST if which == "best" else LAST)
    if which == "best" and not path.is_file():
        path = run_dir / CHECKPOINTS / LAST
    if not run_dir.is_dir():
        raise TrainError("run folder not found", path=run_dir, hint="pass the --out folder of costmap-data train")
    return path


@dataclass
class Predictor:
    """A run's network (eval mode, on ``device``), its normalisation and what it predicts."""

    model: CostmapNet
    normalization: Normalization
    target: str
    """``topdown`` or ``imageplane``."""
    preset: str
    device: str

    @classmethod
    def load(cls, run_dir: Path | str, device: str = "auto", which: str = "best") -> Predictor:
        """The network of ``RUN/checkpoints/<which>.pt``; raises :class:`TrainError` naming the file."""
        from costmap_data.inference.device import resolve_device
        from costmap_data.label.manifest import Normalization
        from costmap_data.train.checkpoint import load_checkpoint
        from costmap_data.train.models import NetConfig, build_model

        dev = resolve_device(device)
        path = checkpoint_path(Path(run_dir), which)
        ckpt = load_checkpoint(path, map_location="cpu")
        model = build_model(NetConfig.model_validate(ckpt["model_config"]))
        model.load_state_dict(ckpt["model"])
        model.eval().to(dev)
        config = ckpt.get("config") or {}
        return cls(model, Normalization.from_dict(ckpt["normalization"], path), str(config.get("target", "?")),
                   str(config.get("preset", "?")), dev)

    @property
    def input_size(self) -> tuple[int, int]:
        """Network input (width, height) in pixels."""
        w, h = self.model.cfg.input_size
        return int(w), int(h)

    @property
    def output_size(self) -> tuple[int, int]:
        """Cost map (width, height) in pixels."""
        w, h = self.model.cfg.output_size
        return int(w), int(h)

    def forward_normalised(self, x: np.ndarray, clip: bool = True) -> np.ndarray:
        """(N, 3, H, W) normalised inputs -> (N, out_h, out_w) float32 cost maps, clipped to [0, 1]."""
        import torch

        with torch.no_grad():
            y = self.model(torch.from_numpy(np.ascontiguousarray(x, np.float32)).to(self.device))[:, 0]
        if clip:
            y = y.clamp(0.0, 1.0)
        return y.float().cpu().numpy()

    def predict(self, images_bgr: Sequence[np.ndarray] | np.ndarray, *, batch_size: int = 16,
                clip: bool = True) -> np.ndarray:
        """(N, out_h, out_w) float32 cost maps for uint8 BGR images (H, W, 3) (a list or an (N, H, W, 3) array).

        Images of another size than :attr:`input_size` are resized with ``INTER_AREA``; with ``clip`` the linear
        network output is clipped to [0, 1], the range of the targets.
        """
        import cv2

        w, h = self.input_size
        out: list[np.ndarray] = []
        for a in range(0, len(images_bgr), batch_size):
            chunk = []
            for img in images_bgr[a : a + batch_size]:
                img = np.asarray(img)
                if img.ndim != 3 or img.shape[2] != 3:
                    raise InputError(f"expected a BGR image (H, W, 3), got shape {img.shape}")
                if img.shape[:2] != (h, w):
                    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
                chunk.append(img)
            out.append(self.forward_normalised(self.normalization.apply(np.stack(chunk)), clip))
        return np.concatenate(out) if out else np.zeros((0, *self.output_size[::-1]), np.float32)

    def decode(self, encoded: Sequence[Any]) -> list[np.ndarray]:
        """BGR uint8 images at the network input size from encoded frames (bytes or uint8 arrays; reduced JPEG
        decode where exact)."""
        from costmap_data.imaging import decode_image

        return [decode_image(bytes(e) if isinstance(e, bytes | bytearray | memoryview)
                             else np.asarray(e, np.uint8).tobytes(), self.input_size) for e in encoded]

    def normalise_encoded(self, encoded: Sequence[Any]) -> np.ndarray:
        """(N, 3, H, W) float32 network inputs from encoded frames."""
        return np.asarray(self.normalization.apply(np.stack(self.decode(encoded))), np.float32)

    def predict_encoded(self, encoded: Sequence[Any]) -> np.ndarray:
        """(N, out_h, out_w) cost maps for encoded frames, in one forward pass."""
        return self.forward_normalised(self.normalise_encoded(encoded))
