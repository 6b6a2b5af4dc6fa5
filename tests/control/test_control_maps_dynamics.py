"""Cost-map samplers (map raster, body-frame top-down) and the dynamics models, incl. AutoRally's real network."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from costmap_data.control.config import MPPIConfig
from costmap_data.control.costs import BodyFrameCostSampler, MapCostSampler
from costmap_data.control.dynamics import AutoRallyNNDynamics, BicycleDynamics, _step_loop
from costmap_data.control.mppi import MPPI
from costmap_data.errors import ControlError
from costmap_data.geometry.topdown import TopdownGrid
from costmap_data.sim.vehicle import step

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"
NNET = REAL / "autorally" / "models" / "autorally_nnet_09_12_2018.npz"


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _linear(x, y):
    return 0.3 + 0.05 * x - 0.02 * y


def test_map_sampler_reads_the_nearest_pixel_and_flags_outside():
    ppm, x_min, y_min = 5.0, -3.0, 2.0
    rows, cols = 40, 60
    xc = x_min + (np.arange(cols) + 0.5) / ppm
    yc = y_min + (np.arange(rows) + 0.5) / ppm
    raster = _linear(xc[None, :], yc[:, None]).astype(np.float32)  # rows along y
    sampler = MapCostSampler(raster, x_min, y_min, ppm, outside_value=2.5)
    rng = np.random.default_rng(0)
    x = torch.tensor(rng.uniform(xc[0], xc[-1], 500), dtype=torch.float32)
    y = torch.tensor(rng.uniform(yc[0], yc[-1], 500), dtype=torch.float32)
    # Point filtering: the value of the pixel the point falls in (pixel c covers [x_min + c/ppm, x_min + (c+1)/ppm)).
    col = np.floor((x.numpy() - x_min) * ppm).astype(int)
    row = np.floor((y.numpy() - y_min) * ppm).astype(int)
    np.testing.assert_allclose(sampler(x, y).numpy(), raster[row, col], atol=1e-7)
    assert bool(sampler.known_at(x, y).all()) and torch.equal(sampler.sample_signed(x, y), sampler(x, y))
    # Pixel centres give the raster values; points beyond the raster's edge get the outside value.
    assert sampler(torch.tensor([xc[7]]), torch.tensor([yc[3]])).item() == pytest.approx(raster[3, 7], abs=1e-6)
    out = sampler(torch.tensor([x_min - 1.0, 0.0]), torch.tensor([3.0, y_min + rows / ppm + 0.5]))
    assert out.tolist() == [2.5, 2.5]
    grid = sampler(x.reshape(20, 25), y.reshape(20, 25))
    assert grid.shape == (20, 25)


def test_map_sampler_from_the_track_packages_costmap():
    track = pytest.importorskip("costmap_data.track.costmap")
    ch0 = np.arange(12, dtype=np.float32).reshape(3, 4)
    cm = track.CostMap(x_bounds=(0.0, 2.0), y_bounds=(1.0, 2.5), pixels_per_meter=2.0, channel0=ch0)
    sampler = MapCostSampler.from_costmap(cm)
    # Pixel (r=1, c=2) centre: x = 0 + 2.5 / 2, y = 1 + 1.5 / 2.
    assert sampler(torch.tensor([1.25]), torch.tensor([1.75])).item() == pytest.approx(6.0)
    assert sampler(torch.tensor([-5.0]), torch.tensor([1.75])).item() == pytest.approx(cm.outside_value)


def test_body_frame_sampler_matches_the_map_it_was_cut_from():
    grid = TopdownGrid()
    pose = (4.0, -2.0, 0.7)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    map_T_base = np.array([[c, -s, 0, pose[0]], [s, c, 0, pose[1]], [0, 0, 1, 0], [0, 0, 0, 1]])
    pts = grid.map_points(map_T_base)  # (128, 160, 2)
    image = _linear(pts[..., 0], pts[..., 1]).astype(np.float32)
    sampler = BodyFrameCostSampler(image, pose, resolution=grid.resolution, outside_value=1.0)
    rng = np.random.default_rng(1)
    fwd, left = rng.uniform(0.0, 12.6, 300), rng.uniform(-7.9, 7.9, 300)
    x = torch.tensor(pose[0] + c * fwd - s * left, dtype=torch.float32)
    y = torch.tensor(pose[1] + s * fwd + c * left, dtype=torch.float32)
    # Nearest pixel: within half a pixel (0.05 m) of the point, i.e. |grad| * 0.05 * (1 + 1) of the field.
    torch.testing.assert_close(sampler(x, y), _linear(x, y), atol=(0.05 + 0.02) * 0.05 + 1e-5, rtol=0)
    # Beside or beyond the map: "no track". Behind the vehicle: the bottom row continues backwards.
    beside = sampler(torch.tensor([pose[0] - s * 9.0]), torch.tensor([pose[1] + c * 9.0]))
    beyond = sampler(torch.tensor([pose[0] + c * 14.0]), torch.tensor([pose[1] + s * 14.0]))
    assert beside.item() == 1.0 and beyond.item() == 1.0
    behind = sampler(torch.tensor([pose[0] - c * 0.5]), torch.tensor([pose[1] - s * 0.5]))
    assert behind.item() == pytest.approx(float(image[-1, 79:81].mean()), abs=0.006)
    # A top-down network's map knows its grid; beside, beyond and behind it nothing is known (no crash there).
    known = sampler.known_at(torch.tensor([pose[0] + c * 5.0, pose[0] - s * 9.0, pose[0] - c * 0.5]),
                                    torch.tensor([pose[1] + s * 5.0, pose[1] + c * 9.0, pose[1] - s * 0.5]))
    assert known.tolist() == [True, False, False]


def test_samplers_reject_bad_rasters():
    with pytest.raises(ControlError, match="2-D"):
        MapCostSampler(np.zeros(5), 0, 0, 10)
    with pytest.raises(ControlError, match="non-finite"):
        BodyFrameCostSampler(np.full((4, 4), np.nan), (0, 0, 0))
    with pytest.raises(ControlError, match="pixels_per_meter"):
        MapCostSampler(np.zeros((3, 3)), 0, 0, 0)


def test_bicycle_dynamics_is_the_simulator_model():
    rng = np.random.default_rng(2)
    s = rng.normal(size=(16, 7)) * [3, 3, 1, 0.05, 1, 0.2, 0.3] + [0, 0, 0, 0, 5, 0, 0]
    u = rng.uniform(-1, 1, (16, 2))
    got = BicycleDynamics().step(torch.tensor(s), torch.tensor(u), 0.02).numpy()
    np.testing.assert_allclose(got, step(s, u, None, 0.02), atol=1e-10)



def test_fast_bicycle_rollout_is_the_simulator_step_over_the_horizon():
    """The hand-vectorised CPU rollout (control/fast_bicycle.py) equals T calls of sim.vehicle.step."""
    k, t, dt = 32, 75, 0.02
    gen = torch.Generator().manual_seed(3)
    controls = torch.rand((t, k, 2), generator=gen) * torch.tensor([1.98, 1.64]) - torch.tensor([0.99, 0.99])
    state = np.array([1.0, -2.0, 0.3, 0.02, 5.0, 0.1, 0.2])
    fast = BicycleDynamics().rollout(torch.tensor(state, dtype=torch.float32), controls, dt).numpy()
    ref = np.repeat(state[None], k, axis=0)
    for i in range(t):
        ref = step(ref, controls[i].double().numpy(), None, dt)
        # float32 arithmetic against the float64 reference (measured: at most 3e-6 over the 1.5 s)
        np.testing.assert_allclose(fast[i], ref, atol=5e-5, rtol=1e-5)
    assert np.abs(fast[-1, :, :2] - ref[:, :2]).max() < 5e-5  # metres after 1.5 s


@pytest.fixture()
def nnet(tmp_path):
    if not NNET.is_file():
        pytest.skip("../shared/real not present: AutoRally's network file is needed")
    copy = tmp_path / NNET.name
    copy.write_bytes(NNET.read_bytes())
    return copy


def test_autorally_network_loads_and_rolls_out(nnet):
    dyn = AutoRallyNNDynamics.from_npz(nnet)
    assert dyn.structure == (6, 32, 32, 4)
    k, t = 64, 100
    state = torch.tensor([0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    gen = torch.Generator().manual_seed(0)
    controls = torch.rand((t, k, 2), generator=gen) * torch.tensor([1.98, 1.64]) - torch.tensor([0.99, 0.99])
    fast = dyn.rollout(state, controls, 0.02)
    slow = _step_loop(dyn, state, controls, 0.02)
    assert fast.shape == (t, k, 7) and torch.isfinite(fast).all()
    torch.testing.assert_close(fast, slow, atol=1e-4, rtol=1e-4)
    assert fast[..., 4].abs().max() < 30.0  # speeds stay physical

    # Conventions: the project's positive steering turns left (yaw increases), throttle accelerates.
    left = torch.tensor([[0.5, 0.3]]).expand(t, 1, 2)
    straight = torch.tensor([[0.0, 0.6]]).expand(t, 1, 2)
    turn = dyn.rollout(state, left.contiguous(), 0.02)[:, 0]
    run = dyn.rollout(state, straight.contiguous(), 0.02)[:, 0]
    assert turn[25, 2] > 0.3 and turn[25, 6] > 0.5 and turn[25, 1] > 0.0
    assert run[-1, 4] > 5.5 and abs(run[-1, 1]) < 1.0


def test_mppi_runs_on_the_network(nnet):
    cfg = MPPIConfig(rollouts=64, horizon=20)
    mppi = MPPI(cfg, AutoRallyNNDynamics.from_npz(nnet))
    u = mppi.command(np.array([0, 0, 0, 0, 5.0, 0, 0]), lambda x, y: (y / 1.25) ** 2)
    assert u.shape == (2,) and np.isfinite(u).all()
    assert mppi.planned_trajectory(np.array([0, 0, 0, 0, 5.0, 0, 0])).shape == (21, 7)


def test_network_file_errors_name_the_problem(tmp_path):
    with pytest.raises(ControlError, match="not found"):
        AutoRallyNNDynamics.from_npz(tmp_path / "missing.npz")
    bad = tmp_path / "not.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ControlError, match="cannot read"):
        AutoRallyNNDynamics.from_npz(bad)
    good = {"dynamics_W1": np.zeros((32, 6)), "dynamics_b1": np.zeros(32), "dynamics_W2": np.zeros((4, 32)),
            "dynamics_b2": np.zeros(4)}
    path = tmp_path / "net.npz"
    np.savez(path, **good)
    assert AutoRallyNNDynamics.from_npz(path).structure == (6, 32, 4)
    np.savez(path, **{**good, "dynamics_W1": np.zeros((32, 5))})
    with pytest.raises(ControlError, match=r"dynamics_W1 has shape \(32, 5\), expected \(32, 6\)"):
        AutoRallyNNDynamics.from_npz(path)
    np.savez(path, **{k: v for k, v in good.items() if k != "dynamics_b2"})
    with pytest.raises(ControlError, match="missing key 'dynamics_b2'"):
        AutoRallyNNDynamics.from_npz(path)
    np.savez(path, weights=np.zeros(3))
    with pytest.raises(ControlError, match="no dynamics_W1"):
        AutoRallyNNDynamics.from_npz(path)
    np.savez(path, **{**good, "dynamics_b2": np.full(4, np.inf)})
    with pytest.raises(ControlError, match="non-finite"):
        AutoRallyNNDynamics.from_npz(path)


def _imageplane_coverage(grid: TopdownGrid) -> np.ndarray:
    """Top-down pixels the default rig's camera sees, as drive projects an image-plane map (at 160 x 128)."""
    from costmap_data.geometry.homography import img_H_map
    from costmap_data.geometry.reproject import Reprojector
    from costmap_data.geometry.rig import default_rig
    from costmap_data.geometry.rotations import invert_se3

    rig = default_rig()
    cam = rig.camera.scaled(160, 128)
    reprojector = Reprojector(grid, cam.K, cam.D, (160, 128), (160, 128))
    u, _ = reprojector.pixel_map(img_H_map(cam.K, invert_se3(rig.base_T_camera)), np.eye(4))
    return np.isfinite(u)


