"""CLI: train / train --describe / predict through typer's CliRunner; the library predict API."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from costmap_data.cli.main import app
from costmap_data.imaging import decode_image
from costmap_data.inference import Predictor
from costmap_data.train.data import LabeledDataset

runner = CliRunner()


@pytest.fixture(scope="module")
def trained_run(labeled_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("cli")
    cfg = root / "train.yaml"
    cfg.write_text("threads: 1\ntensorboard: false\nlr: 0.003\nwarmup: 2\nval_every: 6\n")
    run = root / "run"
    args = ["train", str(labeled_data), "--out", str(run), "--preset", "tiny", "--iterations", "6", "--workers", "0",
            "--config", str(cfg)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "trained 6 steps" in res.output and "best val score" in res.output
    again = runner.invoke(app, [*args, "--json"])  # the same command again is a no-op
    assert again.exit_code == 0 and "up to date" in again.stderr, again.output
    doc = json.loads(again.stdout)  # one JSON document on stdout
    assert doc["skipped"] is True and doc["steps"] == 6 and 0 <= doc["best_score"] <= 1
    return run


def test_describe_prints_every_preset_with_flops_and_rates() -> None:
    res = runner.invoke(app, ["train", "--describe"])
    assert res.exit_code == 0, res.output
    for word in ("paper", "demo", "tiny", "topdown", "imageplane", "13.88", "GFLOP/frame"):
        assert word in res.output
    one = runner.invoke(app, ["train", "--describe", "--preset", "paper", "--target", "topdown"])
    assert one.exit_code == 0 and "imageplane" not in one.output and " 94 " in one.output


def test_bad_inputs_give_exit_codes_and_messages(labeled_data: Path, tmp_path: Path) -> None:
    res = runner.invoke(app, ["train", str(tmp_path / "missing"), "--out", str(tmp_path / "run")])
    assert res.exit_code == 3 and "data folder not found" in res.output
    res = runner.invoke(app, ["train", str(labeled_data), "--target", "sideways", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "target" in res.output and "topdown" in res.output
    res = runner.invoke(app, ["train", str(labeled_data)])
    assert res.exit_code == 2 and "--out RUN" in res.output
    res = runner.invoke(app, ["train", "--describe", "--preset", "huge"])
    assert res.exit_code == 2 and "unknown preset" in res.output
    res = runner.invoke(app, ["train", str(labeled_data), "--out", str(tmp_path / "r2"), "--resume"])
    assert res.exit_code == 6 and "no checkpoints/last.pt" in res.output
    res = runner.invoke(app, ["predict", str(tmp_path / "norun"), str(labeled_data), "--out", str(tmp_path / "p")])
    assert res.exit_code == 6 and "run folder not found" in res.output


def test_predict_writes_png_and_npy_for_images_and_shards(trained_run: Path, labeled_data: Path,
                                                          tmp_path: Path) -> None:
    ds = LabeledDataset(labeled_data, "test", "topdown", (320, 256))
    shard_path, _row = ds.locate(0)
    images = tmp_path / "images"
    images.mkdir()
    raw = [ds.read_raw(i)["image"] for i in range(3)]
    ds.close()
    for i, data in enumerate(raw):
        (images / f"frame.{i}.jpg").write_bytes(data)
    res = runner.invoke(app, ["predict", str(trained_run), str(images), "--out", str(tmp_path / "p1")])
    assert res.exit_code == 0, res.output
    assert "wrote 3 cost maps" in res.output
    cost = np.load(tmp_path / "p1" / "frame.1.npy")
    png = cv2.imread(str(tmp_path / "p1" / "frame.1.png"), cv2.IMREAD_UNCHANGED)
    assert cost.shape == (128, 160) and cost.dtype == np.float32 and 0 <= cost.min() and cost.max() <= 1
    assert png.shape == (128, 160) and np.abs(png.astype(float) - cost * 255).max() <= 0.5 + 1e-6

    predictor = Predictor.load(trained_run, device="cpu")
    assert predictor.target == "topdown" and predictor.output_size == (160, 128)
    direct = predictor.predict([decode_image(raw[1], predictor.input_size)])
    assert np.allclose(direct[0], cost, atol=1e-6)
    big = predictor.predict(np.stack([cv2.imdecode(np.frombuffer(r, np.uint8), 1) for r in raw]))
    assert big.shape == (3, 128, 160)  # 320x256 inputs are resized (INTER_AREA) to the network's 80x64

    res = runner.invoke(app, ["predict", str(trained_run), str(shard_path), "--out", str(tmp_path / "p2")])
    assert res.exit_code == 0, res.output
    assert len(list((tmp_path / "p2").glob("*.npy"))) == 10  # the fixture writes shards of 10 frames
    assert (tmp_path / "p2" / "shard-00000_000000.png").exists()
    res = runner.invoke(app, ["predict", str(trained_run), str(tmp_path / "nothing"), "--out", str(tmp_path / "p3")])
    assert res.exit_code == 3 and "input not found" in res.output


def test_cli_resume_continues_the_run(trained_run: Path, labeled_data: Path) -> None:
    res = runner.invoke(app, ["train", str(labeled_data), "--out", str(trained_run), "--preset", "tiny",
                              "--iterations", "8", "--workers", "0", "--resume"])
    assert res.exit_code == 0, res.output
    assert "trained 8 steps (from 6)" in res.output
    assert json.loads((trained_run / "train_result.json").read_text())["start_step"] == 6


def test_predict_reads_the_images_a_labelled_shard_references(tiny_runs: dict[str, Path], tiny_labelled: Path,
                                                               tmp_path: Path) -> None:
    """Labelled shards of ``images: reference`` hold no image: predict reads each frame from the raw shards."""
    from costmap_data.label.dataset import LabeledShard
    from costmap_data.train.predict import predict

    shard_path = sorted((tiny_labelled / "labeled").glob("*/shard-00000.h5"))[0]
    with LabeledShard.open(shard_path) as shard:
        assert "image" not in shard.shard
        first, index = shard.image_bytes(0), int(shard.shard["frame_index"][0])
    result = predict(tiny_runs["topdown"], shard_path, tmp_path / "p", device="cpu")
    assert result.count == 8
    got = np.load(tmp_path / "p" / f"shard-00000_{index:06d}.npy")
    predictor = Predictor.load(tiny_runs["topdown"], device="cpu")
    assert np.allclose(got, predictor.predict_encoded([first])[0], atol=1e-6)
