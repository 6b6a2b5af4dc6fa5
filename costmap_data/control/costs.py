"""Cost maps MPPI plans on, and the paper's running cost q(x) evaluated over whole batches of rollouts.

A cost-map sampler is any callable ``sampler(x, y) -> cost`` on tensors of the same shape, with ``x, y`` in the
frame of the rollout states (metres). Two are provided:

- :class:`MapCostSampler`: an AutoRally ``channel0`` raster in ``map`` (a :class:`costmap_data.track.CostMap`),
  bilinear between pixel centres ``(xmin + (c + 0.5) / ppm, ymin + (r + 0.5) / ppm)``. (AutoRally itself reads its
  texture with point filtering; bilinear gives MPPI a smoother signal and agrees at pixel centres.)
- :class:`BodyFrameCostSampler`: a network's 128 x 160 top-down map in the vehicle-centric grid of
  docs/ARCHITECTURE.md, taken at a pose ``(x0, y0, yaw0)`` in the rollouts' frame; rollout points are moved into
  that pose's body frame and looked up there. Points beside or beyond the map cost ``outside_value`` (1 = "no
  track"); points behind the bottom row (the vehicle) reuse the bottom row, because the back sample point of the
  car lies behind the vehicle.

Both are one ``grid_sample`` call on the raster padded with its outside value (no masks, no gathers).

Running cost (paper eq. 3, AutoRally's conventions where the paper is silent), for states ``(T, K, 7)``:
``q_t = w1 C_M + w2 (vx - vd)^2 + w3 discount^t I_crash + w4 (vy / max(|vx|, v_min))^2``. ``C_M`` is the mean
(AutoRally: ``(|C(front)| + |C(back)|) / 2``; or the max) of the track cost at the points ``track_point_offset``
ahead of and behind the centre of gravity along the heading. ``I_crash`` is 1 from the first step at which either
point's cost reaches ``crash_threshold``, |roll| exceeds ``max_roll``, |yaw rate| exceeds ``max_yaw_rate`` or the
slip angle exceeds ``max_slip_angle`` (AutoRally keeps the flag set for the rest of the rollout). ``t`` counts
from 1 for the first predicted state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from costmap_data.control.config import HorizonReduce, MPPIConfig, TrackCostReduce
from costmap_data.errors import ControlError


class CostMapSampler(Protocol):
    """Track cost at points ``(x, y)`` (m, the rollouts' frame); returns a tensor of the same shape."""

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor: ...


class _AffineGridLookup:
    """Bilinear lookup of a padded raster at pixel coordinates that are an affine function of ``(x, y)``.

    ``padded`` (Hp, Wp) already holds the values to use beyond the raster in its one-pixel frame; lookups beyond
    the frame repeat it (``grid_sample`` with border padding), so no masks are needed. ``pixel(x, y)`` maps a
    point (floats, m) to padded ``(row, col)``; it must be affine. ``max_row`` optionally clamps the row (used to
    continue the bottom row of a top-down map behind the vehicle).
    """

    def __init__(self, padded: torch.Tensor, pixel: Any, max_row: float | None = None) -> None:
        hp, wp = padded.shape
        self.image = padded[None, None].contiguous()

        def norm(x: float, y: float) -> tuple[float, float]:  # grid_sample's [-1, 1] (align_corners=False)
            row, col = pixel(x, y)
            return (2.0 * col + 1.0) / wp - 1.0, (2.0 * row + 1.0) / hp - 1.0

        o, ex, ey = norm(0.0, 0.0), norm(1.0, 0.0), norm(0.0, 1.0)
        dev = padded.device
        self.matrix = torch.tensor([[ex[0] - o[0], ex[1] - o[1]], [ey[0] - o[0], ey[1] - o[1]]],
                                   dtype=torch.float32, device=dev)
        self.offset = torch.tensor(o, dtype=torch.float32, device=dev)
        self.max_gy = None if max_row is None else (2.0 * max_row + 1.0) / hp - 1.0

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        points = torch.stack([x.reshape(-1), y.reshape(-1)], dim=1).to(self.matrix.dtype)
        grid = torch.addmm(self.offset, points, self.matrix)
        if self.max_gy is not None:
            grid[:, 1].clamp_(max=self.max_gy)
        out = torch.nn.functional.grid_sample(self.image, grid.view(1, 1, -1, 2), mode="bilinear",
                                              padding_mode="border", align_corners=False)
        return out.view(x.shape)


def _as_image(values: Any, device: torch.device | str, what: str) -> torch.Tensor:
    image = torch.as_tensor(np.asarray(values, dtype=np.float32) if not isinstance(values, torch.Tensor) else values)
    if image.ndim != 2 or min(image.shape) < 1:
        raise ControlError(f"{what} must be a 2-D raster, got shape {tuple(image.shape)}")
    if not torch.isfinite(image).all():
        raise ControlError(f"{what} holds non-finite values")
    return image.to(device=device, dtype=torch.float32).contiguous()


class MapCostSampler:
    """An AutoRally channel0 raster ``(H, W)`` in ``map``: rows along y from ``y_min``, columns along x.

    Beyond the raster the cost is ``outside_value`` (``None``: the edge pixels continue, as AutoRally's clamped
    texture does); within half a pixel outside the edge centres the value blends towards it.
    """

    def __init__(
        self,
        channel0: Any,
        x_min: float,
        y_min: float,
        pixels_per_meter: float,
        outside_value: float | None = 2.5,
        device: torch.device | str = "cpu",
    ) -> None:
        if not pixels_per_meter > 0:
            raise ControlError(f"pixels_per_meter must be > 0, got {pixels_per_meter}")
        self.image = _as_image(channel0, device, "cost map channel0")
        self.x_min, self.y_min, self.ppm = float(x_min), float(y_min), float(pixels_per_meter)
        self.outside_value = outside_value
        if outside_value is None:
            padded = torch.nn.functional.pad(self.image[None], (1, 1, 1, 1), mode="replicate")[0]
        else:
            padded = torch.nn.functional.pad(self.image, (1, 1, 1, 1), value=float(outside_value))
        ppm, x0, y0 = self.ppm, self.x_min, self.y_min
        self._lookup = _AffineGridLookup(padded, lambda x, y: ((y - y0) * ppm + 0.5, (x - x0) * ppm + 0.5))

    @classmethod
    def from_costmap(cls, costmap: Any, device: torch.device | str = "cpu") -> MapCostSampler:
        """From a :class:`costmap_data.track.CostMap` (``channel0``, ``x_bounds``, ``y_bounds``, ...)."""
        return cls(costmap.channel0, costmap.x_bounds[0], costmap.y_bounds[0], costmap.pixels_per_meter,
                   outside_value=getattr(costmap, "outside_value", 2.5), device=device)

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return self._lookup(x, y)


class BodyFrameCostSampler:
    """A top-down map ``(H, W)`` (rows forward, bottom row = vehicle) taken at pose ``(x0, y0, yaw0)``."""

    def __init__(
        self,
        image: Any,
        pose: tuple[float, float, float],
        resolution: float = 0.1,
        outside_value: float = 1.0,
        device: torch.device | str = "cpu",
    ) -> None:
        if not resolution > 0:
            raise ControlError(f"top-down resolution must be > 0, got {resolution}")
        self.image = _as_image(image, device, "top-down cost map")
        self.height, self.width = self.image.shape
        self.resolution = float(resolution)
        self.outside_value = float(outside_value)
        self.x0, self.y0, self.yaw0 = (float(v) for v in pose)
        # Frame of outside_value on the top, left and right; the bottom row repeated below (behind the car).
        padded = torch.nn.functional.pad(self.image, (1, 1, 1, 0), value=self.outside_value)
        padded = torch.cat([padded, padded[-1:]], dim=0)
        padded[-1, 0] = padded[-1, -1] = self.outside_value
        c, s, h, w, res = float(np.cos(self.yaw0)), float(np.sin(self.yaw0)), self.height, self.width, resolution

        def pixel(x: float, y: float) -> tuple[float, float]:
            dx, dy = x - self.x0, y - self.y0
            forward, left = c * dx + s * dy, -s * dx + c * dy
            return h - forward / res, (w + 1) / 2.0 - left / res  # padded row / col (+1 for the frame)

        self._lookup = _AffineGridLookup(padded, pixel, max_row=float(h))

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return self._lookup(x, y)


@dataclass
class RolloutCosts:
    """Per-rollout cost terms of one batch (each (K,) unless noted)."""

    total: torch.Tensor
    """S: the cost the weights are computed from (track + speed + crash + slip + control, reduced over t)."""
    track: torch.Tensor
    speed: torch.Tensor
    crash: torch.Tensor
    slip: torch.Tensor
    control: torch.Tensor
    crashed: torch.Tensor
    """(K,) bool: the rollout crashed at some step."""
    track_cost_max: torch.Tensor
    """(K,) the largest raw track cost C_M seen along the rollout (for diagnostics)."""


COST_CAP = 1e12
"""AutoRally replaces rollout costs above this (or NaN: a diverged rollout) by this value."""


def rollout_costs(
    states: torch.Tensor,
    controls: torch.Tensor,
    plan: torch.Tensor,
    std: torch.Tensor,
    cost_map: CostMapSampler,
    cfg: MPPIConfig,
) -> RolloutCosts:
    """Cost of every rollout: ``states`` (T, K, 7) reached with ``controls`` (T, K, 2) sampled around ``plan`` (T, 2)
    with exploration ``std`` (2,). Each term is reduced over the horizon by ``cfg.horizon_reduce`` (sum or mean).

    The control term is ``gamma * sum_t U_t' Sigma^-1 eps_t`` with ``eps = V - U`` the noise the rollouts really
    used (after clamping), as AutoRally's ``du * (u - du) / std^2``.
    """
    comp = states.movedim(-1, 0).contiguous()  # (7, T, K): contiguous per-component slabs
    px, py, yaw, roll, vx, vy, yaw_rate = comp.unbind(0)
    ox = torch.cos(yaw).mul_(cfg.track_point_offset)
    oy = torch.sin(yaw).mul_(cfg.track_point_offset)
    front = cost_map(px + ox, py + oy)
    back = cost_map(px - ox, py - oy)
    if cfg.track_reduce is TrackCostReduce.MEAN:
        c_m = front.abs().add_(back.abs()).mul_(0.5)
    else:
        c_m = torch.maximum(front, back)
    slip_ratio = vy / vx.abs().clamp_(min=cfg.slip_min_speed)
    crash_now = torch.maximum(front, back) >= cfg.crash_threshold
    crash_now |= roll.abs() > cfg.max_roll
    crash_now |= yaw_rate.abs() > cfg.max_yaw_rate
    crash_now |= slip_ratio.abs() > math.tan(min(cfg.max_slip_angle, 1.5707))  # |atan(r)| > a  <=>  |r| > tan a
    crashed = torch.cummax(crash_now.to(torch.uint8), dim=0).values  # sticky, as in AutoRally
    horizon = states.shape[0]
    scale = 1.0 / horizon if cfg.horizon_reduce is HorizonReduce.MEAN else 1.0
    discount = cfg.crash_discount ** torch.arange(1, horizon + 1, device=states.device, dtype=states.dtype)

    track = c_m.sum(0).mul_(cfg.track_weight * scale)
    speed = (vx - cfg.desired_speed).square_().sum(0).mul_(cfg.speed_weight * scale)
    crash = torch.mv(crashed.t().to(states.dtype), discount).mul_(cfg.crash_weight * scale)
    slip = slip_ratio.square_().sum(0).mul_(cfg.slip_weight * scale)
    if cfg.control_cost > 0.0:
        eps = controls - plan[:, None, :]
        control = torch.einsum("tc,tkc->k", plan / (std * std), eps).mul_(cfg.control_cost * scale)
    else:
        control = torch.zeros_like(track)
    total = track + speed + crash + slip + control
    total = torch.nan_to_num(total, nan=COST_CAP, posinf=COST_CAP).clamp_(max=COST_CAP)
    return RolloutCosts(total=total, track=track, speed=speed, crash=crash, slip=slip, control=control,
                        crashed=crashed[-1].bool(), track_cost_max=c_m.amax(0))
