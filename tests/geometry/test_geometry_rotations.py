"""Rotations against scipy.spatial.transform.Rotation (ROS xyzw order, intrinsic Z-Y-X rpy)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from costmap_data.geometry.errors import GeometryError
from costmap_data.geometry.rotations import (
    invert_se3,
    pose_matrix,
    quat_from_rot,
    quat_from_rpy,
    quat_multiply,
    quat_slerp,
    rot_from_quat,
    rot_from_rpy,
    rpy_from_quat,
    se3,
    transform_points,
)

RNG = np.random.default_rng(7)


def _rpy(n: int) -> np.ndarray:
    return np.column_stack([RNG.uniform(-np.pi, np.pi, n), RNG.uniform(-1.5, 1.5, n), RNG.uniform(-np.pi, np.pi, n)])


def test_quat_from_rpy_matches_scipy_intrinsic_zyx() -> None:
    rpy = _rpy(200)
    ref = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_quat()  # scalar-last xyzw
    q = quat_from_rpy(rpy)
    # q and -q are the same rotation
    sign = np.sign(np.sum(q * ref, axis=1, keepdims=True))
    np.testing.assert_allclose(q * sign, ref, atol=1e-12)
    np.testing.assert_allclose(rot_from_rpy(rpy), Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix(), atol=1e-12)


def test_rpy_matrix_is_rz_ry_rx() -> None:
    r, p, y = 0.3, -0.2, 1.1
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    np.testing.assert_allclose(rot_from_rpy([r, p, y]), Rz @ Ry @ Rx, atol=1e-14)
    np.testing.assert_allclose(rot_from_quat(quat_from_rpy([r, p, y])), Rz @ Ry @ Rx, atol=1e-14)


def test_rpy_round_trip_and_batch_shapes() -> None:
    rpy = _rpy(60).reshape(3, 20, 3)
    q = quat_from_rpy(rpy)
    assert q.shape == (3, 20, 4)
    np.testing.assert_allclose(rpy_from_quat(q), rpy, atol=1e-10)
    assert rot_from_quat(q).shape == (3, 20, 3, 3)


def test_rot_quat_round_trip_against_scipy() -> None:
    R = Rotation.random(500, random_state=3)
    q = quat_from_rot(R.as_matrix())
    ref = R.as_quat()
    ref = np.where(ref[:, 3:] < 0, -ref, ref)
    np.testing.assert_allclose(q, ref, atol=1e-12)
    assert np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(rot_from_quat(q), R.as_matrix(), atol=1e-12)
    # near-180-degree rotations (trace ~ -1) are where naive formulas fail
    for axis in np.eye(3):
        Rpi = Rotation.from_rotvec(axis * (np.pi - 1e-9)).as_matrix()
        np.testing.assert_allclose(rot_from_quat(quat_from_rot(Rpi)), Rpi, atol=1e-9)


def test_quat_multiply_composes_rotations() -> None:
    a, b = Rotation.random(50, random_state=1), Rotation.random(50, random_state=2)
    q = quat_multiply(a.as_quat(), b.as_quat())
    np.testing.assert_allclose(rot_from_quat(q), (a * b).as_matrix(), atol=1e-12)


def test_slerp_matches_scipy_and_takes_shortest_path() -> None:
    from scipy.spatial.transform import Slerp

    a, b = Rotation.random(random_state=4), Rotation.random(random_state=5)
    t = np.linspace(0, 1, 11)
    ref = Slerp([0, 1], Rotation.concatenate([a, b]))(t).as_matrix()
    # give q1 with the "long way" sign: slerp must still take the short path
    q0 = a.as_quat()
    q1 = b.as_quat()
    q1 = -q1 if np.dot(q0, q1) > 0 else q1
    got = rot_from_quat(quat_slerp(np.broadcast_to(q0, (11, 4)), np.broadcast_to(q1, (11, 4)), t))
    np.testing.assert_allclose(got, ref, atol=1e-10)
    # identical inputs (sin(theta) = 0) stay finite
    np.testing.assert_allclose(quat_slerp(q0, q0, 0.3), q0 / np.linalg.norm(q0), atol=1e-12)


def test_se3_inverse_and_pose_matrix() -> None:
    R = Rotation.random(20, random_state=6).as_matrix()
    t = RNG.normal(size=(20, 3))
    T = se3(R, t)
    np.testing.assert_allclose(invert_se3(T) @ T, np.broadcast_to(np.eye(4), (20, 4, 4)), atol=1e-12)
    rpy = _rpy(20)
    Tq = pose_matrix(t, quat_from_rpy(rpy))
    Tr = pose_matrix(t, rpy)
    np.testing.assert_allclose(Tq, Tr, atol=1e-12)
    p = RNG.normal(size=(20, 3))
    np.testing.assert_allclose(transform_points(Tr, p), np.einsum("nij,nj->ni", Tr[:, :3, :3], p) + t, atol=1e-12)


def test_bad_shapes_raise_geometry_error() -> None:
    with pytest.raises(GeometryError, match=r"\(\.\.\., 3\)"):
        quat_from_rpy([1.0, 2.0])
    with pytest.raises(GeometryError, match="zero"):
        rot_from_quat([0, 0, 0, 0])
    with pytest.raises(GeometryError, match="attitude"):
        pose_matrix([0, 0, 0], [1, 2])
