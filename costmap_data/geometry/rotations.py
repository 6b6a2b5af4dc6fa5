"""Rotations and rigid transforms, batched over leading axes, float64.

Conventions (docs/ARCHITECTURE.md): quaternions in ROS order ``(x, y, z, w)``; Euler angles ``(roll, pitch, yaw)``
in radians, intrinsic Z-Y-X as ROS ``tf``: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``. A transform ``a_T_b`` is a
4x4 matrix that maps homogeneous points of frame ``b`` to frame ``a``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from costmap_data.geometry.errors import GeometryError
from costmap_data.types import F64


def _last(a: ArrayLike, n: int, name: str) -> F64:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise GeometryError(f"{name} must have shape (..., {n}), got {arr.shape}")
    return arr


def _mat(a: ArrayLike, n: int, name: str) -> F64:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-2:] != (n, n):
        raise GeometryError(f"{name} must have shape (..., {n}, {n}), got {arr.shape}")
    return arr


def quat_normalize(q: ArrayLike) -> F64:
    """Unit quaternions ``(..., 4)`` xyzw; raises on zero-norm input."""
    q = _last(q, 4, "quaternion")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-12) or not np.all(np.isfinite(norm)):
        raise GeometryError("quaternion has zero or non-finite norm")
    return q / norm


def quat_from_rpy(rpy: ArrayLike) -> F64:
    """Quaternions ``(..., 4)`` xyzw of Euler angles ``(..., 3)`` (roll, pitch, yaw) rad, intrinsic Z-Y-X."""
    rpy = _last(rpy, 3, "rpy")
    hr, hp, hy = rpy[..., 0] / 2, rpy[..., 1] / 2, rpy[..., 2] / 2
    cr, sr, cp, sp, cy, sy = np.cos(hr), np.sin(hr), np.cos(hp), np.sin(hp), np.cos(hy), np.sin(hy)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


def rot_from_quat(q: ArrayLike) -> F64:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` xyzw (normalised first)."""
    x, y, z, w = np.moveaxis(quat_normalize(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def rot_from_rpy(rpy: ArrayLike) -> F64:
    """Rotation matrices ``(..., 3, 3)`` = Rz(yaw) Ry(pitch) Rx(roll) of ``rpy`` ``(..., 3)`` rad."""
    rpy = _last(rpy, 3, "rpy")
    cr, sr = np.cos(rpy[..., 0]), np.sin(rpy[..., 0])
    cp, sp = np.cos(rpy[..., 1]), np.sin(rpy[..., 1])
    cy, sy = np.cos(rpy[..., 2]), np.sin(rpy[..., 2])
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
            np.stack([-sp, cp * sr, cp * cr], axis=-1),
        ],
        axis=-2,
    )


def rpy_from_rot(R: ArrayLike) -> F64:
    """Euler angles ``(..., 3)`` (roll, pitch, yaw) rad of rotation matrices ``(..., 3, 3)``.

    Pitch is in [-pi/2, pi/2]; at gimbal lock (|pitch| = pi/2) roll is set to 0 and yaw absorbs it.
    """
    R = _mat(R, 3, "rotation matrix")
    cp = np.hypot(R[..., 0, 0], R[..., 1, 0])
    lock = cp < 1e-9
    roll = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    # atan2 of the first column keeps full precision near +-pi/2, where arcsin would not.
    pitch = np.arctan2(-R[..., 2, 0], cp)
    return np.stack([roll, pitch, yaw], axis=-1)


def rpy_from_quat(q: ArrayLike) -> F64:
    """Euler angles ``(..., 3)`` (roll, pitch, yaw) rad of quaternions ``(..., 4)`` xyzw."""
    return rpy_from_rot(rot_from_quat(q))


