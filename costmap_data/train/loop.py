"""The training stage: ``train(data_dir, run_dir, config)`` learns one cost-map network from labelled shards.

Loss: L1 over the loss mask, **normalised by the number of masked pixels in the batch** (the mean absolute error
on loss-mask pixels; the paper sums, which only rescales the gradient, and Adam is nearly scale invariant). Adam.
Validation on the **val** split (never test: test is only scored by evaluate, compare and drive); ``best.pt`` is
the checkpoint of the best val score = 1 - (sum over score-mask pixels of |clip(pred, 0, 1) - truth|) / (number
of score-mask pixels), pooled over all validated frames. An empty val split makes best.pt the last checkpoint
(warned); a manifest without one (schema 1.0) is refused.

Data order is a pure function of (seed, step): epoch ``e`` is the order of a ``DistributedSampler`` (seed, epoch
``e``; one replica on a single process) cut into batches, each frame paired with an augmentation seed. A resumed
run therefore sees exactly the batches, augmentations, parameters and optimiser state of an uninterrupted one.

Under ``torchrun`` (``WORLD_SIZE`` > 1) the model is wrapped in DistributedDataParallel (gloo on CPU, NCCL on
GPU), each process reads its own share of every epoch, losses and scores are averaged over processes and only
rank 0 writes files and reports progress. ``batch_size`` is per process.
"""

from __future__ import annotations

import contextlib
import csv
import math
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from costmap_data.errors import ConfigError, TrainError
from costmap_data.io import atomic_write_json, atomic_write_text, sha256_file
from costmap_data.label.manifest import Manifest
from costmap_data.shards.verify import verify_shards
from costmap_data.stage import output_lock
from costmap_data.train.checkpoint import (
    BEST,
    CHECKPOINTS,
    LAST,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from costmap_data.train.config import ResolvedTrainConfig, Schedule, TrainConfig
from costmap_data.train.data import LabeledDataset, Split, read_manifest, seed_worker
from costmap_data.train.distributed import (
    DistInfo,
    all_mean,
    all_sum,
    cpu_threads,
    dist_from_env,
    param_digest,
    train_device,
)
from costmap_data.train.ground import GroundWarp
from costmap_data.train.models import NetConfig, build_model, net_config

METRICS = "metrics.csv"
RESULT = "train_result.json"
METRIC_FIELDS = ["step", "phase", "loss", "score", "lr", "images_per_s", "elapsed_s"]


@dataclass
class ProgressEvent:
    """What the loop reports after every step (``phase`` "train") and validation (``phase`` "val")."""

    phase: str
    step: int
    total: int
    loss: float
    lr: float
    images_per_s: float
    score: float | None = None


Progress = Callable[[ProgressEvent], None]


@dataclass
class TrainResult:
    """Outcome of :func:`train`."""

    run_dir: Path
    steps: int
    start_step: int
    last_loss: float
    best_score: float | None
    best_step: int | None
    last_score: float | None
    world_size: int
    losses: list[float] = field(default_factory=list)
    """Training loss of every step this call ran (start_step+1 .. steps), averaged over processes."""
    param_digests: list[str] = field(default_factory=list)
    """sha256 of the final parameters on each rank (all equal under DDP)."""
    skipped: bool = False
    """True when the run folder already held this run, complete: nothing was trained."""


def learning_rate(step: int, cfg: ResolvedTrainConfig) -> float:
    """Learning rate of 1-based ``step``: linear warm-up, then constant or cosine decay to min_lr_ratio*lr."""
    if cfg.warmup and step <= cfg.warmup:
        return cfg.lr * step / cfg.warmup
    if cfg.schedule is Schedule.constant:
        return cfg.lr
    span = max(1, cfg.iterations - cfg.warmup)
    t = min(1.0, max(0.0, (step - cfg.warmup) / span))
    return cfg.lr * (cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t)))


