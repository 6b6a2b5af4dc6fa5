"""Training loop: learning, masked loss, exact resume, non-finite loss, run folder contents."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
import torch

from costmap_data.errors import ConfigError, TrainError
from costmap_data.train import distributed, loop
from costmap_data.train.checkpoint import load_checkpoint
from costmap_data.train.config import Schedule, TrainConfig
from costmap_data.train.loop import StepBatchSampler, learning_rate, masked_l1, score_sums, train


def _cfg(**kw: object) -> TrainConfig:
    base: dict[str, object] = {"preset": "tiny", "workers": 0, "threads": 1, "lr": 3e-3, "warmup": 3,
                               "log_every": 1, "tensorboard": False}
    base.update(kw)
    return TrainConfig.model_validate(base)


def test_loss_decreases_and_the_run_folder_is_complete(labeled_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    res = train(labeled_data, run, _cfg(iterations=30, val_every=15, tensorboard=True))
    first, last = sum(res.losses[:5]) / 5, sum(res.losses[-5:]) / 5
    assert last < 0.5 * first
    assert res.best_score is not None and res.best_score > 0.85
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["iterations"] == 30 and cfg["checkpoint_every"] == 15 and cfg["target"] == "topdown"
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert [int(r["step"]) for r in rows if r["phase"] == "train"] == list(range(1, 31))
    val = [r for r in rows if r["phase"] == "val"]
    assert [int(r["step"]) for r in val] == [15, 30]
    assert max(float(r["score"]) for r in val) == pytest.approx(res.best_score, abs=1e-6)
    assert list((run / "tb").glob("events.out.tfevents.*"))
    last_ckpt = load_checkpoint(run / "checkpoints" / "last.pt")  # weights_only=True inside
    best = load_checkpoint(run / "checkpoints" / "best.pt")
    assert last_ckpt["step"] == 30 and best["step"] == res.best_step
    assert set(last_ckpt["rng"]) == {"torch", "cuda", "numpy", "python"}
    assert last_ckpt["model_config"]["input_size"] == [80, 64]
    summary = json.loads((run / "train_result.json").read_text())
    assert summary["world_size"] == 1 and summary["steps"] == 30


def test_masked_l1_ignores_pixels_outside_the_mask() -> None:
    g = torch.Generator().manual_seed(0)
    pred = torch.rand(2, 1, 128, 160, generator=g, requires_grad=True)
    target = torch.rand(2, 1, 128, 160, generator=g)
    mask = (torch.rand(2, 1, 128, 160, generator=g) > 0.7).float()
    loss = masked_l1(pred, target, mask)
    ref = ((pred - target).abs() * mask).sum() / mask.sum()
    assert float(loss.detach()) == pytest.approx(float(ref.detach()), rel=1e-6)
    loss.backward()
    assert pred.grad is not None
    assert torch.count_nonzero(pred.grad[mask == 0]) == 0
    inside = pred.grad[mask > 0]
    assert torch.allclose(inside.abs(), torch.full_like(inside, 1.0 / float(mask.sum())))
    # A huge error outside the mask changes nothing.
    wild = pred.detach() + (1 - mask) * 1e6
    assert float(masked_l1(wild, target, mask)) == pytest.approx(float(loss.detach()), rel=1e-6)


def test_score_clips_predictions_and_uses_only_score_pixels() -> None:
    target = torch.zeros(1, 1, 4, 4)
    pred = torch.full((1, 1, 4, 4), -5.0)  # clipped to 0: perfect
    pred[0, 0, 0, 0] = 2.0  # clipped to 1: error 1 on one pixel
    mask = torch.zeros(1, 1, 4, 4)
    mask[0, 0, :2] = 1
    err, n = score_sums(pred, target, mask)
    assert (err, n) == (1.0, 8.0)


def test_lr_schedule_is_a_pure_function_of_the_step() -> None:
    cfg = TrainConfig(preset="tiny", iterations=100, warmup=10, lr=1e-3, min_lr_ratio=0.1).resolved()
    assert learning_rate(5, cfg) == pytest.approx(5e-4)
    assert learning_rate(10, cfg) == pytest.approx(1e-3)
    assert learning_rate(100, cfg) == pytest.approx(1e-4)
    const = cfg.model_copy(update={"schedule": Schedule.constant})
    assert learning_rate(77, const) == pytest.approx(1e-3)


def test_sampler_resumes_mid_epoch_with_the_same_batches() -> None:
    full = list(StepBatchSampler(23, 4, seed=3, start_step=0, total_steps=13))
    tail = list(StepBatchSampler(23, 4, seed=3, start_step=7, total_steps=13))
    assert tail == full[7:]
    epoch0 = [i for b in full[:5] for i, _ in b]
    assert len(set(epoch0)) == 20  # 5 batches per epoch, no repeats inside an epoch
    assert len({s for b in full for _, s in b}) == 13 * 4  # every sample gets its own augmentation seed
    ranks = [list(StepBatchSampler(23, 4, 3, 0, 2, rank=r, world_size=2)) for r in (0, 1)]
    assert not {i for b in ranks[0] for i, _ in b} & {i for b in ranks[1] for i, _ in b}


class _Interrupt(Exception):
    pass


def test_resume_continues_exactly_like_an_uninterrupted_run(labeled_data: Path, tmp_path: Path) -> None:
    cfg = _cfg(iterations=12, val_every=6)
    ref = train(labeled_data, tmp_path / "ref", cfg)

    def crash(event: loop.ProgressEvent) -> None:
        if event.phase == "train" and event.step == 8:
            raise _Interrupt  # killed after step 8; the last checkpoint is step 6

    with pytest.raises(_Interrupt):
        train(labeled_data, tmp_path / "cut", cfg, progress=crash)
    assert load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")["step"] == 6
    res = train(labeled_data, tmp_path / "cut", cfg)  # the same command again: it resumes by itself
    assert res.start_step == 6
    assert res.losses == pytest.approx(ref.losses[6:], rel=1e-5, abs=1e-7)
    assert res.best_score == pytest.approx(ref.best_score, abs=1e-6)
    a = load_checkpoint(tmp_path / "ref" / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(tmp_path / "cut" / "checkpoints" / "last.pt")["model"]
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)
    steps = [int(r["step"]) for r in csv.DictReader(open(tmp_path / "cut" / "metrics.csv")) if r["phase"] == "train"]
    assert steps == list(range(1, 13))  # rows 7-8 of the interrupted attempt were dropped, not duplicated


def test_non_finite_loss_stops_and_keeps_the_last_good_checkpoint(
    labeled_data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    real = loop.masked_l1

    def poisoned(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        calls["n"] += 1
        out = real(pred, target, mask)
        return out * float("nan") if calls["n"] == 5 else out

    monkeypatch.setattr(loop, "masked_l1", poisoned)
    run = tmp_path / "run"
    with pytest.raises(TrainError, match=r"non-finite training loss \(nan\) at step 5; .*last\.pt \(step 4\)"):
        train(labeled_data, run, _cfg(iterations=10, val_every=100, checkpoint_every=2))
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 4


def test_repeat_is_a_no_op_and_mistakes_are_refused(labeled_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    with pytest.raises(TrainError, match="no checkpoints/last.pt"):
        train(labeled_data, run, _cfg(iterations=2), resume=True)
    train(labeled_data, run, _cfg(iterations=2, val_every=2))
    before = (run / "metrics.csv").read_text()
    again = train(labeled_data, run, _cfg(iterations=2, val_every=2, workers=1))  # runtime fields may differ
    assert again.skipped and again.steps == 2 and (run / "metrics.csv").read_text() == before
    with pytest.raises(TrainError, match=r"other settings \(lr: 0.003 -> 0.01\)"):
        train(labeled_data, run, _cfg(iterations=2, val_every=2, lr=0.01))
    with pytest.raises(ConfigError, match="target='imageplane'"):
        train(labeled_data, run, _cfg(iterations=4, target="imageplane"), resume=True)
    with pytest.raises(TrainError, match="already has 2 of 2 iterations"):
        train(labeled_data, run, _cfg(iterations=2, val_every=2), resume=True)
    manifest = labeled_data / "manifest.json"
    other = tmp_path / "other"
    shutil.copytree(labeled_data, other)
    (other / "manifest.json").write_text(manifest.read_text().replace('"date": null', '"date": "2017-01-01"'))
    with pytest.raises(TrainError, match="trained on other data"):
        train(other, run, _cfg(iterations=2, val_every=2))


def test_no_data_is_a_clear_error(tmp_path: Path) -> None:
    from costmap_data.errors import InputError

    with pytest.raises(InputError, match="no manifest.json"):
        train(tmp_path, tmp_path / "run", _cfg(iterations=2))


def test_preset_defaults_are_resolved_and_explicit_values_win() -> None:
    demo = TrainConfig(preset="demo").resolved()
    assert (demo.iterations, demo.val_every, demo.val_frames, demo.checkpoint_every) == (2000, 250, 500, 250)
    assert demo.batch_size == 10 and demo.target.value == "topdown"
    paper = TrainConfig(preset="paper", val_frames=7, checkpoint_every=99).resolved()
    assert (paper.iterations, paper.val_every, paper.val_frames, paper.checkpoint_every) == (100_000, 2000, 7, 99)
    with pytest.raises(ValueError, match="target"):
        TrainConfig.model_validate({"target": "sideways"})


def test_default_cpu_threads_leave_cores_to_the_loaders(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(distributed.os, "sched_getaffinity", lambda _pid: set(range(8)), raising=False)
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    assert distributed.cpu_threads(2) == 6 and loop.cpu_threads(0) == 8
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "4")  # 4 torchrun processes on this machine
    assert distributed.cpu_threads(1) == 1 and loop.cpu_threads(3) == 1
    monkeypatch.setattr(distributed.os, "sched_getaffinity", lambda _pid: {0, 1}, raising=False)
    monkeypatch.delenv("LOCAL_WORLD_SIZE")
    assert distributed.cpu_threads(2) == 1  # a 2-core machine with 2 workers: 1 compute thread


def test_best_checkpoint_is_chosen_on_val_not_test(labeled_data: Path, tmp_path: Path) -> None:
    from torch.utils.data import DataLoader

    from costmap_data.train.data import LabeledDataset

    run = tmp_path / "run"
    res = train(labeled_data, run, _cfg(iterations=4, val_every=2, val_frames=0))
    summary = json.loads((run / "train_result.json").read_text())
    assert summary["best_chosen_on"] == "val" and summary["val_runs"] == ["run_v"]
    rows = [r for r in csv.DictReader(open(run / "metrics.csv")) if r["phase"] == "val"]
    best = load_checkpoint(run / "checkpoints" / "best.pt")
    assert best["step"] == res.best_step == int(max(rows, key=lambda r: float(r["score"]))["step"])
    # The logged val score is the best checkpoint's score on the val run (run_v), not on the test run.
    model = loop.build_model(loop.NetConfig.model_validate(best["model_config"]))
    model.load_state_dict(best["model"])
    model.eval()

    def score_on(split: str) -> float:
        ds = LabeledDataset(labeled_data, split, "topdown", (80, 64))
        err = cnt = 0.0
        with torch.no_grad():
            for b in DataLoader(ds, batch_size=8):
                e, c = score_sums(model(b["image"]), b["target"], b["score_mask"])
                err, cnt = err + e, cnt + c
        return 1.0 - err / cnt

    assert score_on("val") == pytest.approx(res.best_score, abs=1e-5)
    assert score_on("test") != pytest.approx(res.best_score, abs=1e-5)


def test_a_manifest_without_val_is_refused_with_the_relabel_command(labeled_data: Path, tmp_path: Path) -> None:
    from costmap_data.errors import InputError

    old = tmp_path / "old"
    shutil.copytree(labeled_data, old)
    doc = json.loads((old / "manifest.json").read_text())
    doc["schema_version"] = "1.0"
    del doc["splits"]["val"]
    (old / "manifest.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="no 'val' split") as err:
        train(old, tmp_path / "run", _cfg(iterations=2))
    assert "costmap-data label" in str(err.value.hint)
    assert not (tmp_path / "run" / "checkpoints").exists()
