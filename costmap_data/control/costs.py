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

Running cost (paper eq. 3, AutoRally's conventions where the paper is silent), for states ``(T, K, 7)``:
``q_t = w1 C_M + w2 (vx - vd)^2 + w3 discount^t I_crash + w4 (vy / max(|vx|, v_min))^2`` where ``C_M`` is the mean
(or max) of the track cost at the points ``track_point_offset`` ahead of and behind the centre of gravity along
the heading, and ``I_crash`` is 1 from the first step at which either point's cost reaches ``crash_threshold``,
|roll| exceeds ``max_roll``, |yaw rate| exceeds ``max_yaw_rate`` or the slip angle exceeds ``max_slip_angle``
(AutoRally keeps the flag set for the rest of the rollout). ``t`` counts from 1 for the first predicted state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from costmap_data.control.config import MPPIConfig, TrackCostReduce
from costmap_data.errors import ControlError


class CostMapSampler(Protocol):
    """Track cost at points ``(x, y)`` (m, the rollouts' frame); returns a tensor of the same shape."""

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor: ...


def _bilinear(image: torch.Tensor, row: torch.Tensor, col: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Bilinear lookup of ``image`` (H, W) at fractional pixel ``(row, col)``; also returns an in-range mask.

    Indices are clamped to the image, so out-of-range points get the edge value (the caller decides what to do).
    """
    h, w = image.shape
    inside = (row >= -0.5) & (row <= h - 0.5) & (col >= -0.5) & (col <= w - 0.5)
    row = row.clamp(0.0, h - 1.0)
    col = col.clamp(0.0, w - 1.0)
    r0 = row.floor().clamp(max=h - 2 if h > 1 else 0)
    c0 = col.floor().clamp(max=w - 2 if w > 1 else 0)
    fr, fc = row - r0, col - c0
    r0i, c0i = r0.long(), c0.long()
    r1i = (r0i + 1).clamp(max=h - 1)
    c1i = (c0i + 1).clamp(max=w - 1)
    flat = image.reshape(-1)
    v00 = flat[r0i * w + c0i]
    v01 = flat[r0i * w + c1i]
    v10 = flat[r1i * w + c0i]
    v11 = flat[r1i * w + c1i]
    top = v00 + fc * (v01 - v00)
    bottom = v10 + fc * (v11 - v10)
    return top + fr * (bottom - top), inside


def _as_image(values: Any, device: torch.device | str, what: str) -> torch.Tensor:
    image = torch.as_tensor(np.asarray(values, dtype=np.float32) if not isinstance(values, torch.Tensor) else values)
    if image.ndim != 2 or min(image.shape) < 1:
        raise ControlError(f"{what} must be a 2-D raster, got shape {tuple(image.shape)}")
    if not torch.isfinite(image).all():
        raise ControlError(f"{what} holds non-finite values")
    return image.to(device=device, dtype=torch.float32).contiguous()


class MapCostSampler:
    """An AutoRally channel0 raster ``(H, W)`` in ``map``: rows along y from ``y_min``, columns along x."""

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

    @classmethod
    def from_costmap(cls, costmap: Any, device: torch.device | str = "cpu") -> MapCostSampler:
        """From a :class:`costmap_data.track.CostMap` (``channel0``, ``x_bounds``, ``y_bounds``, ...)."""
        return cls(costmap.channel0, costmap.x_bounds[0], costmap.y_bounds[0], costmap.pixels_per_meter,
                   outside_value=getattr(costmap, "outside_value", 2.5), device=device)

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        col = (x - self.x_min) * self.ppm - 0.5
        row = (y - self.y_min) * self.ppm - 0.5
        value, inside = _bilinear(self.image, row, col)
        if self.outside_value is None:
            return value
        return torch.where(inside, value, torch.full_like(value, self.outside_value))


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
        self._cos, self._sin = float(np.cos(self.yaw0)), float(np.sin(self.yaw0))

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        dx, dy = x - self.x0, y - self.y0
        forward = self._cos * dx + self._sin * dy
        left = -self._sin * dx + self._cos * dy
        row = (self.height - 1) - forward / self.resolution
        row = row.clamp(max=self.height - 1.0)  # behind the vehicle: reuse the bottom row
        col = (self.width - 1) / 2.0 - left / self.resolution
        value, inside = _bilinear(self.image, row, col)
        return torch.where(inside, value, torch.full_like(value, self.outside_value))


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


def running_costs(
    states: torch.Tensor, cost_map: CostMapSampler, cfg: MPPIConfig
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-step cost terms for ``states`` (T, K, 7): weighted track, speed, crash, slip (T, K), crash flags, C_M."""
    yaw, vx, vy = states[..., 2], states[..., 4], states[..., 5]
    ox = cfg.track_point_offset * torch.cos(yaw)
    oy = cfg.track_point_offset * torch.sin(yaw)
    px, py = states[..., 0], states[..., 1]
    front = cost_map(px + ox, py + oy)
    back = cost_map(px - ox, py - oy)
    if cfg.track_reduce is TrackCostReduce.MEAN:
        c_m = 0.5 * (front.abs() + back.abs())
    else:
        c_m = torch.maximum(front, back)
    slip_ratio = vy / vx.abs().clamp(min=cfg.slip_min_speed)
    crash_now = (
        (front >= cfg.crash_threshold)
        | (back >= cfg.crash_threshold)
        | (states[..., 3].abs() > cfg.max_roll)
        | (states[..., 6].abs() > cfg.max_yaw_rate)
        | (torch.atan(slip_ratio).abs() > cfg.max_slip_angle)
        | ~torch.isfinite(states).all(dim=-1)
    )
    crashed = torch.cummax(crash_now.to(torch.uint8), dim=0).values.bool()  # sticky, as in AutoRally
    horizon = states.shape[0]
    discount = cfg.crash_discount ** torch.arange(1, horizon + 1, device=states.device, dtype=states.dtype)
    track = cfg.track_weight * c_m
    speed = cfg.speed_weight * (vx - cfg.desired_speed) ** 2
    crash = cfg.crash_weight * discount[:, None] * crashed.to(states.dtype)
    slip = cfg.slip_weight * slip_ratio**2
    return track, speed, crash, slip, crashed, c_m