def masked_l1(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean |pred - target| over mask pixels; all (B, 1, 128, 160). Pixels outside the mask get zero gradient."""
    diff = torch.where(mask > 0, (pred - target).abs(), torch.zeros_like(pred))
    return diff.sum() / mask.sum().clamp_min(1.0)


def score_sums(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> tuple[float, float]:
    """(sum of |clip(pred, 0, 1) - clip(target, 0, 1)| over mask, number of mask pixels): the paper's score is
    1 - a/b (:mod:`costmap_data.paper_score`, shared with evaluate)."""
    from costmap_data.paper_score import masked_abs_error

    err, on = masked_abs_error(pred, target, mask)
    return float(err.sum()), float(on.sum())


class StepBatchSampler(Sampler[list[tuple[int, int]]]):
    """Batches of ``(frame, augmentation seed)`` for steps ``start+1 .. total``; a pure function of the step."""

    def __init__(self, n: int, batch_size: int, seed: int, start_step: int, total_steps: int,
                 rank: int = 0, world_size: int = 1) -> None:
        from torch.utils.data import DistributedSampler

        self.n, self.batch_size, self.seed = n, batch_size, seed
        self.start_step, self.total_steps = start_step, total_steps
        # DistributedSampler only needs len(); a range stands in for the dataset.
        self._sampler: DistributedSampler[int] = DistributedSampler(
            range(n), num_replicas=world_size, rank=rank, shuffle=True, seed=seed, drop_last=True  # type: ignore[arg-type]
        )
        self.per_epoch = len(self._sampler) // batch_size
        self.rank = rank
        if self.per_epoch == 0:
            raise TrainError(f"{n} training frames give no batch of {batch_size} per process (world {world_size})",
                             hint="label more data or lower --batch-size")

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        epoch_cache: dict[int, list[int]] = {}
        for step in range(self.start_step + 1, self.total_steps + 1):
            epoch, k = divmod(step - 1, self.per_epoch)
            if epoch not in epoch_cache:
                epoch_cache.clear()
                self._sampler.set_epoch(epoch)
                epoch_cache[epoch] = list(self._sampler)
            idx = epoch_cache[epoch][k * self.batch_size : (k + 1) * self.batch_size]
            base = (self.seed * 1_000_003 + step) * 4096 + self.rank * self.batch_size
            yield [(int(i), base + j) for j, i in enumerate(idx)]

    def __len__(self) -> int:
        return self.total_steps - self.start_step


# ------------------------------------------------------------------------------------------- run files
class _Metrics:
    """Append-only metrics.csv (rank 0); on resume, rows after the checkpoint's step are dropped first."""

    def __init__(self, path: Path, start_step: int) -> None:
        self.path = path
        rows: list[dict[str, str]] = []
        if path.is_file() and start_step > 0:
            with open(path, newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if int(r["step"]) <= start_step]
        lines = [",".join(METRIC_FIELDS)] + [",".join(r.get(k, "") for k in METRIC_FIELDS) for r in rows]
        atomic_write_text(path, "\n".join(lines) + "\n")
        self._fh = open(path, "a", newline="")  # noqa: SIM115 - kept open for the run
        self._w = csv.DictWriter(self._fh, METRIC_FIELDS)

    def write(self, **row: Any) -> None:
        self._w.writerow({k: ("" if row.get(k) is None else row[k]) for k in METRIC_FIELDS})
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


def _validate(model: torch.nn.Module, ds: LabeledDataset, cfg: ResolvedTrainConfig, dist: DistInfo,
              device: torch.device) -> tuple[float, float]:
    """(score, masked L1 loss) on the val split, pooled over frames (and processes)."""
    n = len(ds)
    frames = np.arange(n) if not cfg.val_frames or cfg.val_frames >= n else np.unique(
        np.linspace(0, n - 1, cfg.val_frames).round().astype(int))
    mine = frames[dist.rank :: dist.world_size].tolist()
    loader = DataLoader(ds, batch_size=cfg.batch_size, sampler=mine, num_workers=min(cfg.workers, 1),
                        worker_init_fn=seed_worker)
    err = cnt = lsum = lcnt = 0.0
    was_training = model.training
    model.eval()
    with torch.no_grad():
        for batch in loader:
            pred = model(batch["image"].to(device))
            tgt, lm, sm = (batch[k].to(device) for k in ("target", "loss_mask", "score_mask"))
            e, c = score_sums(pred, tgt, sm)
            err, cnt = err + e, cnt + c
            lsum += float(((pred - tgt).abs() * (lm > 0)).sum())
            lcnt += float((lm > 0).sum())
    model.train(was_training)
    err, cnt, lsum, lcnt = all_sum([err, cnt, lsum, lcnt], dist, device)
    return (1.0 - err / cnt if cnt else float("nan")), (lsum / lcnt if lcnt else float("nan"))


RUNTIME_FIELDS = frozenset({"workers", "threads", "device", "cache_mb", "tensorboard", "log_every"})
"""Config fields that change how a run executes, not what it computes: they may differ between attempts."""


def _check_resume(run_dir: Path, cfg: TrainConfig, resume: bool, data_sha: str) -> tuple[dict[str, Any] | None, bool]:
    """(checkpoint to continue from or None, whether the run is already complete with these settings).

    Without ``--resume`` a run folder holding the same settings is continued (an interrupted run resumes) or, when
    complete, left alone (a repeated command is a no-op); other settings are refused. ``--resume`` continues with
    changed settings (e.g. more ``iterations``), except the ones that define the run.
    """
    last = run_dir / CHECKPOINTS / LAST
    if not last.exists():
        if resume:
            raise TrainError("--resume but there is no checkpoints/last.pt", path=run_dir,
                             hint="start the run without --resume")
        return None, False
    ckpt = load_checkpoint(last)
    old, new = ckpt["config"], cfg.model_dump(mode="json")
    for key in ("target", "preset", "batch_size", "seed"):
        if old.get(key) != new[key]:
            raise ConfigError(f"{key}={new[key]!r}, but the run in this folder was started with {old.get(key)!r}",
                              path=last, hint=f"drop the {key} option or choose another --out")
    if ckpt.get("data_sha256") not in (None, data_sha):
        raise TrainError("the run in this folder was trained on other data (DATA/manifest.json differs)",
                         path=run_dir, hint="choose another --out, or delete the run folder to retrain")
    if resume:
        return ckpt, False
    changed = [f"{k}: {old.get(k)!r} -> {new[k]!r}" for k in sorted(new)
               if k not in RUNTIME_FIELDS and old.get(k) != new[k]]
    if changed:
        raise TrainError(f"the run folder holds a run with other settings ({'; '.join(changed)})", path=run_dir,
                         hint="pass --resume to continue it with the new settings, or choose another --out")
    return ckpt, int(ckpt["step"]) >= int(new["iterations"])


def train(data_dir: Path, run_dir: Path, config: TrainConfig, *, resume: bool = False,
          progress: Progress | None = None, net: NetConfig | None = None) -> TrainResult:
    """Train one network on ``data_dir``'s train split into ``run_dir``; see the module docstring.

    ``net`` overrides the preset's network (tests and experiments); the checkpoint records whichever is used.
    Raises :class:`TrainError` (no data, bad checkpoint, non-finite loss) and :class:`ConfigError`.
    """
    cfg = config.resolved()
    run_dir = Path(run_dir)
    dist = dist_from_env()
    device = train_device(cfg, dist)
    threads = cfg.threads or (cpu_threads(cfg.workers) if device.type == "cpu" else None)
    if threads:
        torch.set_num_threads(threads)
    if dist.world_size > 1 and not torch.distributed.is_initialized():
        if device.type == "cuda":
            torch.cuda.set_device(device)
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    try:
        lock = output_lock(run_dir, "train") if dist.main else contextlib.nullcontext()  # rank 0 writes the run
        with lock:
            return _train(data_dir, run_dir, cfg, resume, progress, net, dist, device)
    finally:
        if dist.world_size > 1 and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def _open_data(data_dir: Path, cfg: ResolvedTrainConfig, netcfg: NetConfig, dist: DistInfo,
               manifest_path: Path) -> tuple[LabeledDataset, LabeledDataset]:
    """The train split (augmented) and the val split (normalised with the train statistics)."""
    train_ds = LabeledDataset(data_dir, Split.train, cfg.target, netcfg.input_size, augment=True,
                              wb_sigma=cfg.wb_sigma, wb_clip=cfg.wb_clip, seed=cfg.seed, cache_mb=cfg.cache_mb,
                              flip=cfg.flip)
    if len(train_ds) == 0:
        raise TrainError("the manifest's train split has no frames", path=Path(data_dir) / "manifest.json",
                         hint="label runs into the train split")
    val_ds = LabeledDataset(data_dir, Split.val, cfg.target, netcfg.input_size, normalization=train_ds.norm)
    if len(val_ds) == 0 and dist.main:
        warnings.warn(f"{manifest_path}: the val split is empty, so best.pt is the last checkpoint (nothing to "
                      "choose on); label with --val-fraction > 0 and at least 3 runs to choose on val",
                      stacklevel=3)
    return train_ds, val_ds


class _Run:
    """One training attempt: model, optimiser, the best checkpoint so far and (rank 0) the run's files."""

    def __init__(self, run_dir: Path, cfg: ResolvedTrainConfig, netcfg: NetConfig, ckpt: dict[str, Any] | None,
                 data: tuple[LabeledDataset, LabeledDataset], data_sha: str, dist: DistInfo,
                 device: torch.device) -> None:
        self.run_dir, self.cfg, self.netcfg, self.dist, self.device = run_dir, cfg, netcfg, dist, device
        self.train_ds, self.val_ds = data
        self.data_sha = data_sha
        torch.manual_seed(cfg.seed)
        self.model = build_model(netcfg).to(device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=cfg.lr, betas=cfg.betas)
        self.start_step, self.best_score, self.best_step = 0, None, None
        if ckpt is not None:
            self.model.load_state_dict(ckpt["model"])
            self.optimizer.load_state_dict(ckpt["optimizer"])
            self.start_step, self.best_score, self.best_step = (int(ckpt["step"]), ckpt.get("best_score"),
                                                                ckpt.get("best_step"))
            set_rng_state(ckpt["rng"])
        if self.start_step >= cfg.iterations:
            raise TrainError(f"the run already has {self.start_step} of {cfg.iterations} iterations", path=run_dir,
                             hint="pass a larger --iterations to continue it")
        self.ddp: torch.nn.Module = self.model
        if dist.world_size > 1:
            self.ddp = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[device.index] if device.type == "cuda" else None)
        self.ckpt_dir = run_dir / CHECKPOINTS
        self.metrics: _Metrics | None = None
        self.tb: Any = None
        if dist.main:
            self.ckpt_dir.mkdir(parents=True, exist_ok=True)
            cfg.save(run_dir / "config.json")
            self.metrics = _Metrics(run_dir / METRICS, self.start_step)
            if cfg.tensorboard:
                from torch.utils.tensorboard import SummaryWriter

                self.tb = SummaryWriter(str(run_dir / "tb"), purge_step=self.start_step + 1 if self.start_step
                                        else None)
        self.saved_step: int | None = self.start_step if ckpt is not None else None
        self.last_score: float | None = None
        self.loss_v = float("nan")
        self.losses: list[float] = []

    def payload(self, step: int) -> dict[str, Any]:
        """What a checkpoint of ``step`` holds (see :mod:`costmap_data.train.checkpoint`)."""
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(), "step": step,
                "rng": rng_state(), "config": self.cfg.model_dump(mode="json"),
                "model_config": self.netcfg.model_dump(mode="json"), "normalization": self.train_ds.norm.to_dict(),
                "best_score": self.best_score, "best_step": self.best_step, "data_sha256": self.data_sha}

    def loader(self) -> DataLoader[Any]:
        """Batches of the steps still to run (a pure function of seed and step)."""
        cfg, dist = self.cfg, self.dist
        sampler = StepBatchSampler(len(self.train_ds), cfg.batch_size, cfg.seed, self.start_step, cfg.iterations,
                                   dist.rank, dist.world_size)
        return DataLoader(self.train_ds, batch_sampler=sampler, num_workers=cfg.workers, worker_init_fn=seed_worker,
                          pin_memory=self.device.type == "cuda", prefetch_factor=4 if cfg.workers else None,
                          generator=torch.Generator().manual_seed(cfg.seed))

    def step(self, step: int, batch: dict[str, torch.Tensor], lr: float) -> int:
        """One optimiser step on ``batch``; returns its number of frames. Stops on a non-finite loss."""
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        x = batch["image"].to(self.device, non_blocking=True)
        tgt = batch["target"].to(self.device, non_blocking=True)
        lm = batch["loss_mask"].to(self.device, non_blocking=True)
        pred = self.ddp(x)  # (B, 1, 128, 160)
        loss = masked_l1(pred, tgt, lm)
        (self.loss_v,) = all_mean([float(loss.detach())], self.dist, self.device)
        if not math.isfinite(self.loss_v):
            kept = (f"checkpoints/last.pt (step {self.saved_step}) was left as it was, the last good one"
                    if self.saved_step is not None else "no checkpoint had been written yet")
            raise TrainError(f"non-finite training loss ({self.loss_v}) at step {step}; training stopped and {kept}",
                             path=self.run_dir, hint="resume with a lower --lr, or check the data of the train split")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.losses.append(self.loss_v)
        return int(x.shape[0])

    def log_train(self, step: int, lr: float, ips: float, elapsed: float) -> None:
        if self.metrics is not None:
            self.metrics.write(step=step, phase="train", loss=f"{self.loss_v:.6f}", lr=f"{lr:.6g}",
                               images_per_s=f"{ips:.2f}", elapsed_s=f"{elapsed:.1f}")
        if self.tb is not None:
            self.tb.add_scalar("train/loss", self.loss_v, step)
            self.tb.add_scalar("train/lr", lr, step)

    def validate(self, step: int, lr: float, ips: float, t0: float, progress: Progress | None) -> None:
        """Score the val split; a better score than any before writes ``best.pt``."""
        self.last_score, val_loss = _validate(self.model, self.val_ds, self.cfg, self.dist, self.device)
        if self.best_score is None or self.last_score > self.best_score:
            self.best_score, self.best_step = self.last_score, step
            if self.dist.main:
                save_checkpoint(self.ckpt_dir / BEST, self.payload(step))
        if self.metrics is not None:
            self.metrics.write(step=step, phase="val", loss=f"{val_loss:.6f}", score=f"{self.last_score:.6f}",
                               elapsed_s=f"{time.perf_counter() - t0:.1f}")
        if self.tb is not None:
            self.tb.add_scalar("val/score", self.last_score, step)
            self.tb.add_scalar("val/loss", val_loss, step)
        if progress is not None and self.dist.main:
            progress(ProgressEvent("val", step, self.cfg.iterations, val_loss, lr, ips, self.last_score))

    def save_last(self, step: int) -> None:
        save_checkpoint(self.ckpt_dir / LAST, self.payload(step))
        self.saved_step = step
        if len(self.val_ds) == 0:
            save_checkpoint(self.ckpt_dir / BEST, self.payload(step))

    def fit(self, loader: DataLoader[Any], t0: float, progress: Progress | None) -> None:
        """Steps ``start_step + 1 .. iterations``: train, log, validate and checkpoint on their periods."""
        cfg, dist = self.cfg, self.dist
        window_t, window_n = t0, 0
        self.model.train()
        for step, batch in enumerate(loader, start=self.start_step + 1):
            lr = learning_rate(step, cfg)
            window_n += self.step(step, batch, lr) * dist.world_size
            now = time.perf_counter()
            ips = window_n / max(now - window_t, 1e-9)
            if step % cfg.log_every == 0 or step == cfg.iterations:
                self.log_train(step, lr, ips, now - t0)
                window_t, window_n = now, 0
            if progress is not None and dist.main:
                progress(ProgressEvent("train", step, cfg.iterations, self.loss_v, lr, ips))
            if len(self.val_ds) > 0 and (step % cfg.val_every == 0 or step == cfg.iterations):
                self.validate(step, lr, ips, t0, progress)
            if dist.main and (step % cfg.checkpoint_every == 0 or step == cfg.iterations):
                self.save_last(step)

    def close(self) -> None:
        if self.metrics is not None:
            self.metrics.close()
        if self.tb is not None:
            self.tb.close()
        self.train_ds.close()
        self.val_ds.close()

    def result(self, manifest: Manifest, t0: float) -> TrainResult:
        """The outcome; rank 0 also writes ``train_result.json``."""
        dist = self.dist
        digests = [param_digest(self.model)]
        if dist.world_size > 1:
            gathered: list[Any] = [None] * dist.world_size
            torch.distributed.all_gather_object(gathered, digests[0])
            digests = [str(d) for d in gathered]
        result = TrainResult(self.run_dir, self.cfg.iterations, self.start_step, self.loss_v, self.best_score,
                             self.best_step, self.last_score, dist.world_size, self.losses, digests)
        if dist.main:
            atomic_write_json(self.run_dir / RESULT, {
                "steps": result.steps, "start_step": self.start_step, "last_loss": self.loss_v,
                "best_score": self.best_score, "best_step": self.best_step,
                "best_chosen_on": "val" if len(self.val_ds) else "last (empty val split)",
                "val_runs": manifest.splits.get("val", []), "last_score": self.last_score,
                "world_size": dist.world_size, "param_digests": digests,
                "elapsed_s": round(time.perf_counter() - t0, 3), "model_config": self.netcfg.model_dump(mode="json")})
        return result


