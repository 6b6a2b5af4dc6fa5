"""Interpolation core: Hermite exactness, slerp against scipy, no extrapolation, time jumps."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from costmap_data.errors import SyncError
from costmap_data.geometry.rotations import quat_from_rpy, quat_multiply, quat_rotate, rot_from_quat, rpy_from_quat
from costmap_data.sync.interp import PoseTrack, finite_difference, interpolate, segments


def _cubic(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = np.array([[1.0, -2.0, 0.5], [0.3, 1.5, -0.2], [-0.05, 0.02, 0.01], [0.004, -0.003, 0.0]])
    pos = c[0] + np.outer(t, c[1]) + np.outer(t**2, c[2]) + np.outer(t**3, c[3])
    vel = c[1] + np.outer(2 * t, c[2]) + np.outer(3 * t**2, c[3])
    return pos, vel


def test_hermite_is_exact_on_cubic_motion_and_gives_its_velocity() -> None:
    rng = np.random.default_rng(0)
    stamp = np.cumsum(rng.integers(5_000_000, 40_000_000, size=60)).astype(np.int64)
    t = stamp * 1e-9
    pos, vel = _cubic(t)
    track = PoseTrack(stamp, pos, np.tile([0, 0, 0, 1.0], (60, 1)), velocity=vel)
    query = rng.integers(stamp[0], stamp[-1], size=500).astype(np.int64)
    out = interpolate(track, query)
    want_p, want_v = _cubic(query * 1e-9)
    assert out.valid.all()
    np.testing.assert_allclose(out.position, want_p, atol=1e-9)
    np.testing.assert_allclose(out.velocity, want_v, atol=1e-8)
    # the reported quality: bracket width and distance to the nearer sample
    left = np.searchsorted(stamp, query, side="right") - 1
    np.testing.assert_array_equal(out.gap_ns, stamp[left + 1] - stamp[left])
    np.testing.assert_array_equal(out.nearest_ns, np.minimum(query - stamp[left], stamp[left + 1] - query))


def test_without_velocities_finite_differences_are_used_and_close() -> None:
    stamp = np.arange(0, 2_000_000_000, 10_000_000, dtype=np.int64)
    t = stamp * 1e-9
    pos = np.stack([np.sin(t), np.cos(2 * t), 0.1 * t], axis=1)
    d = finite_difference(stamp, pos)
    np.testing.assert_allclose(d[1:-1], np.stack([np.cos(t), -2 * np.sin(2 * t), 0.1 + 0 * t], 1)[1:-1],
                               atol=2e-4)
    track = PoseTrack(stamp, pos, np.tile([0, 0, 0, 1.0], (len(t), 1)))
    q = np.arange(5_000_000, 1_990_000_000, 10_000_000, dtype=np.int64)
    out = interpolate(track, q)
    tq = q * 1e-9
    np.testing.assert_allclose(out.position, np.stack([np.sin(tq), np.cos(2 * tq), 0.1 * tq], 1), atol=1e-6)


def test_slerp_matches_scipy_and_takes_the_short_arc() -> None:
    rng = np.random.default_rng(1)
    stamp = np.arange(0, 20 * 50_000_000, 50_000_000, dtype=np.int64)
    rots = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.3, size=(20, 3)), axis=0))
    quat = rots.as_quat()
    quat[::3] *= -1  # sign flips are the same rotation: the result must not care
    track = PoseTrack(stamp, np.zeros((20, 3)), quat)
    query = np.sort(rng.integers(stamp[0], stamp[-1], size=300)).astype(np.int64)
    out = interpolate(track, query)
    want = Slerp(stamp * 1e-9, rots)(query * 1e-9)
    err = (Rotation.from_quat(out.quaternion) * want.inv()).magnitude()
    assert err.max() < 1e-9
    # angular velocity from the attitudes agrees with the slerp's constant rate inside each bracket
    one = PoseTrack(stamp[:2], np.zeros((2, 3)), rots[:2].as_quat())
    w = interpolate(one, np.array([stamp[0], stamp[1]])).angular_velocity
    np.testing.assert_allclose(w, np.tile((rots[0].inv() * rots[1]).as_rotvec() / 0.05, (2, 1)), atol=1e-9)


def test_rotation_helpers_match_scipy() -> None:
    rng = np.random.default_rng(2)
    r = Rotation.random(50, random_state=3)
    q = r.as_quat()
    np.testing.assert_allclose(rot_from_quat(q), r.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rpy_from_quat(q)[:, ::-1], r.as_euler("ZYX"), atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(quat_from_rpy(rpy_from_quat(q)) * q, axis=1)), 1.0, atol=1e-12)
    v = rng.normal(size=(50, 3))
    np.testing.assert_allclose(quat_rotate(q, v), r.apply(v), atol=1e-12)
    q2 = Rotation.random(50, random_state=4).as_quat()
    prod = Rotation.from_quat(quat_multiply(q, q2))
    assert ((prod * (r * Rotation.from_quat(q2)).inv()).magnitude() < 1e-9).all()


def test_never_extrapolates_past_the_ends() -> None:
    stamp = np.array([100, 200, 300], dtype=np.int64) * 1_000_000
    track = PoseTrack(stamp, np.arange(9.0).reshape(3, 3), np.tile([0, 0, 0, 1.0], (3, 1)))
    out = interpolate(track, np.array([50, 100, 300, 301], dtype=np.int64) * 1_000_000)
    np.testing.assert_array_equal(out.inside, [False, True, True, False])
    assert np.isnan(out.position[[0, 3]]).all() and np.isfinite(out.position[[1, 2]]).all()
    np.testing.assert_allclose(out.position[1], [0, 1, 2])
    np.testing.assert_allclose(out.position[2], [6, 7, 8])
    np.testing.assert_array_equal(out.gap_ns, [-1, 100_000_000, 100_000_000, -1])
    np.testing.assert_array_equal(out.nearest_ns, [50_000_000, 0, 0, 1_000_000])


def test_backward_time_jump_is_flagged_not_interpolated_across() -> None:
    # 0..1 s, then the clock steps back 0.3 s and continues: 0.7..1.7 s is covered twice
    a = np.arange(0, 1_000_000_001, 10_000_000, dtype=np.int64)
    b = np.arange(700_000_000, 1_700_000_001, 10_000_000, dtype=np.int64)
    stamp = np.concatenate([a, b])
    assert [(s.start, s.stop) for s in segments(stamp)] == [(0, len(a)), (len(a), len(stamp))]
    pos = np.zeros((len(stamp), 3))
    pos[:, 0] = np.arange(len(stamp))
    track = PoseTrack(stamp, pos, np.tile([0, 0, 0, 1.0], (len(stamp), 1)))
    q = np.array([500, 800, 1200, 1800], dtype=np.int64) * 1_000_000
    out = interpolate(track, q)
    np.testing.assert_array_equal(out.jump, [False, True, False, False])
    np.testing.assert_array_equal(out.inside, [True, True, True, False])
    assert np.isnan(out.position[1]).all()
    np.testing.assert_allclose(out.position[0, 0], 50.0, atol=1e-9)
    np.testing.assert_allclose(out.position[2, 0], len(a) + 50.0, atol=1e-9)


def test_track_shape_errors_name_the_field() -> None:
    with pytest.raises(SyncError, match="quaternion has shape"):
        PoseTrack(np.array([0, 1]), np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(SyncError, match="at least 2 samples"):
        PoseTrack(np.array([0]), np.zeros((1, 3)), np.zeros((1, 4)))
