"""A trained run as the evaluation sees it: encoded frames in, clipped cost maps out."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import EvaluateError


def resolve_device(device: str) -> str:
    """``auto`` -> ``cuda`` when available, else ``cpu``; other values pass through."""
    if device != "auto":
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


@dataclass
class Predictor:
    """A run's network with its normalisation, target and preset (from ``RUN/config.json``)."""

    model: Any
    norm: Any
    target: str
    preset: str
    device: str

    @classmethod
    def load(cls, run_dir: Path, device: str = "auto") -> Predictor:
        from costmap_data.train.predict import load_model

        cfg_path = Path(run_dir) / "config.json"
        if not cfg_path.is_file():
            raise EvaluateError("no config.json: not a training run", path=run_dir,
                                hint="pass the --out folder of `costmap-data train`")
        cfg = json.loads(cfg_path.read_text(encoding="utf-8"))
        dev = resolve_device(device)
        model, norm = load_model(run_dir, dev)
        return cls(model, norm, str(cfg["target"]), str(cfg.get("preset", "?")), dev)

    @property
    def input_size(self) -> tuple[int, int]:
        w, h = self.model.cfg.input_size
        return int(w), int(h)

    def decode(self, encoded: Sequence[np.ndarray]) -> list[np.ndarray]:
        """BGR uint8 images at the network input size (reduced JPEG decode where exact)."""
        from costmap_data.imaging import decode_image

        return [decode_image(np.asarray(e, np.uint8).tobytes(), self.input_size) for e in encoded]

    def normalise_encoded(self, encoded: Sequence[np.ndarray]) -> np.ndarray:
        """(N, 3, H, W) float32 network inputs."""
        return np.asarray(self.norm.apply(np.stack(self.decode(encoded))), np.float32)

    def forward_normalised(self, x: np.ndarray) -> np.ndarray:
        """(N, 3, H, W) normalised inputs -> (N, Ho, Wo) cost maps clipped to [0, 1]."""
        import torch

        with torch.no_grad():
            y = self.model(torch.from_numpy(np.ascontiguousarray(x, np.float32)).to(self.device))[:, 0]
        return y.clamp(0.0, 1.0).float().cpu().numpy()

    def predict_encoded(self, encoded: Sequence[np.ndarray]) -> np.ndarray:
        """(N, Ho, Wo) cost maps for encoded frames."""
        return self.forward_normalised(self.normalise_encoded(encoded))