def quat_from_rot(R: ArrayLike) -> F64:
    """Quaternions ``(..., 4)`` xyzw with ``w >= 0`` of rotation matrices ``(..., 3, 3)`` (Shepperd's method)."""
    R = _mat(R, 3, "rotation matrix")
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    trace = m00 + m11 + m22
    # Four candidate formulas; pick per element the one with the largest (best-conditioned) pivot.
    cands = np.stack(
        [
            np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1],
                      1 + trace], axis=-1),
            np.stack([1 + m00 - m11 - m22, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0],
                      R[..., 2, 1] - R[..., 1, 2]], axis=-1),
            np.stack([R[..., 0, 1] + R[..., 1, 0], 1 - m00 + m11 - m22, R[..., 1, 2] + R[..., 2, 1],
                      R[..., 0, 2] - R[..., 2, 0]], axis=-1),
            np.stack([R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1 - m00 - m11 + m22,
                      R[..., 1, 0] - R[..., 0, 1]], axis=-1),
        ],
        axis=-2,
    )  # (..., 4 candidates, 4 xyzw)
    pivots = np.stack([trace, m00, m11, m22], axis=-1)
    best = np.argmax(pivots, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_multiply(q1: ArrayLike, q2: ArrayLike) -> F64:
    """Hamilton product ``q1 * q2`` (xyzw, broadcast): the rotation ``R(q1) @ R(q2)``."""
    x1, y1, z1, w1 = np.moveaxis(_last(q1, 4, "q1"), -1, 0)
    x2, y2, z2, w2 = np.moveaxis(_last(q2, 4, "q2"), -1, 0)
    return np.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> F64:
    """Conjugate (inverse of a unit quaternion) ``(..., 4)`` xyzw."""
    q = _last(q, 4, "quaternion")
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike) -> F64:
    """Spherical linear interpolation along the shortest path, broadcast over leading axes.

    ``q0``, ``q1``: ``(..., 4)`` xyzw; ``t``: ``(...)`` in [0, 1] (0 gives ``q0``). Returns unit quaternions.
    """
    a = quat_normalize(q0)
    b = quat_normalize(q1)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)  # shortest path: q and -q are the same rotation
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-9
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1 - t, np.sin((1 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    out = w0 * a + w1 * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def se3(R: ArrayLike, t: ArrayLike) -> F64:
    """Homogeneous transforms ``(..., 4, 4)`` from rotations ``(..., 3, 3)`` and translations ``(..., 3)``."""
    R = _mat(R, 3, "R")
    t = _last(t, 3, "t")
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_se3(T: ArrayLike) -> F64:
    """Inverse ``b_T_a`` ``(..., 4, 4)`` of rigid transforms ``a_T_b`` (uses R^T, exact for rotations)."""
    T = _mat(T, 4, "T")
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return se3(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def transform_points(a_T_b: ArrayLike, points_b: ArrayLike) -> F64:
    """Apply ``a_T_b`` ``(4, 4)`` (or broadcastable ``(..., 4, 4)``) to points ``(..., 3)`` of frame b."""
    T = _mat(a_T_b, 4, "a_T_b")
    p = _last(points_b, 3, "points")
    return np.einsum("...ij,...j->...i", T[..., :3, :3], p) + T[..., :3, 3]


def pose_matrix(position: ArrayLike, attitude: ArrayLike) -> F64:
    """``map_T_base`` ``(..., 4, 4)`` from a position ``(..., 3)`` m and an attitude.

    ``attitude`` is either Euler angles ``(..., 3)`` (roll, pitch, yaw) rad or a quaternion ``(..., 4)`` xyzw,
    told apart by the size of its last axis.
    """
    att = np.asarray(attitude, dtype=np.float64)
    if att.ndim >= 1 and att.shape[-1] == 3:
        R = rot_from_rpy(att)
    elif att.ndim >= 1 and att.shape[-1] == 4:
        R = rot_from_quat(att)
    else:
        raise GeometryError(f"attitude must be rpy (..., 3) or a quaternion (..., 4), got shape {att.shape}")
    return se3(R, position)


# --- Kernels added for the sync stage, which runs them on whole runs (vectorised, no per-sample loops). ---


def quat_rotate(q: ArrayLike, v: ArrayLike) -> F64:
    """Rotate vectors ``v`` ``(..., 3)`` by quaternions ``q`` ``(..., 4)`` xyzw, broadcast: ``R(q) @ v``.

    For ``q`` = ``F←B`` (e.g. ``map←base_link``) this maps vectors expressed in ``B`` into ``F``; rotate by
    :func:`quat_conjugate` for ``F`` to ``B``. ``q`` must be unit: it is not normalised here (the caller's
    quaternions already are, and this runs on whole runs), so normalise first with :func:`quat_normalize`.
    """
    q = _last(q, 4, "quaternion")
    v = _last(v, 3, "vector")
    u = q[..., :3]
    t = 2.0 * np.cross(u, v)
    return v + q[..., 3:] * t + np.cross(u, t)


def quat_from_yaw(yaw: ArrayLike) -> F64:
    """Quaternions ``(..., 4)`` xyzw of rotations by ``yaw`` ``(...)`` rad about the frame's +z axis.

    Positive yaw turns +x towards +y (counter-clockwise seen from above), as :func:`quat_from_rpy` with zero roll
    and pitch. No wrapping: ``w = cos(yaw / 2)`` is negative for ``|yaw| > pi`` (the same rotation).
    """
    yaw = np.asarray(yaw, dtype=np.float64)
    zero = np.zeros_like(yaw)
    return np.stack([zero, zero, np.sin(yaw / 2), np.cos(yaw / 2)], axis=-1)


def quat_continuous(q: ArrayLike) -> F64:
    """A copy of the time series ``q`` ``(N, ..., 4)`` xyzw with signs flipped along the first (time) axis.

    Each sample is negated where needed so that consecutive samples lie in the same hemisphere
    (``q[k] · q[k-1] >= 0``); ``q[0]`` is kept. Rotations are unchanged (``q`` and ``-q`` are the same one); this
    makes the components continuous for interpolation and smoothing. NaN samples are passed through unflipped.
    """
    q = _last(q, 4, "quaternion")
    if q.ndim < 2:
        raise GeometryError(f"quaternion time series must have shape (N, ..., 4), got {q.shape}")
    flips = np.zeros(q.shape[:-1], dtype=bool)  # flips[k]: q[k] lies opposite q[k-1]
    np.less(np.einsum("...i,...i->...", q[1:], q[:-1]), 0.0, out=flips[1:])
    odd = np.logical_xor.accumulate(flips, axis=0)  # an odd number of flips so far: negate
    return np.where(odd[..., None], -q, q)


def quat_log_delta(q0: ArrayLike, q1: ArrayLike) -> F64:
    """Rotation vectors ``(..., 3)`` rad of ``q0⁻¹ ⊗ q1`` for quaternions ``q0``, ``q1`` ``(..., 4)`` xyzw, broadcast.

    With ``q0`` = ``W←B0`` and ``q1`` = ``W←B1`` this is the rotation ``B0←B1`` expressed in ``B0`` (the body frame
    of ``q0``): axis times angle, angle in ``[0, pi]`` (the shorter way round, whatever the signs of the inputs).
    Divided by the time between two attitudes it is the mean body angular velocity. Inputs are normalised first.
    """
    d = quat_multiply(quat_conjugate(quat_normalize(q0)), quat_normalize(q1))
    d = np.where(d[..., 3:] < 0, -d, d)
    vec = d[..., :3]
    n = np.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(n, d[..., 3:])
    # angle / sin(angle / 2) -> 2 as the angle -> 0 (and |vec| = sin(angle / 2))
    scale = np.where(n > 1e-12, angle / np.where(n > 1e-12, n, 1.0), 2.0)
    return vec * scale
