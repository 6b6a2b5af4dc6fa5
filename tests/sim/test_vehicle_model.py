"""The bicycle model: limits that matter for the paper's world, numpy/torch agreement, stability."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from costmap_data.sim.vehicle import (
    CONTROL_NAMES,
    STATE_NAMES,
    VehicleParams,
    body_acceleration,
    derivatives,
    simulate,
    step,
)

P = VehicleParams()


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _circle_run(speed: float, radius: float = 4.5, dt: float = 0.005, seconds: float = 12.0) -> np.ndarray:
    """Track a circle of ``radius`` CCW at ``speed`` with full steering authority; returns (radius, vx) per step."""
    s = np.array([radius, 0.0, math.pi / 2, 0.0, speed, 0.0, speed / radius])
    out = []
    feed_forward = math.atan(P.wheelbase / radius) / P.max_steer_rad
    for _ in range(int(seconds / dt)):
        rad = math.hypot(s[0], s[1])
        heading_err = (s[2] - (math.atan2(s[1], s[0]) + math.pi / 2) + math.pi) % (2 * math.pi) - math.pi
        steer = np.clip(feed_forward + 1.5 * (rad - radius) - 2.0 * heading_err, -1, 1)
        throttle = np.clip(0.3 + 1.0 * (speed - s[4]), -1, 1)
        s = step(s, np.array([steer, throttle]), P, dt)
        out.append((math.hypot(s[0], s[1]), s[4]))
    return np.array(out)


def test_names_are_autorallys_order():
    assert STATE_NAMES == ("x", "y", "yaw", "roll", "vx", "vy", "yaw_rate")
    assert CONTROL_NAMES == ("steering", "throttle")


def test_full_throttle_reaches_straight_speeds():
    states = simulate(np.array([0, 0, 0, 0, 4.0, 0, 0]), np.tile([0.0, 1.0], (int(12 / 0.005), 1)), P, 0.005)
    # 8 m/s within a Marietta-length straight, top speed around 9-10.5 m/s.
    reached = states[np.argmax(states[:, 4] >= 8.0)]
    assert states[:, 4].max() >= 8.0 and reached[0] < 15.0
    assert 9.0 <= states[-1, 4] <= 10.5
    assert abs(states[-1, 1]) < 1e-9 and abs(states[-1, 2]) < 1e-12  # straight means straight


def test_mppi_throttle_cap_still_allows_eight_metres_per_second():
    states = simulate(np.array([0, 0, 0, 0, 4.0, 0, 0]), np.tile([0.0, 0.65], (int(20 / 0.02), 1)), P, 0.02)
    assert 8.0 <= states[-1, 4] <= 9.0


@pytest.mark.parametrize("dt", [0.005, 0.02])
def test_friction_limit_on_a_marietta_turn(dt):
    held = _circle_run(5.0, dt=dt)[-1000 if dt == 0.005 else -250 :]
    assert np.all(np.abs(held[:, 0] - 4.5) < 0.25) and abs(held[:, 1].mean() - 5.0) < 0.2
    slid = _circle_run(6.5, dt=dt)
    assert slid[len(slid) // 2 :, 0].mean() > 5.5  # cannot hold 4.5 m at 6.5 m/s: it slides out


def test_lateral_acceleration_on_the_circle_matches_v2_over_r():
    run_state = np.array([4.5, 0.0, math.pi / 2, 0.0, 5.0, 0.0, 5.0 / 4.5])
    # Settle on the circle with the tracking controller, then compare the model's ay with v²/R.
    feed_forward = math.atan(P.wheelbase / 4.5) / P.max_steer_rad
    s = run_state
    for _ in range(2000):
        rad = math.hypot(s[0], s[1])
        he = (s[2] - (math.atan2(s[1], s[0]) + math.pi / 2) + math.pi) % (2 * math.pi) - math.pi
        u = np.array([np.clip(feed_forward + 1.5 * (rad - 4.5) - 2.0 * he, -1, 1), 0.3 + (5.0 - s[4])])
        s = step(s, u, P, 0.005)
    ax, ay = body_acceleration(s, u, P)
    speed = math.hypot(s[4], s[5])
    assert ay == pytest.approx(speed**2 / math.hypot(s[0], s[1]), rel=0.05)
    assert abs(ax) < 0.5
    assert 0.0 < s[3] < 0.1  # a left turn rolls the body to the right (REP-103 positive roll)


def test_numpy_and_torch_agree_batched():
    rng = np.random.default_rng(1)
    states = rng.normal(size=(3, 40, 7)) * [5, 5, 3, 0.1, 3, 1, 2]
    states[..., 4] = np.abs(states[..., 4])
    controls = rng.uniform(-1.2, 1.2, size=(3, 40, 2))
    for fn in (derivatives, lambda s, u, p: step(s, u, p, 0.02)):
        ref = fn(states, controls, P)
        assert ref.shape == (3, 40, 7)
        got64 = fn(torch.from_numpy(states), torch.from_numpy(controls), P)
        assert isinstance(got64, torch.Tensor) and got64.dtype == torch.float64
        np.testing.assert_allclose(got64.numpy(), ref, rtol=1e-10, atol=1e-10)
        got32 = fn(torch.from_numpy(states).float(), torch.from_numpy(controls).float(), P)
        np.testing.assert_allclose(got32.numpy(), ref, rtol=2e-3, atol=2e-3)
    ax, ay = body_acceleration(torch.from_numpy(states), torch.from_numpy(controls), P)
    ax_n, ay_n = body_acceleration(states, controls, P)
    np.testing.assert_allclose(ax.numpy(), ax_n, atol=1e-10)
    np.testing.assert_allclose(ay.numpy(), ay_n, atol=1e-10)


def test_step_converges_to_the_derivatives():
    rng = np.random.default_rng(2)
    states = rng.normal(size=(50, 7)) * [5, 5, 3, 0.05, 1, 0.3, 0.5]
    states[:, 4] = rng.uniform(1.0, 8.0, 50)
    controls = rng.uniform(-1, 1, size=(50, 2))
    h = 1e-6
    np.testing.assert_allclose((step(states, controls, P, h) - states) / h, derivatives(states, controls, P),
                               rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize("dt", [0.005, 0.02])
def test_stable_under_random_controls_and_at_standstill(dt):
    rng = np.random.default_rng(3)
    s = np.tile([0.0, 0, 0, 0, 6.0, 0, 0], (300, 1))
    s[:150, 4] = 0.0  # half start at standstill
    for _ in range(int(10 / dt)):
        s = step(s, rng.uniform(-1, 1, (300, 2)) * [1.0, 1.0] + [0.0, 0.2], P, dt)
    assert np.isfinite(s).all()
    assert np.all(s[:, 4] > -0.05)  # brakes never drive the car backwards
    assert np.all(np.abs(s[:, 3]) < 0.2) and np.all(np.abs(s[:, 6]) < 6.0)
    rest = step(np.zeros((1, 7)), np.array([[1.0, -1.0]]), P, dt)  # full lock and brake at rest: stays put
    np.testing.assert_allclose(rest, 0.0, atol=1e-9)