def ground_warp_of(paths: list[Path], cfg: ResolvedTrainConfig) -> GroundWarp:
    """The ground warp of the train shards' calibration (ConfigError: image-plane target, or shards that differ)."""
    from costmap_data.label.dataset import open_labeled

    if cfg.target.value != "topdown":
        raise ConfigError("ground_warp is for the top-down target only", hint="set ground_warp: false")
    warps = set()
    for path in paths:
        with open_labeled(path) as shard:
            warps.add(GroundWarp.from_attrs(shard.attrs))
    if len(warps) != 1:
        raise ConfigError(f"the train shards record {len(warps)} different calibrations; ground_warp needs one",
                          hint="label every run with the same --camera and --extrinsics")
    return warps.pop()


def _train(data_dir: Path, run_dir: Path, cfg: ResolvedTrainConfig, resume: bool, progress: Progress | None,
           net: NetConfig | None, dist: DistInfo, device: torch.device) -> TrainResult:
    """Resume check -> data -> model and run files -> the step loop -> result."""
    manifest = read_manifest(data_dir)
    manifest.require_val()
    data_sha = sha256_file(manifest.path)
    ckpt, done = _check_resume(run_dir, cfg, resume, data_sha)
    if done and ckpt is not None:
        return TrainResult(run_dir, int(ckpt["step"]), int(ckpt["step"]), float("nan"), ckpt.get("best_score"),
                           ckpt.get("best_step"), None, dist.world_size, skipped=True)
    netcfg = NetConfig.model_validate(ckpt["model_config"]) if ckpt else (net or net_config(cfg.preset, cfg.target))
    data = _open_data(data_dir, cfg, netcfg, dist, manifest.path)
    if cfg.ground_warp and netcfg.ground is None:
        netcfg = netcfg.model_copy(update={"ground": ground_warp_of(data[0].paths, cfg)})
    verify_shards([*data[0].paths, *data[1].paths], TrainError)  # once per run: a corrupt shard stops it, named
    run = _Run(run_dir, cfg, netcfg, ckpt, data, data_sha, dist, device)
    loader = run.loader()
    t0 = time.perf_counter()
    try:
        run.fit(loader, t0, progress)
    finally:
        run.close()
    return run.result(manifest, t0)
