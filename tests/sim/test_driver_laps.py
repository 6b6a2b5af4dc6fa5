"""The human-like driver stays on the track, varies per lap and is deterministic for a seed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from costmap_data.errors import ConfigError
from costmap_data.sim.driver import DriverConfig, HumanDriver
from costmap_data.sim.vehicle import step


class StadiumTrack:
    """Analytic Marietta-like track: two 4.75 m radius turns joined by 19 m straights, 2.5 m wide (≈ 68 m lap)."""

    def __init__(self, radius: float = 4.75, straight: float = 19.0, half_width: float = 1.25) -> None:
        self.radius, self.straight = radius, straight
        self.inner = self._loop(radius - half_width, 600)
        self.outer = self._loop(radius + half_width, 900)

    def _loop(self, r: float, n: int) -> np.ndarray:
        right = [(self.straight / 2 + r * math.cos(t), r * math.sin(t))
                 for t in np.linspace(-math.pi / 2, math.pi / 2, n // 2, endpoint=False)]
        left = [(-self.straight / 2 + r * math.cos(t), r * math.sin(t))
                for t in np.linspace(math.pi / 2, 3 * math.pi / 2, n // 2, endpoint=False)]
        return np.array(right + left)

    def centerline(self, spacing: float = 0.1) -> np.ndarray:
        return self._loop(self.radius, 2 * int(70 / spacing / 2))


def _tracks():
    tracks = [pytest.param(StadiumTrack(), id="stadium")]
    try:
        from costmap_data.track import builtin_track  # written by the track helper
    except ImportError:
        pass
    else:
        tracks.append(pytest.param(builtin_track(), id="builtin"))
    return tracks


def _drive(track, direction: str, speed: float, laps: int, seed: int = 0, dt: float = 0.01):
    """Simulate until ``laps`` laps are done; the driver is called every step (100 Hz by default)."""
    driver = HumanDriver(track, direction, speed, np.random.default_rng(seed))
    s = driver.initial_state()
    states, t = [s], 0.0
    while driver.lap < laps and t < 120.0:
        u = driver.control(s, t)
        s = step(s, u, driver.vehicle, dt)
        t += dt
        states.append(s)
    states = np.array(states)
    inner, outer = cKDTree(np.asarray(track.inner)), cKDTree(np.asarray(track.outer))
    clearance = np.minimum(inner.query(states[:, :2])[0], outer.query(states[:, :2])[0])
    return driver, clearance, states[:, 4], states


def _inside(track, xy: np.ndarray) -> np.ndarray:
    """(N,) whether map points ``xy`` (N, 2) lie between the inner and the outer boundary."""
    from matplotlib.path import Path

    return Path(track.outer).contains_points(xy) & ~Path(track.inner).contains_points(xy)


@pytest.mark.parametrize("track", _tracks())
@pytest.mark.parametrize("direction", ["ccw", "cw"])
@pytest.mark.parametrize("speed", [4.0, 7.0])
def test_stays_on_track_for_two_laps(track, direction, speed):
    driver, clearance, speeds, states = _drive(track, direction, speed, laps=2)
    assert driver.lap >= 2, "did not complete two laps"
    # The car's centre stays on the track and at least 0.3 m from both boundaries (its half-width is ~0.25 m).
    assert _inside(track, states[:, :2]).all()
    assert clearance.min() > 0.3
    assert np.percentile(speeds, 95) == pytest.approx(speed, rel=0.15)


def test_minutes_at_eight_metres_per_second():
    track = _tracks()[-1].values[0]  # the built-in track when the track package provides it
    # Two minutes (the run stops at 120 s), driver and simulator at 50 Hz.
    driver, clearance, speeds, states = _drive(track, "cw", 8.0, laps=100, seed=4, dt=0.02)
    assert driver.lap >= 10
    assert _inside(track, states[:, :2]).all() and clearance.min() > 0.3
    assert speeds.max() > 7.0


REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_stays_on_the_real_marietta_survey(direction):
    survey = REAL / "autorally" / "marietta" / "track_boundaries.npz"
    if not survey.is_file():
        pytest.skip("../shared/real not present: AutoRally's Marietta survey is needed")
    track_pkg = pytest.importorskip("costmap_data.track")
    track = track_pkg.load_track(survey)
    driver, clearance, speeds, states = _drive(track, direction, 7.0, laps=2, seed=1)
    assert driver.lap >= 2
    assert _inside(track, states[:, :2]).all() and clearance.min() > 0.3


def test_direction_of_travel():
    track = StadiumTrack()
    for direction, sign in (("ccw", 1.0), ("cw", -1.0)):
        driver, _, _, _ = _drive(track, direction, 4.0, laps=1)
        angles = np.unwrap(np.arctan2(driver.centre[:, 1], driver.centre[:, 0]))
        assert np.sign(angles[-1] - angles[0]) == sign
        assert driver.initial_state()[4] == pytest.approx(DriverConfig().start_speed)


def test_deterministic_for_a_seed_and_different_across_seeds():
    track = StadiumTrack()
    runs = []
    for seed in (5, 5, 6):
        driver = HumanDriver(track, "ccw", 6.0, np.random.default_rng(seed))
        s, controls = driver.initial_state(), []
        for i in range(2000):
            u = driver.control(s, i * 0.005)
            s = step(s, u, driver.vehicle, 0.005)
            controls.append(u)
        runs.append(np.array(controls))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0] - runs[2]).max() > 1e-3


def test_line_and_speed_vary_per_lap_with_occasional_wide_corners():
    track = StadiumTrack()
    driver = HumanDriver(track, "ccw", 7.0, np.random.default_rng(11))
    lines, speeds, wide = [], [], 0
    corners = driver._corners()
    assert len(corners) == 2
    for _ in range(30):
        lines.append(driver._offset.copy())
        speeds.append(driver.planned_speed.max())
        for start, end, sign in corners:  # a wide corner puts the line outside the centreline mid-corner
            mid = int((start + end) / 2) % driver.n
            wide += int(sign * driver._offset[mid] < -0.1)
        driver._new_lap()
    lines = np.array(lines)
    assert np.std(lines, axis=0).mean() > 0.05  # the line changes lap to lap
    assert np.std(speeds) > 0.05
    assert 1 <= wide <= 30  # wide corners happen, but not every time (60 corners in 30 laps)
    # The plan never leaves the margin and respects the comfort limit in the corners.
    margin = driver.cfg.edge_margin_m
    assert np.all(lines <= driver.width_left - margin + 1e-9)
    assert np.all(-lines <= driver.width_right - margin + 1e-9)
    assert max(speeds) <= 7.0 * 1.12 + 1e-9
    corner_speed = driver.planned_speed[int(np.mean(corners[0][:2])) % driver.n]
    assert corner_speed < math.sqrt(driver.cfg.lat_accel_comfort * 1.5 * 6.0)


def test_rejects_bad_arguments():
    with pytest.raises(ConfigError, match="direction"):
        HumanDriver(StadiumTrack(), "left", 5.0, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="target speed"):
        HumanDriver(StadiumTrack(), "ccw", 50.0, np.random.default_rng(0))
