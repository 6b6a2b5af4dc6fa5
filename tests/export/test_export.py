"""export: ONNX (run by onnxruntime) and TorchScript equal predict to 1e-4 on real labelled frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from costmap_data.cli.main import app

pytest.importorskip("onnxruntime")


def _frames(data: Path, predictor) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Decoded BGR frames at the network input size from the fixture's labelled shards (as evaluate feeds them)."""
    from costmap_data.label.dataset import LabeledShard

    shard_path = sorted((data / "labeled").rglob("*.h5"))[0]
    with LabeledShard.open(shard_path) as shard:
        encoded = [shard.encoded_image(i) for i in range(3)]
    return np.stack(predictor.decode(encoded))


@pytest.mark.usefixtures("one_torch_thread")
def test_onnx_and_torchscript_equal_predict(tiny_labelled: Path, tiny_runs: dict[str, Path], tmp_path: Path) -> None:
    import onnxruntime as ort
    import torch

    from costmap_data.export import export_run
    from costmap_data.inference import Predictor

    for target, run in tiny_runs.items():
        predictor = Predictor.load(run, device="cpu")
        frames = _frames(tiny_labelled, predictor)
        w, h = predictor.input_size
        assert frames.shape == (3, h, w, 3) and frames.dtype == np.uint8
        want = predictor.predict(frames)
        assert want.shape == (3, 128, 160) and 0 <= want.min() and want.max() <= 1
        onnx = export_run(run, "onnx", tmp_path / f"{target}.onnx", check_frames=frames)
        session = ort.InferenceSession(str(onnx.path), providers=["CPUExecutionProvider"])
        (inp,), (out,) = session.get_inputs(), session.get_outputs()
        assert (inp.name, inp.type, out.name, out.type) == ("image", "tensor(uint8)", "cost", "tensor(float)")
        got = session.run(["cost"], {"image": frames})[0]
        assert got.dtype == np.float32 and got.shape == (3, 128, 160)
        np.testing.assert_allclose(got, want, atol=1e-4, rtol=0)
        one = session.run(["cost"], {"image": frames[1:2]})[0]  # the batch size is dynamic
        np.testing.assert_allclose(one[0], want[1], atol=1e-4, rtol=0)
        ts = export_run(run, "torchscript", tmp_path / f"{target}.pt", check_frames=frames)
        module = torch.jit.load(str(ts.path))
        got = module(torch.from_numpy(frames)).numpy()
        np.testing.assert_allclose(got, want, atol=1e-4, rtol=0)
        side = json.loads(onnx.sidecar.read_text())
        assert side["input"]["shape"] == ["N", h, w, 3] and side["output"]["shape"] == ["N", 128, 160]
        assert side["target"] == target and side["max_abs_diff_vs_predict"] <= 1e-4


def test_export_cli(tiny_runs: dict[str, Path], tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "net.pt"
    res = runner.invoke(app, ["export", str(tiny_runs["topdown"]), "--format", "torchscript", "--out", str(out),
                              "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["output_shape"] == ["N", 128, 160] and doc["max_abs_diff"] <= 1e-4 and out.is_file()
    res = runner.invoke(app, ["export", str(tiny_runs["topdown"]), "-f", "tflite", "-o", str(out)])
    assert res.exit_code == 2 and "onnx, torchscript" in res.output
    res = runner.invoke(app, ["export", str(tmp_path / "nope"), "-f", "onnx", "-o", str(out)])
    assert res.exit_code == 6 and "run folder not found" in res.output


@pytest.mark.usefixtures("one_torch_thread")
def test_the_ground_warp_network_exports_to_onnx(tiny_labelled: Path, tmp_path: Path) -> None:
    """The geometric top-down variant's grid_sample runs in onnxruntime and equals predict."""
    import onnxruntime as ort

    from costmap_data.export import export_run
    from costmap_data.inference import Predictor
    from costmap_data.train.config import TrainConfig
    from costmap_data.train.loop import train

    run = tmp_path / "ground"
    train(tiny_labelled, run, TrainConfig(target="topdown", preset="tiny", iterations=2, batch_size=2, workers=0,
                                          warmup=0, val_every=2, tensorboard=False, ground_warp=True))
    predictor = Predictor.load(run, device="cpu")
    frames = _frames(tiny_labelled, predictor)
    onnx = export_run(run, "onnx", tmp_path / "ground.onnx", check_frames=frames)
    got = ort.InferenceSession(str(onnx.path), providers=["CPUExecutionProvider"]).run(["cost"], {"image": frames})[0]
    np.testing.assert_allclose(got, predictor.predict(frames), atol=1e-4, rtol=0)
