"""synth on the real surveyed Marietta track of AutoRally (../shared/real; skipped when absent)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"
MARIETTA = REAL / "autorally" / "marietta" / "track_boundaries.npz"


def test_synth_drives_the_real_marietta_survey(tmp_path: Path) -> None:
    if not MARIETTA.is_file():
        pytest.skip("../shared/real not present: no AutoRally Marietta survey to drive on")
    from costmap_data.sim.synth import SynthConfig, synth
    from costmap_data.sim.truth import read_truth
    from costmap_data.track import CostMap, read_geojson

    track = tmp_path / "track_boundaries.npz"
    shutil.copy(MARIETTA, track)
    out = tmp_path / "w"
    result = synth(out, SynthConfig(runs=1, duration_s=3.0, image_size=(320, 256), seed=1, track=track))
    run = result.runs[0]
    assert run.frames == 120 and run.distance_m > 8.0
    truth = read_truth(out / run.truth)
    costmap = CostMap.from_npz(out / "survey" / "costmap.npz")
    p = truth.imu["position"]
    assert np.max(costmap.sample(p[:, 0], p[:, 1])) < 1.0  # on the real track all the way
    surveyed, datum, _ = read_geojson(out / "survey" / "track.geojson")
    assert (datum.lat, datum.lon) == pytest.approx((33.774497, -84.405001))  # Marietta datum by default
    assert len(surveyed.inner) > 1000  # the real boundaries, not the builtin oval
    assert truth.attrs["datum"]["lat"] == pytest.approx(33.774497)
