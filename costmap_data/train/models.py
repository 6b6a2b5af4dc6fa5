"""The paper's fully convolutional cost-map networks, their presets, receptive fields and FLOP counts.

Structure (Drews et al. 2017, section 3.2): a stem of 3x3 convolutions with two 2x2 max-pooling steps takes the
``(B, 3, H_in, W_in)`` normalised BGR input down to ``(H_in/4, W_in/4)``; six dilated 3x3 convolutions follow, with
dilations chosen so that every output pixel's receptive field spans the whole input; a 1x1 convolution gives one
channel with **no output normalisation** (a linear final layer). Every hidden convolution is followed by a ReLU.

Both targets are compared at 160x128 (``output_size``). When the native output ``(W_in/4, H_in/4)`` is smaller
(the ``demo`` and ``tiny`` presets), the linear output is upsampled bilinearly inside the model
(``align_corners=False``), so every network maps ``(B, 3, H_in, W_in) -> (B, 1, 128, 160)`` and evaluation and
driving never see another size. Bilinear upsampling is linear, so the output is still un-normalised.
"""

from __future__ import annotations

import math
from enum import Enum

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator
from torch import nn

from costmap_data.errors import ConfigError
from costmap_data.train.ground import GroundWarp

GPU_FLOPS_750TI = 1.3e12
"""Peak single-precision rate of the vehicle's GTX 750 Ti (FLOP/s) used for the implied frame rates."""

PAPER_TOPDOWN_HZ = 40.0
"""The paper's top-down network runs at the camera's full 40 Hz on the GTX 750 Ti."""


class Target(str, Enum):
    """Which training target a network predicts."""

    topdown = "topdown"
    imageplane = "imageplane"


class Preset(str, Enum):
    """Network size presets: ``paper`` (640x512 input, for a GPU), ``demo`` (minutes on a CPU), ``tiny`` (tests)."""

    paper = "paper"
    demo = "demo"
    tiny = "tiny"


class NetConfig(BaseModel):
    """Everything needed to rebuild a network (stored in every checkpoint)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    input_size: tuple[int, int] = Field(description="network input (width, height) in pixels; divisible by 4")
    output_size: tuple[int, int] = Field(default=(160, 128), description="output (width, height) after upsampling")
    stem: tuple[tuple[int, ...], ...] = Field(
        description="channel widths of the 3x3 stem convolutions, in 3 groups separated by the 2 max-poolings"
    )
    width: int = Field(description="channels of the six dilated convolutions")
    dilations: tuple[int, ...] = Field(description="dilation of each of the six dilated 3x3 convolutions")
    output_bias: float = Field(default=0.5, description="initial bias of the linear output layer (mid-range cost)")
    ground: GroundWarp | None = Field(default=None, description="geometric top-down variant (not in the paper): "
                                      "the stem's features are resampled onto the top-down grid through this "
                                      "calibration before the dilated convolutions; None: the paper's network")

    @model_validator(mode="after")
    def _check(self) -> NetConfig:
        w, h = self.input_size
        if w <= 0 or h <= 0 or w % 4 or h % 4:
            raise ValueError(f"input_size {self.input_size} must be positive and divisible by 4")
        if len(self.stem) != 3 or any(len(g) == 0 for g in self.stem):
            raise ValueError("stem must have exactly 3 non-empty groups (two pooling steps between them)")
        if self.ground is not None and self.ground.td_size != self.output_size:
            raise ValueError(f"ground warp grid {self.ground.td_size} must equal output_size {self.output_size}")
        if len(self.dilations) != 6 or any(d < 1 for d in self.dilations):
            raise ValueError(f"dilations {self.dilations} must be six integers >= 1")
        nw, nh = w // 4, h // 4
        ow, oh = self.output_size
        if ow % nw or oh % nh or ow // nw != oh // nh:
            raise ValueError(
                f"output_size {self.output_size} must be the native {nw}x{nh} times one integer factor"
            )
        return self

    @property
    def native_size(self) -> tuple[int, int]:
        """(width, height) of the network's own output before upsampling: the input over 4."""
        return self.input_size[0] // 4, self.input_size[1] // 4

    @property
    def upsample(self) -> int:
        """Integer factor from the native output to ``output_size`` (1: no upsampling)."""
        return self.output_size[0] // self.native_size[0]


