"""Cross-check against AutoRally's real Marietta survey and cost map (skips when ../shared/real is absent)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from costmap_data.track import CostMap, load_survey, load_track, rasterize
from tests.track.track_fixtures import GAZEBO, MARIETTA


def _need(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"../shared/real not present: {path} is missing")


@pytest.fixture(scope="module")
def real(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    _need(MARIETTA / "track_boundaries.npz")
    _need(MARIETTA / "track_data.txt")
    tmp = tmp_path_factory.mktemp("marietta")
    b = Path(shutil.copy(MARIETTA / "track_boundaries.npz", tmp))
    t = Path(shutil.copy(MARIETTA / "track_data.txt", tmp))
    return b, t


def test_rasterised_boundaries_match_autorallys_cost_map(real: tuple[Path, Path]) -> None:
    boundaries, txt = real
    ref = CostMap.from_track_data_txt(txt)
    assert ref.shape == (700, 700) and ref.x_bounds == (-20.0, 15.0) and ref.y_bounds == (-25.0, 10.0)
    track = load_track(boundaries)
    mine = rasterize(track, ref.x_bounds, ref.y_bounds, ref.pixels_per_meter)
    on_ref, on_mine = ref.channel0 < 1.0, mine.channel0 < 1.0
    agree = float(np.mean(on_ref == on_mine))
    both = on_ref & on_mine
    mae = float(np.abs(mine.channel0 - ref.channel0)[both].mean())
    # measured: 99.5 % agreement, mean |difference| 0.059 on the track
    assert agree >= 0.98, agree
    assert mae <= 0.1, mae
    assert both.sum() / (on_ref | on_mine).sum() > 0.9  # IoU of the track surfaces


def test_orientation_of_track_data_txt_matches_the_boundaries(real: tuple[Path, Path]) -> None:
    boundaries, txt = real
    ref = CostMap.from_track_data_txt(txt)
    track = load_track(boundaries)
    # rows along y: the real map reads ~0 on the surveyed centreline and ~1 on the boundaries
    c = track.centerline(0.5)
    assert np.median(ref.sample(c[:, 0], c[:, 1])) < 0.1
    assert np.median(ref.sample(track.outer[::50, 0], track.outer[::50, 1])) == pytest.approx(1.0, abs=0.1)
    # transposed (rows along x) it would not
    flipped = CostMap(ref.y_bounds, ref.x_bounds, ref.pixels_per_meter, ref.channel0.T.copy())
    assert np.median(flipped.sample(c[:, 0], c[:, 1])) > 0.3


def test_real_survey_is_trimmed_and_measured(real: tuple[Path, Path]) -> None:
    boundaries, _ = real
    track = load_track(boundaries)
    # the survey ran past its start on both boundaries; trimmed, the loops close within a few mm
    assert np.hypot(*(track.inner[-1] - track.inner[0])) < 0.05
    assert np.hypot(*(track.outer[-1] - track.outer[0])) < 0.05
    assert 60.0 < track.length < 66.0
    w = track.width_stats()
    assert 2.2 < w.min and w.max < 2.9 and w.median == pytest.approx(2.5, abs=0.1)


def test_gazebo_boundaries_load(tmp_path: Path) -> None:
    _need(GAZEBO / "track_boundaries.npz")
    survey = load_survey(Path(shutil.copy(GAZEBO / "track_boundaries.npz", tmp_path)), pixels_per_meter=5.0)
    assert survey.track is not None and survey.datum is None
    assert 40.0 < survey.track.length < 120.0


def test_real_survey_geojson_round_trip(real: tuple[Path, Path], tmp_path: Path) -> None:
    from costmap_data.geometry.geodesy import MARIETTA_DATUM
    from costmap_data.track import write_geojson

    boundaries, _ = real
    track = load_track(boundaries)
    write_geojson(track, tmp_path / "marietta.geojson", MARIETTA_DATUM)
    back = load_track(tmp_path / "marietta.geojson")
    assert back.inner.shape == track.inner.shape and back.outer.shape == track.outer.shape  # nothing re-trimmed
    assert np.abs(back.inner - track.inner).max() < 1e-3 and np.abs(back.outer - track.outer).max() < 1e-3
