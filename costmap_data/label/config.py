"""Configuration of the labelling stage."""

from __future__ import annotations

from enum import Enum

from pydantic import Field, model_validator

from costmap_data.config import StageConfig


class LabelMethod(str, Enum):
    """How the track is brought into the image."""

    homography = "homography"
    """The paper's flat-ground projection: map ground plane -> image through K [r1 r2 t], distortion exact."""


class ImageStorage(str, Enum):
    """Where a labelled frame's camera image lives."""

    reference = "reference"
    """In the run's raw shards (``DATA/raw/<run>``), found by ``frame_index``: nothing copied, the raw set's id is
    recorded and checked on read (a re-extracted run needs a re-label)."""
    copy = "copy"
    """A copy of the logged bytes in every labelled shard: the labelled folder alone is a training set."""


class SplitBy(str, Enum):
    """Unit of the train/val/test split: never one unit in two splits."""

    run = "run"
    day = "day"


class LabelConfig(StageConfig):
    """Everything that decides the labelled shards' content (saved resolved into every shard)."""

    method: LabelMethod = Field(LabelMethod.homography, description="projection method of the surveyed track")
    input_size: tuple[int, int] = Field((640, 512), description="network input size (width, height), pixels")
    output_size: tuple[int, int] = Field(
        (160, 128), description="image-plane target size (width, height); the paper's is input/4"
    )
    td_size: tuple[int, int] = Field((160, 128), description="top-down target size (width, height), pixels")
    td_resolution: float = Field(0.1, gt=0, description="top-down target resolution, metres per pixel")
    loss_band_px: int = Field(10, ge=0, description="loss mask: track pixels plus this band around them, px")
    images: ImageStorage = Field(
        ImageStorage.reference, description="camera images referenced in the raw shards, or copied into the labelled"
    )
    max_ground_range: float = Field(60.0, gt=0, description="ground points farther than this (m) count as unseen")
    split_by: SplitBy = Field(SplitBy.run, description="split unit: whole runs, or whole days of runs")
    test_fraction: float = Field(0.2, ge=0, lt=1, description="fraction of split units held out for test")
    val_fraction: float = Field(0.2, ge=0, lt=1, description="fraction of split units that choose the checkpoint")
    seed: int = Field(0, description="seed of the split assignment")
    min_overlap: float = Field(
        0.5, ge=0, le=1, description="refuse a run when fewer usable poses than this lie on the survey's map"
    )
    norm_max_frames: int = Field(
        256, gt=0, description="at most this many train frames (evenly spaced) for the mean/std statistics"
    )
    chunk_frames: int = Field(
        512, gt=0, description="frames per unit of parallel work; a long run's chunks label side by side"
    )
    max_shard_bytes: int = Field(256 << 20, gt=0, description="upper bound of one labelled shard file, bytes")
    workers: int = Field(0, ge=0, description="parallel processes across runs (0 = number of cores)")

    @model_validator(mode="after")
    def _check(self) -> LabelConfig:
        w, h = self.input_size
        ow, oh = self.output_size
        if min(w, h, ow, oh) <= 0 or ow > w or oh > h:
            raise ValueError(f"output_size {self.output_size} must be positive and no larger than {self.input_size}")
        if self.val_fraction + self.test_fraction >= 1:
            raise ValueError(f"val_fraction {self.val_fraction} + test_fraction {self.test_fraction} must be below 1")
        return self
