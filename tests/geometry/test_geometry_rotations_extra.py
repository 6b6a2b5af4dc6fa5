"""Batched quaternion kernels against scipy.spatial.transform.Rotation: the functions sync runs on whole runs.

Shapes ``(N, 4)``, ``(N, 3)``, ``(N, 3, 3)`` and deeper batches, sign conventions, the hemisphere of
``quat_from_rot``, the shortest path of ``quat_slerp``, non-unit input, and the four kernels added for sync
(``quat_rotate``, ``quat_from_yaw``, ``quat_continuous``, ``quat_log_delta``).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from costmap_data.geometry.errors import GeometryError
from costmap_data.geometry.rotations import (
    quat_conjugate,
    quat_continuous,
    quat_from_rot,
    quat_from_rpy,
    quat_from_yaw,
    quat_log_delta,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    rot_from_quat,
    rpy_from_quat,
)

N = 2000


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(11)


def _quats(rng: np.random.Generator, n: int = N) -> np.ndarray:
    return Rotation.random(n, random_state=rng).as_quat()


def _non_unit(rng: np.random.Generator, q: np.ndarray) -> np.ndarray:
    """``q`` scaled by 0.2..5 and negated at random: the same rotations, not unit, both hemispheres."""
    return q * rng.uniform(0.2, 5.0, (len(q), 1)) * np.where(rng.random((len(q), 1)) < 0.5, -1.0, 1.0)


def _same_rotation(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    """``a`` and ``b`` (..., 4) unit quaternions equal up to sign, element by element."""
    sign = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(a * sign, b, atol=atol)


# --- the functions that replaced sync's private copies -----------------------------------------------------------


def test_normalize_is_unit_keeps_direction_and_rejects_zero_or_nan(rng: np.random.Generator) -> None:
    q = _quats(rng)
    raw = _non_unit(rng, q)
    out = quat_normalize(raw)
    assert out.shape == (N, 4)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(out, raw / np.linalg.norm(raw, axis=1, keepdims=True), atol=0)  # sign kept
    np.testing.assert_allclose(np.abs(np.sum(out * q, axis=1)), 1.0, atol=1e-12)
    for bad in (np.zeros((3, 4)), np.array([[0, 0, 0, 1.0], [np.nan, 0, 0, 1]])):
        with pytest.raises(GeometryError, match="zero or non-finite norm"):
            quat_normalize(bad)
    with pytest.raises(GeometryError, match=r"shape \(\.\.\., 4\)"):
        quat_normalize(np.ones((5, 3)))


def test_conjugate_is_the_inverse_and_multiply_composes_like_scipy(rng: np.random.Generator) -> None:
    a, b = _quats(rng), _quats(rng)
    np.testing.assert_allclose(rot_from_quat(quat_conjugate(a)), Rotation.from_quat(a).inv().as_matrix(),
                               atol=1e-12)
    _same_rotation(quat_multiply(a, quat_conjugate(a)), np.tile([0, 0, 0, 1.0], (N, 1)), atol=1e-12)
    ab = quat_multiply(a, b)
    _same_rotation(ab, (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat(), atol=1e-12)
    # order: R(a b) = R(a) @ R(b), b applied first
    np.testing.assert_allclose(rot_from_quat(ab), rot_from_quat(a) @ rot_from_quat(b), atol=1e-12)
    # broadcasting a single quaternion (4,) over a batch, and a (20, 100, 4) batch
    one = quat_multiply(a[0], b)
    np.testing.assert_allclose(one, quat_multiply(np.broadcast_to(a[0], b.shape), b), atol=0)
    deep = quat_multiply(a.reshape(20, 100, 4), b.reshape(20, 100, 4))
    np.testing.assert_allclose(deep.reshape(N, 4), ab, atol=0)
    # non-unit inputs multiply their norms (a plain Hamilton product, nothing normalised)
    sa, sb = 2.0 * a, 3.0 * b
    np.testing.assert_allclose(quat_multiply(sa, sb), 6.0 * ab, atol=1e-12)


def test_rot_from_quat_matches_scipy_on_non_unit_and_deep_batches(rng: np.random.Generator) -> None:
    q = _quats(rng)
    raw = _non_unit(rng, q)
    m = rot_from_quat(raw)
    assert m.shape == (N, 3, 3)
    np.testing.assert_allclose(m, Rotation.from_quat(q).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rot_from_quat(raw.reshape(40, 50, 4)).reshape(N, 3, 3), m, atol=0)


def test_quat_from_rot_is_scipys_canonical_quaternion_in_the_w_positive_hemisphere(rng: np.random.Generator) -> None:
    r = Rotation.random(N, random_state=rng)
    q = quat_from_rot(r.as_matrix())
    assert q.shape == (N, 4)
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(q, r.as_quat(canonical=True), atol=1e-12)
    deep = quat_from_rot(r.as_matrix().reshape(10, 200, 3, 3))
    np.testing.assert_allclose(deep.reshape(N, 4), q, atol=0)
    # near half turns (w ~ 0) every pivot is exercised and the matrix round-trips
    axis = rng.normal(size=(N, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = Rotation.from_rotvec(axis * (np.pi - rng.uniform(0, 1e-6, (N, 1))))
    np.testing.assert_allclose(rot_from_quat(quat_from_rot(half.as_matrix())), half.as_matrix(), atol=1e-12)


def test_rpy_round_trip_and_convention_match_scipy_intrinsic_zyx(rng: np.random.Generator) -> None:
    rpy = np.column_stack([rng.uniform(-np.pi, np.pi, N), rng.uniform(-1.5, 1.5, N), rng.uniform(-np.pi, np.pi, N)])
    ref = Rotation.from_euler("ZYX", rpy[:, ::-1])
    q = quat_from_rpy(rpy)
    assert q.shape == (N, 4)
    _same_rotation(q, ref.as_quat(), atol=1e-12)
    out = rpy_from_quat(_non_unit(rng, q))
    assert out.shape == (N, 3)
    np.testing.assert_allclose(out, rpy, atol=1e-9)
    np.testing.assert_allclose(out[:, ::-1], ref.as_euler("ZYX"), atol=1e-9)
    assert np.all(np.abs(out[:, 1]) <= np.pi / 2) and np.all(np.abs(out[:, [0, 2]]) <= np.pi)
    # signs: positive yaw turns +x to +y; positive pitch tips +x down (-z); positive roll turns +y to +z
    for angles, vec, want in [((0, 0, 0.5), [1, 0, 0], [np.cos(0.5), np.sin(0.5), 0]),
                              ((0, 0.5, 0), [1, 0, 0], [np.cos(0.5), 0, -np.sin(0.5)]),
                              ((0.5, 0, 0), [0, 1, 0], [0, np.cos(0.5), np.sin(0.5)])]:
        np.testing.assert_allclose(rot_from_quat(quat_from_rpy(angles)) @ vec, want, atol=1e-15)
    deep = rpy_from_quat(q.reshape(50, 40, 4))
    np.testing.assert_allclose(deep.reshape(N, 3), rpy, atol=1e-9)


def test_slerp_takes_the_shortest_path_like_scipy_on_non_unit_pairs(rng: np.random.Generator) -> None:
    q0, q1 = _quats(rng), _quats(rng)
    s = rng.uniform(0, 1, N)
    r0 = Rotation.from_quat(q0)
    rel = (r0.inv() * Rotation.from_quat(q1)).as_rotvec()  # angle <= pi: the shorter arc
    ref = (r0 * Rotation.from_rotvec(s[:, None] * rel)).as_quat()
    out = quat_slerp(_non_unit(rng, q0), _non_unit(rng, q1), s)
    assert out.shape == (N, 4)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)
    _same_rotation(out, ref, atol=1e-9)
    # the hemisphere of q1 does not matter; the ends are q0 and q1
    _same_rotation(quat_slerp(q0, -q1, s), out, atol=1e-12)
    _same_rotation(quat_slerp(q0, q1, np.zeros(N)), q0, atol=1e-12)
    _same_rotation(quat_slerp(q0, q1, np.ones(N)), q1, atol=1e-12)
    # angle travelled from q0 is s times the shorter angle, never the long way round
    travelled = np.linalg.norm(quat_log_delta(q0, out), axis=1)
    np.testing.assert_allclose(travelled, s * np.linalg.norm(rel, axis=1), atol=1e-9)
    # (near-)identical pairs fall back to a linear blend without NaN
    near = q0 + rng.normal(0, 1e-12, q0.shape)
    _same_rotation(quat_slerp(q0, -near, s), q0, atol=1e-9)


# --- the kernels added for sync ----------------------------------------------------------------------------------


def test_quat_rotate_applies_the_rotation_and_broadcasts(rng: np.random.Generator) -> None:
    q = _quats(rng)
    v = rng.normal(size=(N, 3))
    out = quat_rotate(q, v)
    assert out.shape == (N, 3)
    np.testing.assert_allclose(out, Rotation.from_quat(q).apply(v), atol=1e-12)
    np.testing.assert_allclose(out, np.einsum("nij,nj->ni", rot_from_quat(q), v), atol=1e-12)
    np.testing.assert_allclose(quat_rotate(-q, v), out, atol=1e-12)  # q and -q are one rotation
    # map<-base quaternion takes a base vector to map; its conjugate takes it back
    np.testing.assert_allclose(quat_rotate(quat_conjugate(q), out), v, atol=1e-12)
    # (4,) x (N, 3), (N, 4) x (3,), and deeper batches
    np.testing.assert_allclose(quat_rotate(q[0], v), Rotation.from_quat(q[0]).apply(v), atol=1e-12)
    np.testing.assert_allclose(quat_rotate(q, v[0]), Rotation.from_quat(q).apply(v[0]), atol=1e-12)
    np.testing.assert_allclose(quat_rotate(q.reshape(20, 100, 4), v.reshape(20, 100, 3)).reshape(N, 3), out, atol=0)
    with pytest.raises(GeometryError, match=r"vector must have shape \(\.\.\., 3\)"):
        quat_rotate(q, rng.normal(size=(N, 4)))


def test_quat_from_yaw_is_a_turn_about_z(rng: np.random.Generator) -> None:
    yaw = rng.uniform(-7.0, 7.0, N)  # beyond +-pi on purpose: no wrapping, same rotation
    q = quat_from_yaw(yaw)
    assert q.shape == (N, 4)
    _same_rotation(q, Rotation.from_euler("z", yaw[:, None]).as_quat(), atol=1e-12)
    _same_rotation(q, quat_from_rpy(np.column_stack([np.zeros(N), np.zeros(N), yaw])), atol=1e-12)
    np.testing.assert_allclose(rpy_from_quat(q)[:, 2], np.angle(np.exp(1j * yaw)), atol=1e-9)  # wrapped to +-pi
    np.testing.assert_allclose(quat_rotate(quat_from_yaw(np.pi / 2), [1.0, 0, 0]), [0, 1.0, 0], atol=1e-15)
    assert quat_from_yaw(yaw.reshape(40, 50)).shape == (40, 50, 4)
    assert quat_from_yaw(0.3).shape == (4,)


def test_quat_continuous_removes_sign_flips_without_changing_rotations(rng: np.random.Generator) -> None:
    t = np.linspace(0, 20, N)
    smooth = quat_from_rpy(np.column_stack([0.2 * np.sin(t), 0.1 * np.cos(0.7 * t), 1.3 * t]))  # many yaw turns
    flipped = smooth * np.where(rng.random((N, 1)) < 0.3, -1.0, 1.0)
    out = quat_continuous(flipped)
    assert out.shape == (N, 4)
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) >= 0)
    np.testing.assert_allclose(np.abs(out), np.abs(flipped), atol=0)  # each row is +-its input
    np.testing.assert_allclose(out[0], flipped[0], atol=0)
    np.testing.assert_allclose(Rotation.from_quat(out).as_matrix(), Rotation.from_quat(flipped).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(out, smooth * np.sign(flipped[0, 3] / smooth[0, 3]), atol=0)  # the smooth series
    # the input is not modified, time runs along the first axis of deeper batches, short series pass through
    assert np.any(np.sum(flipped[1:] * flipped[:-1], axis=1) < 0)
    deep = quat_continuous(np.stack([flipped, -flipped], axis=1))
    np.testing.assert_allclose(deep[:, 0], out, atol=0)
    np.testing.assert_allclose(deep[:, 1], -out, atol=0)
    np.testing.assert_allclose(quat_continuous(flipped[:1]), flipped[:1], atol=0)
    with pytest.raises(GeometryError, match=r"time series must have shape \(N, \.\.\., 4\)"):
        quat_continuous(np.array([0, 0, 0, 1.0]))


def test_quat_log_delta_is_scipys_body_frame_rotation_vector(rng: np.random.Generator) -> None:
    q0, q1 = _quats(rng), _quats(rng)
    ref = (Rotation.from_quat(q0).inv() * Rotation.from_quat(q1)).as_rotvec()
    out = quat_log_delta(_non_unit(rng, q0), _non_unit(rng, q1))  # any norm, any hemisphere
    assert out.shape == (N, 3)
    np.testing.assert_allclose(out, ref, atol=1e-9)
    assert np.all(np.linalg.norm(out, axis=1) <= np.pi + 1e-12)
    # body frame: q1 = q0 * exp(delta), so a rotation about q0's own x axis gives (angle, 0, 0)
    step = Rotation.from_rotvec([0.3, 0.0, 0.0]).as_quat()
    np.testing.assert_allclose(quat_log_delta(q0, quat_multiply(q0, step)), np.tile([0.3, 0, 0], (N, 1)), atol=1e-12)
    # tiny and zero rotations (the small-angle branch), and broadcasting / deeper batches
    tiny = rng.normal(0, 1e-10, (N, 3))
    q_t = quat_multiply(q0, Rotation.from_rotvec(tiny).as_quat())
    np.testing.assert_allclose(quat_log_delta(q0, q_t), tiny, atol=1e-15)
    np.testing.assert_allclose(quat_log_delta(q0, -q0), 0.0, atol=1e-12)
    np.testing.assert_allclose(quat_log_delta(q0[0], q1), (Rotation.from_quat(q0[0]).inv()
                                                           * Rotation.from_quat(q1)).as_rotvec(), atol=1e-9)
    np.testing.assert_allclose(quat_log_delta(q0.reshape(20, 100, 4), q1.reshape(20, 100, 4)).reshape(N, 3), ref,
                               atol=1e-9)
    # divided by the time step it is the body angular velocity of a constant-rate motion
    omega = np.array([0.4, -0.2, 1.1])
    tt = np.linspace(0, 3, 301)
    track = quat_multiply(q0[0], Rotation.from_rotvec(np.outer(tt, omega)).as_quat())
    np.testing.assert_allclose(quat_log_delta(track[:-1], track[1:]) / np.diff(tt)[:, None],
                               np.tile(omega, (300, 1)), atol=1e-9)
    with pytest.raises(GeometryError, match="zero or non-finite norm"):
        quat_log_delta(np.zeros((2, 4)), q1[:2])
