"""MPPI: closed loop on a corridor, the weighted update against a float64 reference, the crash term."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from costmap_data.config import build_config
from costmap_data.control.config import MPPIConfig
from costmap_data.control.costs import MapCostSampler
from costmap_data.control.dynamics import BicycleDynamics
from costmap_data.control.mppi import MPPI
from costmap_data.errors import ConfigError, ControlError
from costmap_data.sim.vehicle import step

HALF_WIDTH = 1.25


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def corridor(ppm: float = 10.0) -> MapCostSampler:
    """A straight track along +x, 2.5 m wide: channel0 = |y| / 1.25 (0 centre, 1 boundary), capped at 2.5."""
    xs = np.arange(-10.0, 100.0, 1.0 / ppm)
    ys = np.arange(-6.0, 6.0, 1.0 / ppm) + 0.5 / ppm  # pixel centres
    values = np.minimum(np.abs(ys) / HALF_WIDTH, 2.5)[:, None] * np.ones((1, len(xs)))
    return MapCostSampler(values.astype(np.float32), -10.0, -6.0, ppm)


def test_corridor_converges_to_the_centre_and_the_set_speed():
    cfg = MPPIConfig(rollouts=160, horizon=30, desired_speed=5.0, seed=3)
    mppi = MPPI(cfg, BicycleDynamics())
    cost_map = corridor()
    s = np.array([0.0, 0.7, 0.15, 0.0, 4.3, 0.0, 0.0])
    worst = 0.0
    for _ in range(120):  # 2.4 s at 50 Hz; the simulator runs at 200 Hz between commands
        u = mppi.command(s, cost_map)
        assert cfg.steering_min <= u[0] <= cfg.steering_max and cfg.throttle_min <= u[1] <= cfg.throttle_max
        for _ in range(4):
            s = step(s, u, None, 0.005)
        worst = max(worst, abs(s[1]))
    assert worst < HALF_WIDTH - 0.2  # never near the boundary
    assert abs(s[1]) < 0.25 and abs(s[2]) < 0.1
    assert s[4] == pytest.approx(5.0, abs=0.3)
    assert mppi.last_weights is not None and mppi.last_weights.sum().item() == pytest.approx(1.0, abs=1e-5)


def _reference_update(state, plan, noise, cfg: MPPIConfig, cost_fn):
    """Float64 numpy MPPI iteration written from the paper and AutoRally, independent of the torch code."""
    std = np.array([cfg.steering_std, cfg.throttle_std])
    lo = np.array([cfg.steering_min, cfg.throttle_min])
    hi = np.array([cfg.steering_max, cfg.throttle_max])
    T, K, _ = noise.shape
    eps = noise * std
    v = plan[:, None, :] + eps
    v[:, 0] = plan
    nz = int(cfg.zero_mean_fraction * K)
    v[:, K - nz :] = eps[:, K - nz :]
    v = np.clip(v, lo, hi)
    s = np.tile(state, (K, 1))
    costs = np.zeros(K)
    crashed = np.zeros(K, dtype=bool)
    for t in range(T):
        s = step(s, v[t], None, cfg.dt)
        ox, oy = cfg.track_point_offset * np.cos(s[:, 2]), cfg.track_point_offset * np.sin(s[:, 2])
        front, back = cost_fn(s[:, 0] + ox, s[:, 1] + oy), cost_fn(s[:, 0] - ox, s[:, 1] - oy)
        ratio = s[:, 5] / np.maximum(np.abs(s[:, 4]), cfg.slip_min_speed)
        crashed |= (front >= cfg.crash_threshold) | (back >= cfg.crash_threshold)
        crashed |= (np.abs(s[:, 3]) > cfg.max_roll) | (np.abs(s[:, 6]) > cfg.max_yaw_rate)
        crashed |= np.abs(np.arctan(ratio)) > cfg.max_slip_angle
        q = (cfg.track_weight * 0.5 * (np.abs(front) + np.abs(back))
             + cfg.speed_weight * (s[:, 4] - cfg.desired_speed) ** 2
             + cfg.crash_weight * cfg.crash_discount ** (t + 1) * crashed
             + cfg.slip_weight * ratio**2
             + cfg.control_cost * np.sum(plan[t] * (v[t] - plan[t]) / std**2, axis=1))
        costs += q  # the paper's S = sum_t q (the default horizon_reduce)
    w = np.exp(-(costs - costs.min()) / cfg.temperature)
    w /= w.sum()
    return np.einsum("k,tkc->tc", w, v), w, costs, crashed


def test_weighted_update_matches_float64_reference():
    cfg = MPPIConfig(rollouts=64, horizon=15, smooth=False, control_cost=0.5, zero_mean_fraction=0.05,
                     desired_speed=6.0)
    rng = np.random.default_rng(7)
    noise = rng.standard_normal((cfg.horizon, cfg.rollouts, 2))
    plan = np.column_stack([0.3 * np.sin(np.linspace(0, 3, cfg.horizon)), np.linspace(0.2, 0.5, cfg.horizon)])
    state = np.array([1.0, 0.2, 0.3, 0.0, 5.0, 0.1, 0.3])

    def cost_np(x, y):
        return (y / HALF_WIDTH) ** 2 + 0.01 * x

    def cost_torch(x, y):
        return (y / HALF_WIDTH) ** 2 + 0.01 * x

    ref_plan, ref_w, ref_costs, ref_crashed = _reference_update(state, plan, noise, cfg, cost_np)
    assert 0 < ref_crashed.sum() < cfg.rollouts  # the case exercises the crash term on some rollouts

    mppi = MPPI(cfg, BicycleDynamics())
    mppi.plan.copy_(torch.tensor(plan, dtype=torch.float32))
    got = mppi.optimise(state, cost_torch, noise=torch.tensor(noise, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(mppi.last_costs.total.numpy(), ref_costs, rtol=1e-4, atol=1e-3)
    np.testing.assert_array_equal(mppi.last_costs.crashed.numpy(), ref_crashed)
    np.testing.assert_allclose(mppi.last_weights.numpy(), ref_w, atol=1e-5)
    np.testing.assert_allclose(got, ref_plan, atol=1e-4)

    # command() executes the first step and shifts the plan (last step repeated, or AutoRally's init control).
    for fill, tail in (("last", ref_plan[-1]), ("init", [cfg.init_steering, cfg.init_throttle])):
        mppi.cfg.shift_fill = fill
        mppi.plan.copy_(torch.tensor(plan, dtype=torch.float32))
        u0 = mppi.command(state, cost_torch, noise=torch.tensor(noise, dtype=torch.float32))
        np.testing.assert_allclose(u0, ref_plan[0], atol=1e-4)
        np.testing.assert_allclose(mppi.plan[:-1].numpy(), ref_plan[1:], atol=1e-4)
        np.testing.assert_allclose(mppi.plan[-1].numpy(), tail, atol=1e-4)


def test_rollout_leaving_the_track_pays_the_discounted_crash_term():
    cfg = MPPIConfig(rollouts=2, horizon=40, smooth=False, zero_mean_fraction=0.0)
    mppi = MPPI(cfg, BicycleDynamics())
    state = torch.tensor([0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    controls = torch.zeros((cfg.horizon, 2, 2))
    controls[:, :, 1] = 0.2
    controls[:, 1, 0] = 0.9  # rollout 1 turns hard left off the corridor, rollout 0 goes straight
    states = mppi.rollout(state, controls)
    costs = mppi.evaluate(states, controls, corridor())
    assert not costs.crashed[0] and costs.crashed[1]
    assert costs.crash[0].item() == 0.0
    # Crash from the first step at which the front or back point reaches the threshold, discounted 0.9^t.
    ys = states[:, 1, 1].numpy()
    yaw = states[:, 1, 2].numpy()
    front_cost = np.abs(ys + 0.5 * np.sin(yaw)) / HALF_WIDTH
    first = int(np.argmax(front_cost >= cfg.crash_threshold))
    expected = cfg.crash_weight * sum(0.9 ** (t + 1) for t in range(first, cfg.horizon))
    assert costs.crash[1].item() == pytest.approx(expected, rel=2e-2)
    parts = costs.track + costs.speed + costs.crash + costs.slip + costs.control
    torch.testing.assert_close(costs.total, parts)
    assert costs.total[1] > costs.total[0] + 1000.0
    assert costs.track_cost_max[1] > 1.0 > costs.track_cost_max[0]


def test_config_loads_from_yaml_with_overrides(tmp_path):
    path = tmp_path / "mppi.yaml"
    path.write_text("rollouts: 512\nhorizon: 60\ndesired_speed: 7.5\ntrack_reduce: max\n")
    cfg = build_config(MPPIConfig, path, temperature=2.0)
    assert (cfg.rollouts, cfg.horizon, cfg.desired_speed, cfg.temperature) == (512, 60, 7.5, 2.0)
    assert cfg.track_reduce.value == "max"
    toml = tmp_path / "mppi.toml"
    toml.write_text('horizon_reduce = "mean"\nsteering_std = 0.2\n')
    cfg = build_config(MPPIConfig, toml)
    assert cfg.horizon_reduce.value == "mean" and cfg.steering_std == 0.2
    default = MPPIConfig()
    assert (default.dt, default.horizon, default.rollouts) == (0.02, 75, 1920)  # the paper's 1.5 s
    assert (default.track_weight, default.speed_weight, default.crash_weight, default.slip_weight) == (
        100.0, 4.25, 10000.0, 1.75)
    assert default.temperature == pytest.approx(1 / 0.15)
    path.write_text("throttle_min: 0.7\n")
    with pytest.raises(ConfigError, match="throttle_min"):
        build_config(MPPIConfig, path)
    path.write_text("rolouts: 5\n")
    with pytest.raises(ConfigError, match="rolouts"):
        build_config(MPPIConfig, path)


def test_smoothing_matches_autorally_filter_and_respects_limits():
    cfg = MPPIConfig(rollouts=4, horizon=8)
    mppi = MPPI(cfg, BicycleDynamics())
    plan = np.array([[0.0, 0.65]] * 4 + [[0.5, 0.0]] * 4, dtype=np.float32)
    mppi.plan.copy_(torch.tensor(plan))
    mppi.history.copy_(torch.tensor([[0.1, 0.2], [0.2, 0.4]]))
    padded = np.vstack([[[0.1, 0.2], [0.2, 0.4]], plan, plan[-1:], plan[-1:]])
    taps = np.array([-3, 12, 17, 12, -3]) / 35.0
    expected = np.stack([taps @ padded[i : i + 5] for i in range(8)])
    expected = np.clip(expected, [cfg.steering_min, cfg.throttle_min], [cfg.steering_max, cfg.throttle_max])
    mppi.smooth()
    np.testing.assert_allclose(mppi.plan.numpy(), expected, atol=1e-6)
    assert mppi.plan[:, 1].max().item() <= cfg.throttle_max  # the overshoot above 0.65 is clamped


def test_same_seed_same_controls_and_reset_restarts():
    cost_map = corridor()
    state = np.array([0.0, 0.3, 0.05, 0.0, 5.0, 0.0, 0.0])
    runs = []
    for seed in (1, 1, 2):
        mppi = MPPI(MPPIConfig(rollouts=32, horizon=10, seed=seed), BicycleDynamics())
        runs.append(np.array([mppi.command(state, cost_map) for _ in range(3)]))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0] - runs[2]).max() > 1e-4
    mppi.reset()
    assert torch.all(mppi.plan == mppi.init_u) and mppi.last_costs is None


def test_bad_state_and_noise_are_clear_errors():
    mppi = MPPI(MPPIConfig(rollouts=8, horizon=5), BicycleDynamics())
    with pytest.raises(ControlError, match="7 values"):
        mppi.command(np.zeros(6), corridor())
    with pytest.raises(ControlError, match="not finite"):
        mppi.command(np.full(7, np.nan), corridor())
    with pytest.raises(ControlError, match="noise must have shape"):
        mppi.command(np.zeros(7), corridor(), noise=torch.zeros(5, 8, 3))
