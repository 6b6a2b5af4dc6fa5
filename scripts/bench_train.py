"""Benchmark of the training stage: is the shard loader ever the bottleneck, and how fast is each preset?

1. Training images/s of the real loop (``costmap_data.train.loop.train``: labelled shards -> DataLoader workers ->
   JPEG reduced decode -> augmentation -> model) as a ratio against the floor of the same model, optimiser and
   batch on tensors already in memory (goal >= 0.9: the loader hides behind the compute).
   Run twice: without the decoded-frame cache (every sample read and decoded: the first epoch of any run) and with
   it (``cache_mb`` 1024, timed after the first epoch: the steady state of a multi-epoch CPU run).
2. The loader alone (images/s with the model removed), for scale.
3. Inference frames/s of every preset on this CPU (batch 1 and 10).

Frames are synthetic 1280x1024 JPEGs (the Flea3's size, ~q90, textured so they compress like camera frames)
written with the project's shard writer. Usage: ``.venv/bin/python scripts/bench_train.py [--frames 60]
[--steps 30] [--workers 1] [--threads 1] [--preset demo] [--images reference|copy]``.
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from costmap_data.shards.layout import LABELED, SHARD
from costmap_data.shards.writer import ShardSetWriter
from costmap_data.train.config import TrainConfig
from costmap_data.train.data import LabeledDataset
from costmap_data.train.loop import ProgressEvent, StepBatchSampler, masked_l1, train
from costmap_data.train.models import Preset, Target, build_model, net_config


def make_data(root: Path, frames: int, size: tuple[int, int] = (1280, 1024), copy: bool = False) -> Path:
    """A DATA folder with one train run and small val and test runs of textured JPEGs and band targets, laid out as
    the label stage writes it: the JPEGs in raw-frames shards, the labelled shards referencing them by
    ``frame_index`` (or holding a copy, ``copy``)."""
    from costmap_data.label.chunks import mask_attrs, target_columns
    from costmap_data.shards.layout import FRAMES, RAW_FRAMES
    from costmap_data.shards.reader import open_shard

    rng = np.random.default_rng(0)
    w, h = size
    base = cv2.resize(rng.integers(0, 255, (h // 16, w // 16, 3), dtype=np.uint8), (w, h),
                      interpolation=cv2.INTER_CUBIC)
    runs = {"train_run": ("train", frames), "val_run": ("val", 10), "test_run": ("test", 10)}
    entries = {}
    for run, (split, n) in runs.items():
        jpegs, targets = [], []
        for _ in range(n):
            pos = rng.uniform(0.2, 0.8)
            img = base.astype(np.int16) + rng.integers(-6, 7, (h, w, 3), dtype=np.int16)
            img[:, int(pos * w) - 60 : int(pos * w) + 60] += 80
            ok, jpg = cv2.imencode(".jpg", np.clip(img, 0, 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 90])
            jpegs.append(jpg.tobytes())
            dist = np.abs(np.arange(160)[None, :] - pos * 160) * np.ones((128, 1))
            targets.append(np.clip(dist / 20, 0, 1))
        with ShardSetWriter(root / "raw" / run, FRAMES, RAW_FRAMES, config={"bench": True}, inputs=[]) as wr:
            wr.append_batch({"stamp_ns": np.arange(n, dtype=np.int64), "image": jpegs})
            (raw,) = wr.close()
        with open_shard(raw) as shard:
            set_id = str(shard.attrs["set_id"])
        tgt = np.stack(targets)
        known = np.ones(tgt.shape, np.uint8)
        columns = {"frame_index": np.arange(n, dtype=np.int64),
                   **({"image": jpegs} if copy else {}),
                   **target_columns("topdown", tgt, tgt < 1, known),
                   **target_columns("imageplane", tgt, tgt < 1, known)}
        with ShardSetWriter(root / "labeled" / run, SHARD, LABELED, config={"bench": True, "loss_band_px": 10},
                            inputs=[], dataset_attrs=mask_attrs(160, 160),
                            attrs={"run": run, "input_size": [640, 512], "output_size": [160, 128],
                                   "raw_frames": f"../../raw/{run}", "raw_set_id": set_id}) as wr:
            wr.append_batch(columns)
            paths = wr.close()
        entries[run] = {"shards": [str(p.relative_to(root)) for p in paths], "frames": n, "split": split}
    (root / "manifest.json").write_text(json.dumps({
        "schema": "costmap-data/manifest", "schema_version": "1.1", "runs": entries,
        "splits": {"train": ["train_run"], "val": ["val_run"], "test": ["test_run"]},
        "normalization": {"mean": [110.0, 110.0, 110.0], "std": [60.0, 60.0, 60.0], "channel_order": "bgr",
                          "input_size": [640, 512], "scale": "0-255"}}))
    return root


def in_memory_rate(preset: str, steps: int, batch: int, warm: int, data: Path) -> tuple[float, float]:
    """Images/s of forward+backward+Adam on one decoded batch held in memory (the floor the loader must meet)."""
    cfg = net_config(preset, Target.topdown)
    ds = LabeledDataset(data, "train", "topdown", cfg.input_size, augment=True)
    items = [ds[(i, i)] for i in range(batch)]
    ds.close()
    x = torch.stack([it["image"] for it in items])
    y = torch.stack([it["target"] for it in items])
    m = torch.stack([it["loss_mask"] for it in items])
    torch.manual_seed(0)
    model = build_model(cfg)
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    for i in range(warm + steps):
        if i == warm:
            t0, c0 = time.perf_counter(), time.process_time()
        loss = masked_l1(model(x), y, m)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return steps * batch / (time.perf_counter() - t0), (time.process_time() - c0) * 1e3 / (steps * batch)


def loop_rate(preset: str, steps: int, batch: int, warm: int, data: Path, workers: int, threads: int,
              cache_mb: float) -> tuple[float, float, float]:
    """The real training loop over the shards, timed between steps ``warm`` and ``warm + steps``.

    Returns (images/s, main-process CPU ms per image, DataLoader-worker CPU ms per image over the whole run).
    """
    stamps: dict[int, tuple[float, float]] = {}

    def tick(e: ProgressEvent) -> None:
        if e.phase == "train":
            stamps[e.step] = (time.perf_counter(), time.process_time())

    with tempfile.TemporaryDirectory() as tmp:
        cfg = TrainConfig(preset=Preset(preset), iterations=warm + steps, batch_size=batch, workers=workers,
                          threads=threads, val_every=10**6, checkpoint_every=10**6, tensorboard=False,
                          cache_mb=cache_mb)
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        train(data, Path(tmp) / "run", cfg, progress=tick)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    worker_ms = ((after.ru_utime + after.ru_stime) - (kids.ru_utime + kids.ru_stime)) * 1e3 / ((warm + steps) * batch)
    (w0, c0), (w1, c1) = stamps[warm], stamps[warm + steps]
    return steps * batch / (w1 - w0), (c1 - c0) * 1e3 / (steps * batch), worker_ms


def loader_rate(preset: str, steps: int, batch: int, data: Path, workers: int) -> float:
    """Images/s of the DataLoader alone (decode, augment, collate), no model."""
    cfg = net_config(preset, Target.topdown)
    ds = LabeledDataset(data, "train", "topdown", cfg.input_size, augment=True)
    sampler = StepBatchSampler(len(ds), batch, 0, 0, steps + 2)
    loader = torch.utils.data.DataLoader(ds, batch_sampler=sampler, num_workers=workers)
    t0 = None
    for i, _b in enumerate(loader):
        if i == 1:
            t0 = time.perf_counter()
    assert t0 is not None
    return (steps + 1) * batch / (time.perf_counter() - t0)


def inference_rate(preset: Preset, target: Target, batch: int, min_s: float = 2.0) -> float:
    cfg = net_config(preset, target)
    model = build_model(cfg).eval()
    x = torch.randn(batch, 3, cfg.input_size[1], cfg.input_size[0])
    with torch.no_grad():
        model(x)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < min_s or n == 0:
            model(x)
            n += batch
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--warm", type=int, default=8)
    ap.add_argument("--batch", type=int, default=10)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--skip-inference", action="store_true")
    ap.add_argument("--images", choices=("reference", "copy"), default="reference",
                    help="labelled shards reference the raw shards' JPEGs (label's default) or hold a copy")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        data = make_data(Path(tmp), args.frames, copy=args.images == "copy")
        print(f"data: {args.frames} frames of 1280x1024 JPEG (images {args.images}) in "
              f"{time.perf_counter() - t0:.1f} s")
        rounds = []
        for _ in range(args.rounds):  # interleaved, so a busy shared machine slows all three alike
            floor, floor_cpu = in_memory_rate(args.preset, args.steps, args.batch, args.warm, data)
            real, real_cpu, real_worker = loop_rate(args.preset, args.steps, args.batch, args.warm, data,
                                                    args.workers, args.threads, 0)
            cached, cached_cpu, cached_worker = loop_rate(args.preset, args.steps, args.batch, args.warm, data,
                                                          args.workers, args.threads, 1024)
            rounds.append((floor, real, cached, floor_cpu, real_cpu, cached_cpu, real_worker, cached_worker))
            print(f"  round: floor {floor:6.1f}  loader {real:6.1f} ({real / floor:.2f})  "
                  f"cached {cached:6.1f} ({cached / floor:.2f}) images/s", flush=True)
        load = loader_rate(args.preset, args.steps, args.batch, data, args.workers)
    med = [float(np.median([r[i] for r in rounds])) for i in range(8)]
    floor, real, cached, floor_cpu, real_cpu, cached_cpu, real_worker, cached_worker = med
    r_real = float(np.median([r[1] / r[0] for r in rounds]))
    r_cached = float(np.median([r[2] / r[0] for r in rounds]))
    print(f"preset {args.preset}, batch {args.batch}, torch threads {args.threads}, workers {args.workers}, "
          f"median of {args.rounds} rounds")
    print(f"training, in-memory tensors (floor):  {floor:8.1f} images/s   main CPU {floor_cpu:6.1f} ms/image")
    print(f"training, shard loader, no cache:     {real:8.1f} images/s   ratio {r_real:.2f} (goal >= 0.9)   "
          f"main CPU {real_cpu:6.1f} ms/image, worker CPU {real_worker:5.1f} ms/image")
    print(f"training, shard loader, frame cache:  {cached:8.1f} images/s   ratio {r_cached:.2f}   "
          f"main CPU {cached_cpu:6.1f} ms/image, worker CPU {cached_worker:5.1f} ms/image "
          f"(timed steps {args.warm}-{args.warm + args.steps}; epoch 1 = {args.frames // args.batch} steps)")
    print(f"main-process CPU of the real loop / floor: {real_cpu / floor_cpu:.2f} (no cache), "
          f"{cached_cpu / floor_cpu:.2f} (cache): > 1 would be loop overhead outside the loader")
    print(f"loader alone:                         {load:8.1f} images/s   = {load / floor:.1f}x the model's need")
    if not args.skip_inference:
        for preset in Preset:
            for target in Target:
                if preset is not Preset.paper and target is Target.imageplane:
                    continue  # same network as topdown
                r1 = inference_rate(preset, target, 1)
                r10 = inference_rate(preset, target, 10)
                print(f"inference {preset.value:5s} {target.value:10s}: {r1:8.2f} frames/s (batch 1) "
                      f"{r10:8.2f} frames/s (batch 10)")


if __name__ == "__main__":
    main()
