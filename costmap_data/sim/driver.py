"""A human-like driver for the synthetic world: pure pursuit on a per-lap racing line plus a speed controller.

Each lap the driver draws a new line (how much it cuts the corners, a slow weave, and now and then a corner taken
wide) and a new speed (target speed and lateral-acceleration comfort limit), then follows that line with pure
pursuit and a PI speed controller with feed-forward, slowing before corners so the lateral acceleration stays
under the comfort limit. Steering and throttle go through first-order "hand" lags and the steering carries a small
Ornstein-Uhlenbeck tremor. Everything random comes from the ``rng`` given at construction, so a driver is
deterministic for a given seed and sequence of calls.

Geometry: the track's centreline (closed, counter-clockwise) is resampled at ``spacing_m`` and reversed for the
clockwise direction, so arc length ``s`` always increases in the direction of travel; lateral offsets ``d`` are
positive to the left of the direction of travel.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from costmap_data.config import StageConfig
from costmap_data.errors import ConfigError
from costmap_data.sim.vehicle import VehicleParams
from costmap_data.track.direction import Direction


class TrackLike(Protocol):
    """What the driver needs of :class:`costmap_data.track.Track`."""

    inner: np.ndarray
    outer: np.ndarray

    def centerline(self, spacing: float = ...) -> np.ndarray: ...


class DriverConfig(StageConfig):
    """How the simulated human drives. Speeds in m/s, accelerations in m/s², lengths in m, times in s."""

    spacing_m: float = Field(
        default=0.1, gt=0.0, le=1.0, description="Resampling step of the centreline and racing line."
    )
    lookahead_m: float = Field(default=1.0, gt=0.0, description="Pure-pursuit lookahead at standstill.")
    lookahead_per_speed_s: float = Field(default=0.22, ge=0.0, description="Extra lookahead per m/s of speed.")
    lat_accel_comfort: float = Field(default=4.5, gt=0.0, description="Mean lateral acceleration the driver accepts.")
    lat_accel_variation: float = Field(
        default=0.08, ge=0.0, le=0.5, description="Per-lap relative std of that limit."
    )
    decel_comfort: float = Field(
        default=3.5, gt=0.0, description="Braking deceleration used to plan slowing for corners."
    )
    speed_variation: float = Field(
        default=0.05, ge=0.0, le=0.3, description="Per-lap relative std of the target speed."
    )
    speed_kp: float = Field(default=0.5, ge=0.0, description="Throttle per m/s of speed error.")
    speed_ki: float = Field(default=0.25, ge=0.0, description="Throttle per m of integrated speed error.")
    throttle_per_speed: float = Field(
        default=0.045, ge=0.0, description="Feed-forward throttle per m/s of target speed."
    )
    speed_preview_s: float = Field(
        default=0.35, ge=0.0, description="How far ahead (in time) the target speed is read."
    )
    corner_cut: float = Field(
        default=0.45, ge=0.0, le=1.0, description="Mean share of free half-width used to cut corners."
    )
    corner_cut_std: float = Field(default=0.15, ge=0.0, description="Per-lap std of that share.")
    weave_m: float = Field(default=0.15, ge=0.0, description="Amplitude scale of the slow per-lap weave of the line.")
    wide_line_probability: float = Field(
        default=0.15, ge=0.0, le=1.0, description="Chance that a given corner is taken wide."
    )
    wide_line_share: float = Field(
        default=0.6, ge=0.0, le=1.0, description="Share of the outside half-width a wide line uses."
    )
    edge_margin_m: float = Field(default=0.5, ge=0.0, description="Closest the planned line comes to a boundary.")
    lap_blend_m: float = Field(
        default=8.0, gt=0.0, description="Distance over which one lap's line blends into the next."
    )
    steer_lag_s: float = Field(default=0.06, gt=0.0, description="Time constant of the steering hands.")
    throttle_lag_s: float = Field(default=0.12, gt=0.0, description="Time constant of the throttle foot.")
    steer_noise: float = Field(
        default=0.02, ge=0.0, description="Std of the steering tremor (normalised steering units)."
    )
    steer_noise_tau_s: float = Field(default=0.4, gt=0.0, description="Correlation time of the steering tremor.")
    start_speed: float = Field(default=1.0, ge=0.0, description="vx of the initial state.")


def _resample_closed(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a closed polyline (N, 2) at equal arc-length steps close to ``spacing``."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) > 1 and np.allclose(pts[0], pts[-1]):
        pts = pts[:-1]
    closed = np.vstack([pts, pts[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(round(s[-1] / spacing)), 8)
    t = np.arange(n) * (s[-1] / n)
    return np.column_stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])])


def _circular_smooth(values: np.ndarray, half_window: int) -> np.ndarray:
    if half_window < 1:
        return values
    kernel = np.hanning(2 * half_window + 3)[1:-1]
    kernel /= kernel.sum()
    padded = np.concatenate([values[-half_window:], values, values[:half_window]])
    return np.convolve(padded, kernel, mode="valid")


def _curvature(points: np.ndarray, k: int) -> np.ndarray:
    """Signed curvature (1/m, + = turning left) of a closed polyline from the circle through i-k, i, i+k."""
    a, b, c = np.roll(points, k, axis=0), points, np.roll(points, -k, axis=0)
    ab, bc, ac = b - a, c - b, c - a
    cross = ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0]
    denom = np.linalg.norm(ab, axis=1) * np.linalg.norm(bc, axis=1) * np.linalg.norm(ac, axis=1)
    return 2.0 * cross / np.maximum(denom, 1e-12)


def _densify(points: np.ndarray, spacing: float) -> np.ndarray:
    return _resample_closed(points, spacing)


class HumanDriver:
    """Drive one run around ``track`` in ``direction`` (:class:`Direction`, or its value) at about ``target_speed``
    m/s."""

    def __init__(
        self,
        track: TrackLike,
        direction: Direction | str,
        target_speed: float,
        rng: np.random.Generator,
        config: DriverConfig | None = None,
        vehicle: VehicleParams | None = None,
    ) -> None:
        try:
            direction = Direction(direction)
        except ValueError as err:
            raise ConfigError(f"driver direction must be 'ccw' or 'cw', got {direction!r}") from err
        if not (0.5 <= target_speed <= 15.0):
            raise ConfigError(f"driver target speed {target_speed} m/s is outside 0.5–15 m/s")
        self.cfg = config or DriverConfig()
        self.vehicle = vehicle or VehicleParams()
        self.direction = direction
        self.target_speed = float(target_speed)
        self.rng = rng
        cfg = self.cfg

        centre = _resample_closed(track.centerline(cfg.spacing_m), cfg.spacing_m)
        area2 = np.sum(centre[:, 0] * np.roll(centre[:, 1], -1) - np.roll(centre[:, 0], -1) * centre[:, 1])
        if area2 < 0:  # make it counter-clockwise whatever the track returned
            centre = centre[::-1].copy()
        if direction is Direction.cw:
            centre = centre[::-1].copy()
        self.centre = centre
        n = len(centre)
        self.n = n
        step = np.linalg.norm(np.diff(np.vstack([centre, centre[:1]]), axis=0), axis=1)
        self.ds = float(step.mean())
        self.length = float(step.sum())
        tangent = np.roll(centre, -1, axis=0) - np.roll(centre, 1, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        self.tangent = tangent
        self.normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])  # left of travel
        self.curvature = _circular_smooth(_curvature(centre, max(1, int(0.5 / self.ds))), int(3.0 / self.ds))
        self.width_left, self.width_right = self._half_widths(track)
        self._tree = cKDTree(centre)

        # Run state.
        self.lap = -1
        self._index = 0
        self._t_prev: float | None = None
        self._steer = 0.0
        self._throttle = 0.0
        self._noise = 0.0
        self._integral = 0.0
        self._prev_offset = np.zeros(n)
        self._offset = np.zeros(n)
        self._speed = np.zeros(n)
        self._new_lap()  # lap 0 blends in from the centreline, where the initial state is

    # --- geometry -------------------------------------------------------------------------------------------
    def _half_widths(self, track: TrackLike) -> tuple[np.ndarray, np.ndarray]:
        """Distance from each centreline point to the boundary on its left and on its right (m)."""
        widths = []
        signs = []
        for boundary in (track.inner, track.outer):
            dense = _densify(np.asarray(boundary, dtype=np.float64), 0.05)
            dist, idx = cKDTree(dense).query(self.centre)
            side = np.sum((dense[idx] - self.centre) * self.normal, axis=1)
            widths.append(dist)
            signs.append(np.sign(np.median(side)))
        if signs[0] == signs[1]:
            raise ConfigError("track boundaries do not lie on opposite sides of the centreline")
        left = widths[0] if signs[0] > 0 else widths[1]
        right = widths[1] if signs[0] > 0 else widths[0]
        return left, right

    def locate(self, xy: np.ndarray) -> tuple[int, float]:
        """Nearest centreline index and signed lateral offset (m, + left of travel) of map point ``xy``."""
        _, i = self._tree.query(xy)
        return int(i), float(np.dot(np.asarray(xy) - self.centre[i], self.normal[i]))

    # --- per-lap line and speed ---------------------------------------------------------------------------
    def _new_lap(self) -> None:
        cfg, rng = self.cfg, self.rng
        self.lap += 1
        n, ds = self.n, self.ds
        s = np.arange(n) * ds
        room_left = np.maximum(self.width_left - cfg.edge_margin_m, 0.0)
        room_right = np.maximum(self.width_right - cfg.edge_margin_m, 0.0)

        kappa_ref = 1.0 / 6.0
        shape = np.clip(self.curvature / kappa_ref, -1.0, 1.0)
        cut = float(np.clip(rng.normal(cfg.corner_cut, cfg.corner_cut_std), 0.0, 0.9))
        offset = cut * shape * np.where(shape > 0, room_left, room_right)

        for _ in range(3):  # slow weave: integer number of waves per lap so it is periodic
            waves = int(rng.integers(2, max(3, int(self.length / 12.0))))
            amp = cfg.weave_m * rng.uniform(0.3, 1.0)
            offset += amp * np.sin(2.0 * math.pi * waves * s / self.length + rng.uniform(0, 2 * math.pi))

        for start, end, sign in self._corners():  # occasional wide corners: swing to the outside and back
            if rng.random() < cfg.wide_line_probability:
                centre_i = (start + end) / 2.0 + 2.0 / ds
                half = (end - start) / 2.0 + 5.0 / ds
                dist = np.abs((np.arange(n) - centre_i + n / 2.0) % n - n / 2.0)
                bump = np.where(dist < half, 0.5 * (1.0 + np.cos(math.pi * dist / half)), 0.0)
                outside = room_right if sign > 0 else room_left
                offset += -sign * cfg.wide_line_share * rng.uniform(0.7, 1.0) * bump * outside

        offset = _circular_smooth(offset, int(1.0 / ds))
        self._prev_offset = self._offset
        self._offset = np.clip(offset, -room_right, room_left)

        line = self.centre + self._offset[:, None] * self.normal
        kappa = _circular_smooth(_curvature(line, max(1, int(0.5 / ds))), int(0.5 / ds))
        lat = cfg.lat_accel_comfort * max(0.5, 1.0 + cfg.lat_accel_variation * rng.normal())
        v_lap = self.target_speed * float(np.clip(1.0 + cfg.speed_variation * rng.normal(), 0.85, 1.12))
        speed = np.minimum(v_lap, np.sqrt(lat / np.maximum(np.abs(kappa), 1e-4)))
        for _ in range(2):  # backward pass around the loop: brake in time for every corner
            for i in range(n - 1, -1, -1):
                nxt = speed[(i + 1) % n]
                speed[i] = min(speed[i], math.sqrt(nxt * nxt + 2.0 * cfg.decel_comfort * ds))
        self._speed = speed

    def _corners(self) -> list[tuple[int, int, float]]:
        """Index ranges (start, end, turn sign) where the centreline curvature exceeds 1/12 m⁻¹."""
        turning = np.abs(self.curvature) > 1.0 / 12.0
        if turning.all() or not turning.any():
            return []
        shift = int(np.argmin(turning))  # start the scan on a straight so no corner straddles the seam
        rolled = np.roll(turning, -shift)
        out = []
        i = 0
        while i < self.n:
            if rolled[i]:
                j = i
                while j < self.n and rolled[j]:
                    j += 1
                start = (i + shift) % self.n
                sign = float(np.sign(self.curvature[(start + (j - i) // 2) % self.n]))
                out.append((start, start + (j - i), sign))
                i = j
            else:
                i += 1
        return out

    def _line_offset(self, i: int) -> float:
        blend = min(1.0, i * self.ds / self.cfg.lap_blend_m)
        blend = blend * blend * (3.0 - 2.0 * blend)
        return float((1.0 - blend) * self._prev_offset[i] + blend * self._offset[i])

    # --- public interface -----------------------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """State (7,) on the centreline at arc length 0, heading along the direction of travel, vx = start_speed."""
        yaw = math.atan2(self.tangent[0, 1], self.tangent[0, 0])
        x, y = self.centre[0]
        return np.array([x, y, yaw, 0.0, self.cfg.start_speed, 0.0, 0.0])

    def control(self, state: np.ndarray, t: float) -> np.ndarray:
        """Steering and throttle (2,) in AutoRally's normalised ranges for ``state`` (7,) at time ``t`` (s)."""
        cfg, veh = self.cfg, self.vehicle
        dt = 0.0 if self._t_prev is None else max(0.0, t - self._t_prev)
        self._t_prev = t
        x, y, yaw, vx = float(state[0]), float(state[1]), float(state[2]), float(state[4])

        # Progress: search a window ahead of the last index (never jumps across the track).
        window = np.arange(self._index - 20, self._index + int(3.0 / self.ds) + 20) % self.n
        d2 = np.sum((self.centre[window] - (x, y)) ** 2, axis=1)
        index = int(window[int(np.argmin(d2))])
        if index < self.n // 4 and self._index > 3 * self.n // 4:
            self._new_lap()
        self._index = index

        # Pure pursuit from the rear axle towards the line point one lookahead ahead.
        lookahead = cfg.lookahead_m + cfg.lookahead_per_speed_s * max(vx, 0.0)
        j = (index + int(round(lookahead / self.ds))) % self.n
        offset = self._line_offset(j) if j >= index else float(self._offset[j])
        target = self.centre[j] + offset * self.normal[j]
        rear = np.array([x - veh.lr * math.cos(yaw), y - veh.lr * math.sin(yaw)])
        dx, dy = target - rear
        ahead = math.cos(yaw) * dx + math.sin(yaw) * dy
        left = -math.sin(yaw) * dx + math.cos(yaw) * dy
        dist = max(math.hypot(ahead, left), 1e-3)
        delta = math.atan2(2.0 * veh.wheelbase * left, dist * dist)

        # Speed: PI + feed-forward on the planned speed a little ahead.
        k = (index + int(round(cfg.speed_preview_s * max(vx, 1.0) / self.ds))) % self.n
        v_ref = float(self._speed[k])
        if self.lap == 0 and index * self.ds < 3.0:
            v_ref = min(v_ref, max(vx, 2.0) + 1.0)  # gentle start
        err = v_ref - vx
        self._integral = float(np.clip(self._integral + err * dt, -0.4 / max(cfg.speed_ki, 1e-9), 2.0))
        throttle_cmd = cfg.throttle_per_speed * v_ref + cfg.speed_kp * err + cfg.speed_ki * self._integral
        if err < -0.6:  # clearly too fast: the foot goes to the brake
            throttle_cmd = min(throttle_cmd, cfg.speed_kp * (err + 0.6))

        # Hands and feet: tremor and first-order lags.
        if dt > 0.0:
            a = math.exp(-dt / cfg.steer_noise_tau_s)
            self._noise = a * self._noise + cfg.steer_noise * math.sqrt(1.0 - a * a) * float(self.rng.normal())
        steer_cmd = float(np.clip(delta / veh.max_steer_rad + self._noise, -1.0, 1.0))
        throttle_cmd = float(np.clip(throttle_cmd, -1.0, 1.0))
        if self._t_prev is not None and dt > 0.0:
            self._steer += (1.0 - math.exp(-dt / cfg.steer_lag_s)) * (steer_cmd - self._steer)
            self._throttle += (1.0 - math.exp(-dt / cfg.throttle_lag_s)) * (throttle_cmd - self._throttle)
        else:
            self._steer, self._throttle = steer_cmd, throttle_cmd
        return np.array([self._steer, self._throttle])

    @property
    def planned_line(self) -> np.ndarray:
        """This lap's planned line (K, 2) in ``map``."""
        return self.centre + self._offset[:, None] * self.normal

    @property
    def planned_speed(self) -> np.ndarray:
        """This lap's planned speed (K,) along the line (m/s)."""
        return self._speed.copy()
