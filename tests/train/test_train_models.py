"""Networks: shapes, receptive field (analytic vs. measured), FLOPs (analytic vs. FlopCounterMode), presets."""

from __future__ import annotations

import pytest
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from costmap_data.errors import ConfigError
from costmap_data.train.models import (
    GPU_FLOPS_750TI,
    PAPER_TOPDOWN_HZ,
    NetConfig,
    Preset,
    Target,
    build_model,
    count_flops,
    count_params,
    covers_input,
    describe,
    influence_1d,
    net_config,
    receptive_field,
)

ALL = [(p, t) for p in Preset for t in Target]


def _structural_copy(cfg: NetConfig) -> nn.Module:
    """The same layer geometry with 1-channel mean filters, no ReLU and average pooling (float32 suffices:

    the smallest gradient, ~9^-14, is far above float32's underflow); every input pixel inside an output pixel's
    receptive field then has a strictly positive gradient.
    """
    one = NetConfig(
        input_size=cfg.input_size,
        output_size=cfg.native_size,
        stem=tuple(tuple(1 for _ in g) for g in cfg.stem),
        width=1,
        dilations=cfg.dilations,
    )
    model = build_model(one)
    for name, module in list(model.features.named_children()):
        if isinstance(module, nn.ReLU):
            model.features._modules[name] = nn.Identity()
        elif isinstance(module, nn.MaxPool2d):
            model.features._modules[name] = nn.AvgPool2d(2)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.Conv2d):
                m.weight.fill_(1.0 / m.weight[0].numel())
                m.bias.zero_()  # type: ignore[union-attr]
    return model


def _influence(cfg: NetConfig, row: int, col: int) -> torch.Tensor:
    """(H_in, W_in) bool: input pixels with a non-zero gradient on native output pixel (row, col)."""
    model = _structural_copy(cfg)
    w, h = cfg.input_size
    x = torch.ones(1, 3, h, w, requires_grad=True)
    model(x)[0, 0, row, col].backward()
    assert x.grad is not None
    return x.grad[0].abs().sum(0) > 0


@pytest.mark.parametrize(("preset", "target"), ALL)
def test_output_shape_is_160x128_for_every_preset(preset: Preset, target: Target) -> None:
    cfg = net_config(preset, target)
    model = build_model(cfg).to("meta")  # shapes only, no arithmetic
    w, h = cfg.input_size
    with torch.no_grad():
        y = model(torch.zeros(1, 3, h, w, device="meta"))
    assert y.shape == (1, 1, 128, 160)
    assert cfg.native_size == (w // 4, h // 4)


RF_CASES = [(p, Target.topdown) for p in Preset] + [(Preset.paper, Target.imageplane)]


@pytest.mark.parametrize(("preset", "target"), RF_CASES)
def test_corner_pixel_receptive_field_covers_the_whole_input(preset: Preset, target: Target) -> None:
    cfg = net_config(preset, target)
    assert covers_input(cfg)
    nw, nh = cfg.native_size
    for row, col in [(0, 0), (nh - 1, nw - 1)]:  # opposite corners: the worst cases (see covers_input)
        seen = _influence(cfg, row, col)
        assert bool(seen.all()), f"{preset}/{target}: output ({row},{col}) misses {int((~seen).sum())} pixels"


def test_analytic_receptive_field_matches_measurement_on_a_shallow_net() -> None:
    # Small dilations: the window does not cover the input, so its measured extent must equal the formula.
    cfg = NetConfig(input_size=(256, 256), output_size=(64, 64), stem=((2,), (2,), (2,)), width=2,
                    dilations=(1, 1, 2, 2, 3, 1))
    size, jump = receptive_field(cfg)
    assert jump == 4
    assert not covers_input(cfg)
    seen = _influence(cfg, 32, 32)
    rows = torch.nonzero(seen.any(1)).flatten()
    cols = torch.nonzero(seen.any(0)).flatten()
    assert int(rows.max() - rows.min() + 1) == size
    assert int(cols.max() - cols.min() + 1) == size
    centre = 32 * jump + (jump - 1) / 2
    assert float(cols.min() + cols.max()) / 2 == pytest.approx(centre)
    assert bool(seen[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1].all())  # no holes


@pytest.mark.parametrize("dilations", [(1, 3, 9, 27, 54, 81), (2, 6, 12, 24, 48, 96), (1, 9, 9, 9, 9, 9)])
def test_exact_1d_influence_matches_autograd_including_corner_holes(dilations: tuple[int, ...]) -> None:
    # (1, 3, 9, ...) covers the middle but leaves holes at the corners (zero padding); (1, 9, ...) grids.
    cfg = NetConfig(input_size=(320, 256), output_size=(80, 64), stem=((2,), (2,), (2,)), width=2,
                    dilations=dilations)
    for row, col in [(0, 0), (63, 40), (31, 79)]:
        seen = _influence(cfg, row, col)
        expected = torch.outer(torch.tensor(influence_1d(cfg, 1, row)), torch.tensor(influence_1d(cfg, 0, col)))
        assert torch.equal(seen, expected)
    assert covers_input(cfg) == bool(_influence(cfg, 0, 0).all() and _influence(cfg, 63, 79).all())


def test_a_3k_series_misses_the_far_side_from_a_corner() -> None:
    cfg = NetConfig(input_size=(640, 512), stem=((1,), (1,), (1,)), width=1, dilations=(1, 3, 9, 27, 54, 81))
    assert not covers_input(cfg)
    assert not all(influence_1d(cfg, 0, 0))


@pytest.mark.parametrize(("preset", "target"), ALL)
def test_analytic_flops_and_params_match_torch(preset: Preset, target: Target) -> None:
    cfg = net_config(preset, target)
    model = build_model(cfg)
    assert count_params(cfg) == sum(p.numel() for p in model.parameters())
    w, h = cfg.input_size
    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():  # on the meta device: the counter sees every op's shapes, nothing is computed
        model.to("meta")(torch.zeros(1, 3, h, w, device="meta"))
    assert count_flops(cfg) == counter.get_total_flops()


def test_paper_topdown_reaches_40_hz_on_the_750ti_and_is_smaller_than_imageplane() -> None:
    td = describe("paper", "topdown")
    ip = describe("paper", "imageplane")
    assert td.hz_750ti >= PAPER_TOPDOWN_HZ
    assert td.hz_750ti == pytest.approx(GPU_FLOPS_750TI / td.flops)
    assert ip.flops > 2 * td.flops and ip.params > td.params
    assert td.input_size == (640, 512) and td.output_size == (160, 128)


def test_output_layer_is_linear_without_normalisation() -> None:
    model = build_model(net_config("tiny", "topdown"))
    with torch.no_grad():
        model.head.bias.fill_(-3.0)  # type: ignore[union-attr]
        y = model(torch.randn(2, 3, 64, 80))
    assert float(y.max()) < 0.0  # nothing squashes or clips the output


def test_bad_configs_are_rejected() -> None:
    with pytest.raises(ConfigError, match="unknown preset"):
        net_config("huge", "topdown")
    with pytest.raises(ValueError, match="divisible by 4"):
        NetConfig(input_size=(162, 128), stem=((4,), (4,), (4,)), width=4, dilations=(1,) * 6)
    with pytest.raises(ValueError, match="six"):
        NetConfig(input_size=(160, 128), stem=((4,), (4,), (4,)), width=4, dilations=(1, 2))
    with pytest.raises(ValueError, match="input"):
        build_model(net_config("tiny", "topdown"))(torch.zeros(1, 3, 32, 32))
