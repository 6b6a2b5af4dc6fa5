"""sync/flags.py: the running median equals scipy.ndimage.median_filter(mode="nearest") exactly."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import median_filter

from costmap_data.sync.flags import camera_time_jumps, running_median


@pytest.mark.parametrize(("n", "size", "block"), [(1, 1, 8), (2, 1, 8), (7, 7, 8), (30, 25, 8), (1200, 25, 1 << 16),
                                                  (999, 5, 100), (50, 11, 3)])
def test_running_median_equals_scipy(n: int, size: int, block: int) -> None:
    rng = np.random.default_rng(n)
    x = np.round(rng.normal(0, 3e6, n)) + rng.choice([0.0, 4e7], n, p=[0.9, 0.1])  # int-valued ns, a few late
    x[: n // 3] = 5.0  # ties
    got = running_median(x, size, block=block)
    want = median_filter(x, size=size, mode="nearest")
    assert np.array_equal(got, want)


def test_camera_time_jumps_flags_a_lasting_step_not_a_burst() -> None:
    n = 400
    log = np.arange(n, dtype=np.int64) * 25_000_000
    header = log.copy()
    header[100:105] += 60_000_000  # a burst of 5 late frames: shorter than half the 25-frame window
    header[300:] += 80_000_000  # the camera clock steps for good
    jumps = camera_time_jumps(header, log, 20_000_000)
    assert not jumps[:290].any() and jumps[313:].all()