def _rollouts_from_origin(controls: list[tuple[float, float]], horizon: int) -> torch.Tensor:
    u = torch.tensor(controls, dtype=torch.float32)[None].expand(horizon, len(controls), 2).contiguous()
    return BicycleDynamics().rollout(torch.tensor([0.0, 0.0, 0.0, 0.0, 6.0, 0.0, 0.0]), u, 0.02)


def test_unknown_pixels_under_the_car_do_not_crash_a_straight():
    from costmap_data.control.costs import rollout_costs

    grid = TopdownGrid()
    known = _imageplane_coverage(grid)
    assert not known[-1].any() and known[-20:].any()  # the camera does not see the rows under the car
    left = grid.base_points()[..., 1]
    perfect = np.minimum(np.abs(left) / 1.25, 1.0).astype(np.float32)  # straight 2.5 m track ahead
    projected = np.where(known, perfect, 1.0).astype(np.float32)  # what drive's projection gives (fill 1.0)
    cfg = MPPIConfig(rollouts=3, horizon=2)
    states = _rollouts_from_origin([(0.0, 0.2), (0.1, 0.0), (-0.1, 0.5)], 2)
    u = torch.zeros((2, 3, 2))
    std, plan = torch.tensor([0.3, 0.3]), torch.zeros((2, 2))
    with_mask = BodyFrameCostSampler(projected, (0.0, 0.0, 0.0), known=known)
    costs = rollout_costs(states, u, plan, std, with_mask, cfg)
    assert not costs.crashed.any()
    # The rows under the car continue the nearest seen row: the centre costs what the perfect map says.
    centre = with_mask(torch.tensor([0.0, -0.5, 0.5]), torch.tensor([0.0, 0.0, 0.0]))
    np.testing.assert_allclose(centre.numpy(), 0.05 / 1.25, atol=1e-6)  # the centre pixels are 0.05 m off
    # Without the mask (the old behaviour) every rollout crashes at its first step on the unseen rows.
    blind = rollout_costs(states, u, plan, std, BodyFrameCostSampler(projected, (0.0, 0.0, 0.0)), cfg)
    assert blind.crashed.all()


def test_on_a_corner_a_rollout_that_leaves_the_seen_track_crashes():
    from costmap_data.control.costs import rollout_costs

    grid = TopdownGrid()
    known = _imageplane_coverage(grid)
    pts = grid.base_points()
    radius = 6.0  # a left-hand bend: centreline circle about (0, radius) in base_link
    off = np.abs(np.hypot(pts[..., 0], pts[..., 1] - radius) - radius)
    perfect = np.minimum(off / 1.25, 1.0).astype(np.float32)
    projected = np.where(known, perfect, 1.0).astype(np.float32)
    sampler = BodyFrameCostSampler(projected, (0.0, 0.0, 0.0), known=known)
    cfg = MPPIConfig(rollouts=2, horizon=75)
    states = _rollouts_from_origin([(0.0, 0.0), (0.0, -0.3)], 75)  # straight on; turning away from the bend
    u = torch.zeros((75, 2, 2))
    costs = rollout_costs(states, u, torch.zeros((75, 2)), torch.tensor([0.3, 0.3]), sampler, cfg)
    assert costs.crashed.all()
    assert (costs.crash > 0.5 * cfg.crash_weight).all()  # crashed within the first few steps of the horizon
