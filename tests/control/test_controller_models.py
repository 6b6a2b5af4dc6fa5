"""The controller's own model (not the plant), its fit to logged driving, and late body-frame maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from costmap_data.control.dynamics import AutoRallyNNDynamics
from costmap_data.control.fit import Logged, _autorally_arrays, _train, evaluate_model, samples
from costmap_data.control.models import (
    MISMATCH_FIELDS,
    SHIPPED_NNET,
    ControllerModel,
    controller_dynamics,
    mismatched_params,
)
from costmap_data.sim.vehicle import VehicleParams, simulate

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_mismatch_is_seeded_and_10_to_20_percent_off():
    plant = VehicleParams()
    a, fa = mismatched_params(3)
    b, fb = mismatched_params(3)
    c, _ = mismatched_params(4)
    assert a == b and fa == fb and a != c
    for name in MISMATCH_FIELDS:
        ratio = getattr(a, name) / getattr(plant, name)
        assert 0.10 - 1e-9 <= abs(ratio - 1.0) <= 0.20 + 1e-9 and ratio == pytest.approx(fa[name])
    assert a.lf == plant.lf and a.motor_power == plant.motor_power  # only the four named parameters change
    dyn, info = controller_dynamics(ControllerModel.bicycle_mismatch, seed=3)
    assert dyn.params == a and info["factors"] == fa
    nominal, _ = controller_dynamics(ControllerModel.bicycle_nominal)
    assert nominal.params == plant


def test_the_shipped_network_is_autorallys_shape_and_predicts_the_plant():
    assert SHIPPED_NNET.is_file() and SHIPPED_NNET.with_suffix(".json").is_file()
    dyn, info = controller_dynamics(ControllerModel.nn)
    assert isinstance(dyn, AutoRallyNNDynamics) and dyn.structure == (6, 32, 32, 4) and info["model"] == "nn"
    # Straight driving at 5 m/s with light throttle: the network and the plant agree on 1 s of motion.
    u = np.tile([0.0, 0.2], (200, 1))
    truth = simulate(np.array([0, 0, 0, 0, 5.0, 0, 0]), u, None, 0.005)[::4]
    roll = dyn.rollout(torch.tensor([0, 0, 0, 0, 5.0, 0, 0.0]), torch.tensor(u[::4][:, None], dtype=torch.float32),
                       0.02)[:, 0].numpy()
    assert abs(roll[-1, 0] - truth[-1, 0]) < 0.3 and abs(roll[-1, 4] - truth[-1, 4]) < 0.3


def _logged(seed: int, n: int = 4000) -> Logged:
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform([-0.4, -0.2], [0.4, 0.6], (n // 40, 2)), 40, axis=0)
    states = simulate(np.array([0, 0, 0, 0, 4.0, 0, 0]), u, None, 0.005)[:-1]
    return Logged(f"run{seed}", states, u, 200.0)


def test_fit_round_trips_autorallys_file_format_and_beats_a_constant(tmp_path: Path):
    run = _logged(0)
    x, y = samples(run, 0.02)
    assert x.shape[1] == 6 and y.shape[1] == 4 and len(x) == len(run.state) - 4
    np.testing.assert_allclose(y[:, 1], (run.state[4:, 4] - run.state[:-4, 4]) / 0.02)
    layers = _train(x, y, seed=0, epochs=10, log=None)
    path = tmp_path / "m.npz"
    np.savez(path, **_autorally_arrays(layers))
    dyn = AutoRallyNNDynamics.from_npz(path)
    # The loader's sign flips undo the saver's: the loaded network is the fitted one in our convention.
    h = x[:50]
    for i, (w, b) in enumerate(layers):
        h = h @ w.T + b
        if i < len(layers) - 1:
            h = np.tanh(h)
    state = np.zeros((50, 7))
    state[:, 3:7] = x[:50, :4]
    got = dyn.derivatives(torch.tensor(state, dtype=torch.float32), torch.tensor(x[:50, 4:], dtype=torch.float32))
    np.testing.assert_allclose(got.numpy(), h, rtol=1e-4, atol=1e-4)
    report = evaluate_model(dyn, [_logged(1)], 0.02)
    rmse, std = report["one_step_rmse"], report["target_std"]
    assert rmse["vx_dot"] < 0.5 * std["vx_dot"] and rmse["yaw_accel"] < 0.8 * std["yaw_accel"]
    assert report["rollout_1.5s"]["starts"] > 5


def test_a_late_map_is_used_only_after_it_arrived():
    from costmap_data.control.sources import BodyFrameMapSource, Frame
    from costmap_data.geometry.topdown import TopdownGrid

    class Fixed(BodyFrameMapSource):
        def make_map(self, frame, appearance, rng):
            return np.zeros((self.grid.height, self.grid.width), np.float32), None

    src = Fixed(TopdownGrid(), every=1, latency_s=0.05, device="cpu")
    state = np.zeros(7)
    src.on_camera(Frame(0.0, state, 0.0, np.array([1.0, 2.0, 0.5])), None, np.random.default_rng(0))
    x, y = torch.tensor([3.0]), torch.tensor([0.0])
    assert src.sampler(0.04)(x, y).item() == 1.0  # nothing has arrived: the blind (all unknown) map
    assert src.sampler(0.05)(x, y).item() == 0.0
    # The controller's pose is the odometry relative to the capture pose (rotated into its frame).
    odom = np.array([1.0 + np.cos(0.5), 2.0 + np.sin(0.5), 0.7])
    local = src.controller_state(state, np.zeros(4), odom, np.random.default_rng(0))[:3]
    np.testing.assert_allclose(local, [1.0, 0.0, 0.2], atol=1e-12)
    src.reset()
    assert src.sampler(1.0)(x, y).item() == 1.0
