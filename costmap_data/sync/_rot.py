"""Vectorised quaternion helpers used by the sync stage (private to :mod:`costmap_data.sync`).

Quaternions are ROS order ``(x, y, z, w)``, float64, shape ``(..., 4)``; Euler angles are ``(roll, pitch, yaw)``
radians, intrinsic Z-Y-X (``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``), as in ``docs/ARCHITECTURE.md``. These are small
numpy kernels (no per-sample Python loops) so that a whole run's camera stamps are processed in one call;
``scipy.spatial.transform.Rotation`` is the reference they are tested against.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def normalize(q: F64) -> F64:
    """Unit quaternions ``(..., 4)``."""
    q = np.asarray(q, dtype=np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def conj(q: F64) -> F64:
    """Inverse of unit quaternions ``(..., 4)``."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def mul(a: F64, b: F64) -> F64:
    """Hamilton product ``a ⊗ b`` (rotation ``b`` first, then ``a``), broadcasting over leading axes."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def rotate(q: F64, v: F64) -> F64:
    """Rotate vectors ``v`` ``(..., 3)`` by unit quaternions ``q`` ``(..., 4)`` (``R(q) @ v``)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = q[..., :3]
    w = q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def to_matrix(q: F64) -> F64:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)``."""
    q = normalize(q)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def from_matrix(m: F64) -> F64:
    """Unit quaternions ``(..., 4)`` of rotation matrices ``(..., 3, 3)`` (via scipy, robust branch choice)."""
    from scipy.spatial.transform import Rotation

    m = np.asarray(m, dtype=np.float64)
    flat = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat()
    return flat.reshape(m.shape[:-2] + (4,))


def from_yaw(yaw: F64) -> F64:
    """Quaternions ``(..., 4)`` of rotations by ``yaw`` radians about z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    zero = np.zeros_like(yaw)
    return np.stack([zero, zero, np.sin(yaw / 2), np.cos(yaw / 2)], axis=-1)


def rpy(q: F64) -> F64:
    """``(roll, pitch, yaw)`` ``(..., 3)`` radians of unit quaternions (intrinsic Z-Y-X, yaw in (-π, π])."""
    q = normalize(q)
    x, y, z, w = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def from_rpy(r: F64) -> F64:
    """Unit quaternions of ``(roll, pitch, yaw)`` ``(..., 3)`` radians (intrinsic Z-Y-X)."""
    r = np.asarray(r, dtype=np.float64)
    cr, sr = np.cos(r[..., 0] / 2), np.sin(r[..., 0] / 2)
    cp, sp = np.cos(r[..., 1] / 2), np.sin(r[..., 1] / 2)
    cy, sy = np.cos(r[..., 2] / 2), np.sin(r[..., 2] / 2)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


def continuous(q: F64) -> F64:
    """Flip signs along the first axis so consecutive quaternions lie in the same hemisphere (``q·q' ≥ 0``)."""
    q = np.array(q, dtype=np.float64, copy=True)
    if len(q) < 2:
        return q
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    flips = np.concatenate([[False], dots < 0])
    sign = np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)
    return q * sign[:, None]


def slerp(q0: F64, q1: F64, s: F64) -> F64:
    """Spherical linear interpolation between paired unit quaternions ``q0``, ``q1`` ``(M, 4)`` at ``s`` ``(M,)``.

    The shorter arc is taken (``q1`` is negated where ``q0·q1 < 0``); near-identical pairs fall back to a
    normalised linear blend, which is exact to float64 rounding there.
    """
    q0 = normalize(q0)
    q1 = normalize(q1)
    s = np.asarray(s, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-6
    sin_t = np.where(small, 1.0, np.sin(theta))
    w0 = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / sin_t)
    w1 = np.where(small, s, np.sin(s * theta) / sin_t)
    return normalize(w0 * q0 + w1 * q1)


def log_delta(q0: F64, q1: F64) -> F64:
    """Rotation vectors ``(M, 3)`` of ``q0⁻¹ ⊗ q1`` (body-frame rotation from ``q0`` to ``q1``), radians."""
    d = mul(conj(normalize(q0)), normalize(q1))
    d = np.where(d[..., 3:] < 0, -d, d)
    vec = d[..., :3]
    n = np.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(n, d[..., 3:])
    scale = np.where(n > 1e-12, angle / np.where(n > 1e-12, n, 1.0), 2.0)
    return vec * scale
