"""Cost maps MPPI plans on, and the paper's running cost q(x) evaluated over whole batches of rollouts.

A cost-map sampler is any callable ``sampler(x, y) -> cost`` on tensors of the same shape, with ``x, y`` in the
frame of the rollout states (metres). Two are provided:

- :class:`MapCostSampler`: an AutoRally ``channel0`` raster in ``map`` (a :class:`costmap_data.track.CostMap`),
  pixel ``(r, c)`` covering ``[xmin + c / ppm, xmin + (c + 1) / ppm) x [ymin + r / ppm, ...)``; every pixel known.
- :class:`BodyFrameCostSampler`: a network's 128 x 160 top-down map in the vehicle-centric grid of
  docs/ARCHITECTURE.md, taken at a pose ``(x0, y0, yaw0)`` in the rollouts' frame; rollout points are moved into
  that pose's body frame and looked up there. It carries a ``known`` mask (an image-plane map projected to the
  ground has not seen the rows under the car nor beyond the camera's field of view): unknown is not off-track.

Both read the nearest pixel (point filtering, as AutoRally's texture) of the raster padded with its outside value:
one affine transform, a clamp and an ``index_select`` per point (no masks, no interpolation).

Running cost (paper eq. 3, AutoRally's conventions where the paper is silent), for states ``(T, K, 7)``:
``q_t = w1 C_M + w2 (vx - vd)^2 + w3 discount^t I_crash + w4 (vy / max(|vx|, v_min))^2``. ``C_M`` is the mean
(AutoRally: ``(|C(front)| + |C(back)|) / 2``; or the max) of the track cost at the points ``track_point_offset``
ahead of and behind the centre of gravity along the heading. ``I_crash`` is 1 from the first step at which either
point's cost reaches ``crash_threshold`` on a pixel the map knows, |roll| exceeds ``max_roll``, |yaw rate|
exceeds ``max_yaw_rate`` or the slip angle exceeds ``max_slip_angle`` (AutoRally keeps the flag set for the rest
of the rollout). ``t`` counts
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
    """Track cost at points ``(x, y)`` (m, the rollouts' frame); returns a tensor of the same shape.

    A sampler may also offer ``sample_signed(x, y)``: the cost where the map's source has seen the pixel and
    minus the cost where it has not (costs are >= 0). :func:`rollout_costs` takes the magnitude as the track cost
    (AutoRally's ``|C|``) and crashes a rollout only on values >= ``crash_threshold``, so only seen pixels crash
    it, with one lookup per point. Plain callables are taken as knowing every point.
    """

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor: ...


class _GatherLookup:
    """Nearest-pixel lookup of a padded raster at pixel coordinates that are an affine function of ``(x, y)``.

    ``padded`` (Hp, Wp) already holds the values to use beyond the raster in its one-pixel frame; coordinates
    beyond the frame are clamped onto it, so no masks are needed. ``pixel(x, y)`` maps a point (floats, m) to
    padded ``(row, col)`` with pixel centres at integers; it must be affine. ``max_row`` optionally clamps the row
    (used to continue the bottom row of a top-down map behind the vehicle). ``known`` (Hp, Wp) bool marks the
    pixels the source has seen (diagnostics only: the hot path reads the signed raster, see
    :class:`BodyFrameCostSampler`).

    Point filtering, as AutoRally reads its cost texture: one affine transform, a clamp, an integer index and an
    ``index_select`` per point. It replaced a bilinear ``grid_sample`` that cost 5x more (BENCHMARKS.md, mppi).
    """

    def __init__(self, padded: torch.Tensor, pixel: Any, max_row: float | None = None,
                 known: torch.Tensor | None = None) -> None:
        hp, wp = padded.shape
        self.width = wp
        self.flat = padded.contiguous().view(-1)
        self.known = None if known is None else known.contiguous().view(-1)
        if padded.numel() >= 2**24:
            raise ControlError(f"cost raster too large for the float index: {tuple(padded.shape)}")
        o, ex, ey = pixel(0.0, 0.0), pixel(1.0, 0.0), pixel(0.0, 1.0)
        # row = r0 + rx x + ry y, col = c0 + cx x + cy y; +0.5 so that truncation picks the nearest centre.
        self.row = (o[0] + 0.5, ex[0] - o[0], ey[0] - o[0])
        self.col = (o[1] + 0.5, ex[1] - o[1], ey[1] - o[1])
        self.max_row = float(hp) - 0.5 if max_row is None else min(float(hp) - 0.5, max_row + 0.5)
        self.max_col = float(wp) - 0.5

    def index(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Flat index of the nearest padded pixel of every point (int32, the shape of ``x``)."""
        x = x.to(self.flat.dtype)
        y = y.to(self.flat.dtype)
        r0, rx, ry = self.row
        c0, cx, cy = self.col
        row = torch.mul(x, rx).add_(y, alpha=ry).add_(r0).clamp_(0.0, self.max_row).trunc_()
        col = torch.mul(x, cx).add_(y, alpha=cy).add_(c0).clamp_(0.0, self.max_col).trunc_()
        return row.mul_(self.width).add_(col).to(torch.int32)  # exact in float32 below 2^24 pixels

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        # index_select reads the same values as take, 2x faster on the CPU (0.49 vs 1.06 ms for 384k points).
        return self.flat.index_select(0, self.index(x, y).view(-1)).view(x.shape)

    def known_at(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Whether each point falls on a pixel the source has seen (bool, the shape of ``x``)."""
        if self.known is None:
            return torch.ones(x.shape, dtype=torch.bool, device=self.flat.device)
        return self.known.index_select(0, self.index(x, y).view(-1)).view(x.shape)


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
    texture does). A survey map knows every pixel, so every point can crash a rollout.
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
        self._lookup = _GatherLookup(padded, lambda x, y: ((y - y0) * ppm + 0.5, (x - x0) * ppm + 0.5))

    @classmethod
    def from_costmap(cls, costmap: Any, device: torch.device | str = "cpu") -> MapCostSampler:
        """From a :class:`costmap_data.track.CostMap` (``channel0``, ``x_bounds``, ``y_bounds``, ...)."""
        return cls(costmap.channel0, costmap.x_bounds[0], costmap.y_bounds[0], costmap.pixels_per_meter,
                   outside_value=getattr(costmap, "outside_value", 2.5), device=device)

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return self._lookup(x, y)

    def sample_signed(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """The raster's own values: a survey map knows every pixel (see :func:`rollout_costs`)."""
        return self._lookup(x, y)

    def known_at(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return self._lookup.known_at(x, y)


def extend_under_car(image: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Fill the unseen rows between the vehicle (bottom row) and each column's nearest seen pixel with that pixel.

    A forward camera first sees the ground some distance ahead of the car (0.8 m with the default rig), so the
    bottom rows of a projected image-plane map are unseen; the track cost under and just ahead of the car is taken
    to continue the nearest seen row (the track's cross-section changes little over one car length). Columns with
    no seen pixel and unseen pixels elsewhere are left as they are.
    """
    out = np.array(image, dtype=np.float32, copy=True)
    known = np.asarray(known, dtype=bool)
    h = known.shape[0]
    seen: np.ndarray = np.asarray(known.any(axis=0))
    # Lowest (largest row index) seen pixel of each column.
    lowest = h - 1 - np.argmax(known[::-1], axis=0)
    rows = np.arange(h)[:, None]
    below = (rows > lowest[None, :]) & seen[None, :]
    out[below] = np.broadcast_to(out[lowest, np.arange(known.shape[1])], out.shape)[below]
    return out


class BodyFrameCostSampler:
    """A top-down map ``(H, W)`` (rows forward, bottom row = vehicle) taken at pose ``(x0, y0, yaw0)``.

    ``known`` (H, W) bool: the pixels the map's source saw (None: all of them, as for a top-down network's map).
    Unknown is not off-track: an unseen pixel costs ``unknown_value`` in the track term but never crashes a
    rollout; rows under the car below each column's nearest seen pixel continue that pixel
    (:func:`extend_under_car`). Points beside or beyond the map are unknown too and cost ``outside_value``; points
    behind the bottom row (the car's back sample point lies behind the vehicle) reuse the bottom row, unknown.
    """

    def __init__(
        self,
        image: Any,
        pose: tuple[float, float, float],
        resolution: float = 0.1,
        outside_value: float = 1.0,
        device: torch.device | str = "cpu",
        known: Any | None = None,
        unknown_value: float = 1.0,
    ) -> None:
        if not resolution > 0:
            raise ControlError(f"top-down resolution must be > 0, got {resolution}")
        raster = np.asarray(image.cpu() if isinstance(image, torch.Tensor) else image, dtype=np.float32)
        seen = None
        if known is not None:
            seen = np.asarray(known.cpu() if isinstance(known, torch.Tensor) else known, dtype=bool)
            if seen.shape != raster.shape:
                raise ControlError(f"known mask shape {seen.shape} differs from the map's {raster.shape}")
            raster = extend_under_car(np.where(seen, np.maximum(raster, 0.0), np.float32(unknown_value)), seen)
        self.image = _as_image(raster, device, "top-down cost map")
        self.height, self.width = self.image.shape
        self.resolution = float(resolution)
        self.outside_value = float(outside_value)
        self.x0, self.y0, self.yaw0 = (float(v) for v in pose)
        # Frame of outside_value on the top, left and right; the bottom row repeated below (behind the car).
        # Everything but the seen pixels is stored negated (the signed raster of sample_signed).
        seen_t = torch.ones(self.image.shape, dtype=torch.bool) if seen is None else torch.from_numpy(seen)
        seen_p = torch.nn.functional.pad(seen_t, (1, 1, 1, 1), value=False).to(self.image.device)
        padded = torch.nn.functional.pad(self.image, (1, 1, 1, 0), value=self.outside_value)
        padded = torch.cat([padded, padded[-1:]], dim=0)
        padded[-1, 0] = padded[-1, -1] = self.outside_value
        self._magnitude = padded
        signed = torch.where(seen_p, padded.abs(), -padded.abs())
        c, s, h, w, res = float(np.cos(self.yaw0)), float(np.sin(self.yaw0)), self.height, self.width, resolution

        def pixel(x: float, y: float) -> tuple[float, float]:
            dx, dy = x - self.x0, y - self.y0
            forward, left = c * dx + s * dy, -s * dx + c * dy
            return h - forward / res, (w + 1) / 2.0 - left / res  # padded row / col (+1 for the frame)

        self._lookup = _GatherLookup(signed, pixel, max_row=float(h + 1), known=seen_p)

    def __call__(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return self._lookup(x, y).abs_()

    def sample_signed(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Cost on seen pixels, minus the cost elsewhere (see :class:`CostMapSampler`)."""
        return self._lookup(x, y)

    def known_at(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return self._lookup.known_at(x, y)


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
    comp = states.movedim(-1, 0).contiguous()  # (7, T, K): contiguous per-component slabs (free for rollouts)
    px, py, yaw, roll, vx, vy, yaw_rate = comp.unbind(0)
    ox = torch.cos(yaw).mul_(cfg.track_point_offset)
    oy = torch.sin(yaw).mul_(cfg.track_point_offset)
    # Front and back points in one lookup: (2, T, K).
    points_x = torch.stack([px + ox, px - ox])
    points_y = torch.stack([py + oy, py - oy])
    sample = getattr(cost_map, "sample_signed", cost_map)  # < 0: a pixel the map has not seen
    both = sample(points_x, points_y)
    front, back = both[0], both[1]
    if cfg.track_reduce is TrackCostReduce.mean:
        c_m = front.abs().add_(back.abs()).mul_(0.5)
    else:
        c_m = torch.maximum(front.abs(), back.abs())
    slip_ratio = vy / vx.abs().clamp_(min=cfg.slip_min_speed)
    off_track = both >= cfg.crash_threshold  # unknown (negative) is not off-track: only seen pixels crash
    crash_now = off_track[0] | off_track[1]
    crash_now |= roll.abs() > cfg.max_roll
    crash_now |= yaw_rate.abs() > cfg.max_yaw_rate
    crash_now |= slip_ratio.abs() > math.tan(min(cfg.max_slip_angle, 1.5707))  # |atan(r)| > a  <=>  |r| > tan a
    # Sticky flag, as AutoRally: from the first crashed step on. sum_{t >= first} discount^t is a suffix sum.
    horizon = states.shape[0]
    scale = 1.0 / horizon if cfg.horizon_reduce is HorizonReduce.mean else 1.0
    discount = cfg.crash_discount ** torch.arange(1, horizon + 1, device=states.device, dtype=torch.float64)
    suffix = torch.flip(torch.cumsum(torch.flip(discount, [0]), 0), [0]).to(states.dtype)
    crashed_any = crash_now.any(dim=0)
    first = crash_now.to(torch.uint8).argmax(dim=0)
    crash = torch.where(crashed_any, suffix[first], 0.0).mul_(cfg.crash_weight * scale)

    track = c_m.sum(0).mul_(cfg.track_weight * scale)
    speed = (vx - cfg.desired_speed).square_().sum(0).mul_(cfg.speed_weight * scale)
    slip = slip_ratio.square_().sum(0).mul_(cfg.slip_weight * scale)
    if cfg.control_cost > 0.0:
        eps = controls - plan[:, None, :]
        control = torch.einsum("tc,tkc->k", plan / (std * std), eps).mul_(cfg.control_cost * scale)
    else:
        control = torch.zeros_like(track)
    total = track + speed + crash + slip + control
    total = torch.nan_to_num(total, nan=COST_CAP, posinf=COST_CAP).clamp_(max=COST_CAP)
    return RolloutCosts(total=total, track=track, speed=speed, crash=crash, slip=slip, control=control,
                        crashed=crashed_any, track_cost_max=c_m.amax(0))
