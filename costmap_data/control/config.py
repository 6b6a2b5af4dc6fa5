"""MPPI's typed configuration: the paper's cost weights and AutoRally's sampling defaults.

Load from YAML/TOML/JSON with ``costmap_data.config.build_config(MPPIConfig, path, **overrides)``.
"""

from __future__ import annotations

from enum import Enum

from pydantic import Field, model_validator

from costmap_data.config import StageConfig


class TrackCostReduce(str, Enum):
    """How the track cost of the two points sampled along the heading becomes one value."""

    mean = "mean"  # AutoRally: (|C(front)| + |C(back)|) / 2; crash if either point reaches the threshold
    max = "max"


class HorizonReduce(str, Enum):
    """How the running costs of one rollout become its cost S."""

    sum = "sum"  # the paper's C = sum_t q(x_t)
    mean = "mean"  # AutoRally's running average over the horizon (with lambda = 1/0.15 it barely selects here)


class ShiftFill(str, Enum):
    """What fills the last plan step after the plan is shifted (warm start)."""

    init = "init"  # AutoRally: (init_steering, init_throttle)
    last = "last"  # repeat the previous last step (no pull of the throttle towards init_throttle)


class MPPIConfig(StageConfig):
    """Model predictive path integral control (paper eq. 1-2; AutoRally's defaults)."""

    dt: float = Field(default=0.02, gt=0.0, le=0.2, description="Rollout time step (s); AutoRally plans at 50 Hz.")
    horizon: int = Field(default=75, ge=2, le=2000,
                         description="Rollout length in steps (T); 75 x 0.02 s = 1.5 s as the paper (AutoRally: 100).")
    rollouts: int = Field(
        default=1920, ge=2, le=1_000_000, description="Sampled control sequences per iteration (K)."
    )
    iterations: int = Field(default=1, ge=1, le=20, description="Optimisation iterations per command.")
    steering_std: float = Field(default=0.275, gt=0.0, description="Exploration std of the normalised steering.")
    throttle_std: float = Field(default=0.3, gt=0.0, description="Exploration std of the normalised throttle.")
    steering_min: float = Field(default=-0.99, ge=-1.0, le=1.0, description="Lowest steering a rollout may use.")
    steering_max: float = Field(default=0.99, ge=-1.0, le=1.0, description="Highest steering a rollout may use.")
    throttle_min: float = Field(
        default=-0.99, ge=-1.0, le=1.0, description="Lowest throttle (full brake) a rollout may use."
    )
    throttle_max: float = Field(default=0.65, ge=-1.0, le=1.0, description="Highest throttle a rollout may use.")
    init_steering: float = Field(
        default=0.0, ge=-1.0, le=1.0, description="Steering of a fresh or newly appended plan step."
    )
    init_throttle: float = Field(
        default=0.0, ge=-1.0, le=1.0, description="Throttle of a fresh or newly appended plan step."
    )
    shift_fill: ShiftFill = Field(
        default=ShiftFill.last, description="What fills the plan's last step after a shift."
    )
    temperature: float = Field(
        default=1.0 / 0.15,
        gt=0.0,
        description="lambda: weights = exp(-(S - S_min) / lambda); AutoRally's 'gamma' 0.15 is 1 / lambda.",
    )
    control_cost: float = Field(
        default=0.0,
        ge=0.0,
        description="gamma: weight of sum_t u_t' Sigma^-1 eps_t (AutoRally's steering/throttle_coeff).",
    )
    track_weight: float = Field(default=100.0, ge=0.0, description="w1: weight of the track cost C_M.")
    speed_weight: float = Field(default=4.25, ge=0.0, description="w2: weight of (vx - desired_speed)^2.")
    crash_weight: float = Field(default=10000.0, ge=0.0, description="w3: weight of the discounted crash indicator.")
    slip_weight: float = Field(default=1.75, ge=0.0, description="w4: weight of (vy / vx)^2.")
    desired_speed: float = Field(default=6.0, ge=0.0, le=30.0, description="Target forward speed v_x^d (m/s).")
    crash_threshold: float = Field(
        default=0.65, gt=0.0, description="Track cost at or above which a rollout has crashed."
    )
    max_roll: float = Field(
        default=1.57, gt=0.0, description="|roll| (rad) above which a rollout has crashed (AutoRally)."
    )
    max_yaw_rate: float = Field(
        default=4.0, gt=0.0, description="|heading rate| (rad/s) above which a rollout has crashed."
    )
    max_slip_angle: float = Field(
        default=1.25, gt=0.0, description="|atan(vy / |vx|)| (rad) above which a rollout has crashed (AutoRally)."
    )
    crash_discount: float = Field(default=0.9, gt=0.0, le=1.0, description="Crash term weight decays as discount^t.")
    track_point_offset: float = Field(
        default=0.5,
        ge=0.0,
        description="Track cost is sampled at +-this distance (m) along the heading (front/back).",
    )
    track_reduce: TrackCostReduce = Field(
        default=TrackCostReduce.mean, description="Combine the front and back samples."
    )
    horizon_reduce: HorizonReduce = Field(default=HorizonReduce.sum, description="Combine running costs into S.")
    slip_min_speed: float = Field(default=0.5, gt=0.0, description="|vx| floor (m/s) in the slip term vy / vx.")
    zero_mean_fraction: float = Field(
        default=0.01,
        ge=0.0,
        lt=1.0,
        description="Share of rollouts sampled around zero instead of the plan (AutoRally: 1%).",
    )
    smooth: bool = Field(
        default=True, description="Savitzky-Golay smoothing of the plan after each update (AutoRally)."
    )
    seed: int = Field(default=0, ge=0, description="Seed of the exploration noise.")
    compile: bool = Field(
        default=False, description="torch.compile the bicycle step when MPPI builds its own dynamics (~3x, ~20 s once)."
    )
    threads: int | None = Field(
        default=1,
        ge=1,
        le=256,
        description="torch CPU threads while MPPI runs (1 avoids OpenMP stalls on a busy CPU; null: leave as is).",
    )

    @model_validator(mode="after")
    def _limits_ordered(self) -> MPPIConfig:
        if not self.steering_min < self.steering_max:
            raise ValueError(f"steering_min {self.steering_min} must be below steering_max {self.steering_max}")
        if not self.throttle_min < self.throttle_max:
            raise ValueError(f"throttle_min {self.throttle_min} must be below throttle_max {self.throttle_max}")
        return self