# Dilations: chosen (and checked by covers_input, which tests/train confirms by autograd) so that even a corner
# output pixel sees the whole input. At a corner every tap towards the border reads zero padding, so the reach must
# be built one-sidedly: each dilation at most about the reach of the layers after it plus the stem's window
# (6 output pixels here). A 3^k series (1, 3, 9, 27, 81) covers the middle but leaves holes at the corners.
PRESETS: dict[tuple[Preset, Target], NetConfig] = {
    (Preset.paper, Target.topdown): NetConfig(
        input_size=(640, 512), stem=((16, 16), (32, 32), (64,)), width=64, dilations=(2, 6, 12, 24, 48, 96)
    ),
    (Preset.paper, Target.imageplane): NetConfig(
        input_size=(640, 512), stem=((32, 32), (64, 64), (128, 128)), width=128,
        dilations=(2, 6, 12, 24, 48, 96),
    ),
    (Preset.demo, Target.topdown): NetConfig(
        input_size=(160, 128), stem=((16, 16), (32, 32), (48,)), width=48, dilations=(1, 2, 4, 8, 16, 16)
    ),
    (Preset.demo, Target.imageplane): NetConfig(
        input_size=(160, 128), stem=((16, 16), (32, 32), (48,)), width=48, dilations=(1, 2, 4, 8, 16, 16)
    ),
    (Preset.tiny, Target.topdown): NetConfig(
        input_size=(80, 64), stem=((8,), (12,), (16,)), width=16, dilations=(1, 2, 4, 4, 4, 8)
    ),
    (Preset.tiny, Target.imageplane): NetConfig(
        input_size=(80, 64), stem=((8,), (12,), (16,)), width=16, dilations=(1, 2, 4, 4, 4, 8)
    ),
}


def net_config(preset: Preset | str, target: Target | str) -> NetConfig:
    """The :class:`NetConfig` of a preset and target (raises :class:`ConfigError` for unknown names)."""
    try:
        key = (Preset(preset), Target(target))
    except ValueError as err:
        raise ConfigError(
            f"unknown preset/target {preset!r}/{target!r}",
            hint=f"presets: {', '.join(p.value for p in Preset)}; targets: {', '.join(t.value for t in Target)}",
        ) from err
    return PRESETS[key]


