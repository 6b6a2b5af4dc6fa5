"""The training stage's typed configuration and its preset-dependent defaults."""

from __future__ import annotations

from enum import Enum

from pydantic import Field

from costmap_data.config import StageConfig
from costmap_data.train.models import Preset, Target


class Device(str, Enum):
    """Where to train: ``auto`` picks CUDA when available, else the CPU."""

    auto = "auto"
    cpu = "cpu"
    cuda = "cuda"


class Schedule(str, Enum):
    """Learning-rate schedule after the warm-up."""

    constant = "constant"
    cosine = "cosine"


PRESET_DEFAULTS: dict[Preset, dict[str, int]] = {
    Preset.paper: {"iterations": 100_000, "val_every": 2_000, "val_frames": 0},
    Preset.demo: {"iterations": 2_000, "val_every": 250, "val_frames": 500},
    Preset.tiny: {"iterations": 200, "val_every": 50, "val_frames": 0},
}
"""Iterations, validation period and validation frames (0: all) per preset (the paper: ~100,000 iterations)."""


class TrainConfig(StageConfig):
    """Configuration of ``costmap-data train`` (resolved copies are saved as ``RUN/config.json``)."""

    target: Target = Field(Target.topdown, description="which target to learn: topdown or imageplane")
    preset: Preset = Field(Preset.demo, description="network size: paper (GPU), demo (CPU minutes), tiny (tests)")
    iterations: int | None = Field(None, ge=1, description="optimiser steps in total (None: the preset's)")
    batch_size: int = Field(10, ge=1, description="frames per step and process (the paper: 10)")
    lr: float = Field(1e-3, gt=0, description="Adam learning rate (peak, after the warm-up)")
    schedule: Schedule = Field(Schedule.cosine, description="learning-rate schedule: constant or cosine")
    min_lr_ratio: float = Field(0.05, ge=0, le=1, description="cosine: final lr as a fraction of lr")
    warmup: int = Field(50, ge=0, description="steps of linear learning-rate warm-up")
    betas: tuple[float, float] = Field((0.9, 0.999), description="Adam betas")
    device: Device = Field(Device.auto, description="auto, cpu or cuda")
    workers: int = Field(2, ge=0, description="DataLoader worker processes per training process (0: in-process)")
    cache_mb: float = Field(1024.0, ge=0, description="decoded-frame cache per loading process in MB (0: off)")
    threads: int | None = Field(None, ge=1, description="torch CPU threads per process (None: on a CPU the "
                                "cores per process minus the loading workers, at least 1; on a GPU torch's default)")
    val_every: int | None = Field(None, ge=1, description="steps between validations (None: the preset's)")
    val_frames: int | None = Field(None, ge=0, description="val frames per validation, evenly spaced (0: all; "
                                   "None: the preset's)")
    checkpoint_every: int | None = Field(None, ge=1, description="steps between last.pt saves (None: val_every)")
    log_every: int = Field(10, ge=1, description="steps between metrics.csv / TensorBoard rows")
    seed: int = Field(0, description="seed of initialisation, data order and augmentation")
    wb_sigma: float = Field(0.05, ge=0, description="std of the per-channel white-balance gain (paper: ~N(1, s))")
    wb_clip: float = Field(0.1, ge=0, lt=1, description="gains are clipped to [1 - wb_clip, 1 + wb_clip]")
    tensorboard: bool = Field(True, description="write TensorBoard event files under RUN/tb")
    flip: float = Field(0.0, ge=0, le=1, description="probability of the mirror-image augmentation (image reflected "
                        "about the principal point, target mirrored; not in the paper; 0: off)")
    ground_warp: bool = Field(False, description="top-down only, not in the paper: resample the stem's features "
                              "onto the top-down grid through the labels' calibration (for unseen tracks)")

    def resolved(self) -> ResolvedTrainConfig:
        """A copy with every preset-dependent default filled in."""
        d = PRESET_DEFAULTS[self.preset]
        values = dict(self)
        for key in ("iterations", "val_every", "val_frames"):
            if values[key] is None:
                values[key] = d[key]
        if values["checkpoint_every"] is None:
            values["checkpoint_every"] = values["val_every"]
        return ResolvedTrainConfig(**values)


class ResolvedTrainConfig(TrainConfig):
    """A :class:`TrainConfig` whose preset-dependent fields are filled in (what a run actually uses)."""

    iterations: int = Field(ge=1, description="optimiser steps in total")
    val_every: int = Field(ge=1, description="steps between validations")
    val_frames: int = Field(ge=0, description="val frames per validation, evenly spaced (0: all)")
    checkpoint_every: int = Field(ge=1, description="steps between last.pt saves")

    def resolved(self) -> ResolvedTrainConfig:
        return self
