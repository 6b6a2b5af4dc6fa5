"""The state estimate as a pose track: world velocities from the body twist, and attitudes it cannot use."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from costmap_data.errors import SyncError
from costmap_data.sync.inputs import RawRun
from costmap_data.sync.sources import odom_track


def _run(tmp_path: Path, orientation: np.ndarray, twist: np.ndarray) -> RawRun:
    n = len(orientation)
    odom = {"stamp_ns": np.arange(n, dtype=np.int64) * 20_000_000, "position": np.zeros((n, 3)),
            "orientation": orientation, "linear_velocity": twist}
    empty = np.zeros(0, np.int64)
    return RawRun("run_a", tmp_path, [], [], empty, empty, empty, series={"odom": odom})


def test_odom_track_normalises_makes_signs_continuous_and_rotates_the_twist_to_the_world(tmp_path: Path) -> None:
    r = Rotation.from_euler("ZYX", np.column_stack([np.linspace(0, 6, 50), np.full(50, 0.1), np.full(50, -0.05)]))
    q = r.as_quat() * np.where(np.arange(50)[:, None] % 7 == 3, -2.0, 1.5)  # non-unit, some flipped
    twist = np.tile([4.0, 0.3, 0.0], (50, 1))
    track = odom_track(_run(tmp_path, q, twist))
    assert track is not None
    np.testing.assert_allclose(np.linalg.norm(track.quaternion, axis=1), 1.0, atol=1e-15)
    assert np.all(np.sum(track.quaternion[1:] * track.quaternion[:-1], axis=1) > 0)
    np.testing.assert_allclose(Rotation.from_quat(track.quaternion).as_matrix(), r.as_matrix(), atol=1e-12)
    assert track.velocity is not None
    np.testing.assert_allclose(track.velocity, r.apply(twist), atol=1e-12)


@pytest.mark.parametrize("bad", [[0.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0]])
def test_zero_or_nan_odom_orientation_is_refused_naming_the_run_and_sample(tmp_path: Path, bad: list[float]) -> None:
    q = np.tile([0.0, 0.0, 0.0, 1.0], (20, 1))
    q[4:6] = bad
    with pytest.raises(SyncError, match=r"run run_a: 2 of 20 state-estimate orientations .* first at sample 4") as e:
        odom_track(_run(tmp_path, q, np.zeros((20, 3))))
    assert str(tmp_path) in str(e.value) and "pose_source 'filter'" in str(e.value)
