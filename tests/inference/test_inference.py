"""The one inference module: device resolution, and a run's Predictor against its checkpoint."""

from pathlib import Path

import numpy as np
import pytest
import torch

from costmap_data.errors import ConfigError, TrainError
from costmap_data.inference import Predictor, resolve_device


def test_resolve_device() -> None:
    assert resolve_device("cpu") == "cpu"
    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(ConfigError, match="unknown device"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="CUDA is not available"):
            resolve_device("cuda")


def test_predictor_loads_a_run_and_predicts(tiny_runs: dict[str, Path], one_torch_thread: None) -> None:
    for target, run in tiny_runs.items():
        p = Predictor.load(run, device="cpu")
        assert p.target == target and p.preset == "tiny" and p.device == "cpu"
        w, h = p.input_size
        ow, oh = p.output_size
        images = np.random.default_rng(0).integers(0, 256, size=(3, h, w, 3), dtype=np.uint8)
        out = p.predict(images, batch_size=2)
        assert out.shape == (3, oh, ow) and out.dtype == np.float32
        assert 0.0 <= out.min() and out.max() <= 1.0
        # the same as normalising and running the network by hand
        with torch.no_grad():
            ref = p.model(torch.from_numpy(p.normalization.apply(images)))[:, 0].clamp(0, 1).numpy()
        assert np.allclose(out, ref, atol=1e-6)
        big = p.predict(np.repeat(np.repeat(images, 2, axis=1), 2, axis=2))  # 2x the input size: resized
        assert big.shape == out.shape


def test_missing_run_and_bad_checkpoint_name(tmp_path: Path) -> None:
    with pytest.raises(TrainError, match="run folder not found"):
        Predictor.load(tmp_path / "nothing", device="cpu")
    with pytest.raises(TrainError, match="unknown checkpoint"):
        Predictor.load(tmp_path, device="cpu", which="middle")