class CostmapNet(nn.Module):
    """Fully convolutional cost-map network: ``(B, 3, H_in, W_in)`` normalised BGR -> ``(B, 1, 128, 160)``."""

    ground_grid: torch.Tensor
    """(1, H/f, W/f, 2) grid_sample coordinates of the native top-down cells (ground variant only)."""
    ground_extra: torch.Tensor
    """(1, 3, H/f, W/f) seen flag and cell position channels (ground variant only)."""

    def __init__(self, cfg: NetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        cin = 3
        for gi, group in enumerate(cfg.stem):
            if gi > 0:
                layers.append(nn.MaxPool2d(2))
            for cout in group:
                layers += [nn.Conv2d(cin, cout, 3, padding=1), nn.ReLU(inplace=True)]
                cin = cout
        self._stem_layers = len(layers)
        if cfg.ground is not None:
            grid, seen = cfg.ground.sample_grid(cfg.upsample)
            self.register_buffer("ground_grid", torch.from_numpy(grid)[None], persistent=False)
            self.register_buffer("ground_extra", _ground_channels(cfg.ground, seen)[None], persistent=False)
            cin += GROUND_CHANNELS
        for d in cfg.dilations:
            layers += [nn.Conv2d(cin, cfg.width, 3, padding=d, dilation=d), nn.ReLU(inplace=True)]
            cin = cfg.width
        self.features = nn.Sequential(*layers)  # the stem, then the dilated context layers
        self.head = nn.Conv2d(cin, 1, 1)
        self._init()

    def _init(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                nn.init.zeros_(m.bias)  # type: ignore[arg-type]
        nn.init.normal_(self.head.weight, std=1e-3)
        nn.init.constant_(self.head.bias, self.cfg.output_bias)  # type: ignore[arg-type]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (B, 3, H_in, W_in) float32 normalised -> (B, 1, out_h, out_w) cost (linear, unclipped)."""
        w, h = self.cfg.input_size
        if x.ndim != 4 or x.shape[1] != 3 or x.shape[2] != h or x.shape[3] != w:
            raise ValueError(f"expected input (B, 3, {h}, {w}), got {tuple(x.shape)}")
        f = self.features[:self._stem_layers](x)  # the stem
        if self.cfg.ground is not None:
            f = nn.functional.grid_sample(f, self.ground_grid.expand(f.shape[0], -1, -1, -1), mode="bilinear",
                                          padding_mode="zeros", align_corners=False)
            f = torch.cat([f, self.ground_extra.expand(f.shape[0], -1, -1, -1)], dim=1)
        y = self.head(self.features[self._stem_layers:](f))  # the dilated context layers
        if self.cfg.upsample > 1:
            y = nn.functional.interpolate(y, scale_factor=self.cfg.upsample, mode="bilinear", align_corners=False)
        return y


GROUND_CHANNELS = 3
"""Channels the ground warp adds to the resampled features: seen (0/1), forward x / 10 m, left y / 10 m."""


def _ground_channels(ground: GroundWarp, seen: np.ndarray) -> torch.Tensor:
    """(3, H/f, W/f) float32: the seen flag and the cells' base_link ground position in tens of metres."""
    factor = ground.td_size[0] // seen.shape[1]
    pts = ground.native_points(factor)
    extra = np.stack([seen.astype(np.float64), pts[..., 0] / 10.0, pts[..., 1] / 10.0])
    return torch.from_numpy(extra.astype(np.float32))


def build_model(cfg: NetConfig) -> CostmapNet:
    """A freshly initialised network (seed torch's RNG first for a reproducible initialisation)."""
    return CostmapNet(cfg)


def _layers(cfg: NetConfig) -> list[tuple[str, int, int, int, int, int, int]]:
    """(kind, cin, cout, kernel, dilation, out_w, out_h) for each conv and pool, in order."""
    out: list[tuple[str, int, int, int, int, int, int]] = []
    w, h = cfg.input_size
    cin = 3
    for gi, group in enumerate(cfg.stem):
        if gi > 0:
            w, h = w // 2, h // 2
            out.append(("pool", cin, cin, 2, 1, w, h))
        for cout in group:
            out.append(("conv", cin, cout, 3, 1, w, h))
            cin = cout
    if cfg.ground is not None:
        cin += GROUND_CHANNELS
    for d in cfg.dilations:
        out.append(("conv", cin, cfg.width, 3, d, w, h))
        cin = cfg.width
    out.append(("conv", cin, 1, 1, 1, w, h))
    return out


def count_flops(cfg: NetConfig) -> int:
    """FLOPs of one frame's forward pass: 2 x the multiply-accumulates of every convolution.

    Biases, ReLUs, pooling and the bilinear upsampling are not counted (the convention of
    ``torch.utils.flop_counter.FlopCounterMode``, against which tests/train checks this number).
    """
    return sum(2 * ci * co * k * k * w * h for kind, ci, co, k, _d, w, h in _layers(cfg) if kind == "conv")


def count_params(cfg: NetConfig) -> int:
    """Number of trainable parameters (weights and biases)."""
    return sum(ci * co * k * k + co for kind, ci, co, k, _d, _w, _h in _layers(cfg) if kind == "conv")


def receptive_field(cfg: NetConfig) -> tuple[int, int]:
    """(size, jump) of one native output pixel's receptive field, in input pixels.

    ``size`` is the side of the square window of input pixels that can influence one output pixel (ignoring the
    image border), ``jump`` the input distance between neighbouring output pixels (4).
    """
    size, jump = 1, 1
    for kind, _ci, _co, k, d, _w, _h in _layers(cfg):
        if kind == "pool":
            size += (k - 1) * jump
            jump *= k
        else:
            size += (k - 1) * d * jump
    return size, jump


def influence_1d(cfg: NetConfig, axis: int, out_index: int) -> list[bool]:
    """Input positions along ``axis`` (0: x/width, 1: y/height) that can influence native output ``out_index``.

    Exact for this architecture, image borders included: every kernel tap and channel is connected, so the 2-D
    receptive field of an output pixel is the product of its two 1-D ones. A tap that falls into the zero
    padding carries nothing, which is why large dilations alone do not reach the far side from a corner.
    """
    sizes = [cfg.input_size[axis]]
    for kind, *_rest in _layers(cfg):
        sizes.append(sizes[-1] // 2 if kind == "pool" else sizes[-1])
    seen = [i == out_index for i in range(sizes[-1])]
    for li in range(len(_layers(cfg)) - 1, -1, -1):
        kind, _ci, _co, k, d, _w, _h = _layers(cfg)[li]
        n_in = sizes[li]
        if kind == "pool":
            seen = [seen[i // k] if i // k < len(seen) else False for i in range(n_in)]
        else:
            half = (k - 1) // 2 * d
            seen = [any(0 <= j < n_in and seen[j] for j in range(i - half, i + half + 1, d) if j < len(seen))
                    for i in range(n_in)]
    return seen


def covers_input(cfg: NetConfig) -> bool:
    """True when every native output pixel's receptive field spans the whole input, image borders included.

    The corner pixels are the worst case (their taps towards the border hit zero padding); checking output
    pixel 0 and the last one of each axis is enough because reach only grows towards the middle.
    """
    for axis in (0, 1):
        n_out = cfg.native_size[axis]
        for out_index in (0, n_out - 1):
            if not all(influence_1d(cfg, axis, out_index)):
                return False
    return True


class Description(BaseModel):
    """Size and speed of one preset's network, as ``costmap-data train --describe`` prints it."""

    preset: str
    target: str
    input_size: tuple[int, int]
    native_size: tuple[int, int]
    output_size: tuple[int, int]
    params: int
    flops: int
    receptive_field: int
    covers_input: bool
    hz_750ti: float = Field(description="implied frames/s at 1.3 TFLOP/s (the GTX 750 Ti's peak)")


def describe(preset: Preset | str, target: Target | str) -> Description:
    """Parameters, FLOPs per frame and implied GTX 750 Ti frame rate of a preset's network."""
    cfg = net_config(preset, target)
    flops = count_flops(cfg)
    size, _jump = receptive_field(cfg)
    return Description(
        preset=Preset(preset).value,
        target=Target(target).value,
        input_size=cfg.input_size,
        native_size=cfg.native_size,
        output_size=cfg.output_size,
        params=count_params(cfg),
        flops=flops,
        receptive_field=size,
        covers_input=covers_input(cfg),
        hz_750ti=GPU_FLOPS_750TI / flops if flops else math.inf,
    )
