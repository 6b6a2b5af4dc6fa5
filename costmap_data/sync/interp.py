"""Pose interpolation at arbitrary stamps: cubic Hermite position, slerp attitude, never extrapolated.

A pose track is a time series of ``F←base_link`` poses (``F`` is ``map`` or ``odom``): positions ``(N, 3)`` m in
``F``, quaternions ``(N, 4)`` xyzw, optionally world-frame velocities ``(N, 3)`` m/s in ``F`` and body angular
velocities ``(N, 3)`` rad/s. At each query stamp the two samples that bracket it give

- the position by cubic Hermite interpolation with the sample velocities as end tangents (exact for motion
  that is cubic in time between samples; velocities default to second-order finite differences of the
  positions when the track has none), and its derivative as the velocity at the stamp;
- the attitude by slerp (shortest arc), the body angular velocity linearly;
- the quality: ``gap_ns`` (time between the bracketing samples) and ``nearest_ns`` (time to the nearer one).

Stamps outside ``[first, last]`` are not extrapolated: they come back NaN with ``inside = False``. A track whose
stamps step backwards (a clock jump) is split into monotonic segments; a stamp covered by two segments, or lying
between segments, is ambiguous and comes back NaN with ``jump = True`` instead of being interpolated across.
Everything is vectorised with ``np.searchsorted``; there is no per-stamp Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from costmap_data.errors import SyncError
from costmap_data.geometry.rotations import quat_log_delta, quat_slerp
from costmap_data.types import F64, I64


@dataclass(frozen=True)
class PoseTrack:
    """Pose samples ``F←base_link`` in time order (see the module docstring for shapes, units and frames)."""

    stamp_ns: I64
    position: F64
    quaternion: F64
    velocity: F64 | None = None
    angular_velocity: F64 | None = None

    def __post_init__(self) -> None:
        n = len(self.stamp_ns)
        shapes = {"position": (self.position, 3), "quaternion": (self.quaternion, 4)}
        if self.velocity is not None:
            shapes["velocity"] = (self.velocity, 3)
        if self.angular_velocity is not None:
            shapes["angular_velocity"] = (self.angular_velocity, 3)
        for name, (arr, width) in shapes.items():
            if np.shape(arr) != (n, width):
                raise SyncError(f"pose track {name} has shape {np.shape(arr)}, expected ({n}, {width})")
        if n < 2:
            raise SyncError(f"a pose track needs at least 2 samples to interpolate, got {n}")

    def __len__(self) -> int:
        return len(self.stamp_ns)

    def subset(self, index: slice | NDArray[np.intp]) -> PoseTrack:
        """The samples at ``index`` (a slice or an index array), as a new track."""
        return PoseTrack(
            stamp_ns=self.stamp_ns[index],
            position=self.position[index],
            quaternion=self.quaternion[index],
            velocity=None if self.velocity is None else self.velocity[index],
            angular_velocity=None if self.angular_velocity is None else self.angular_velocity[index],
        )


@dataclass(frozen=True)
class Interpolated:
    """Poses at ``M`` query stamps; rows with ``inside`` False or ``jump`` True are NaN.

    ``position`` (M, 3) m and ``velocity`` (M, 3) m/s in the track's frame, ``quaternion`` (M, 4) xyzw
    ``F←base_link``, ``angular_velocity`` (M, 3) rad/s body frame, ``gap_ns`` (M,) time between the bracketing
    samples (-1 where there is no bracket), ``nearest_ns`` (M,) time to the nearest sample, ``inside`` (M,)
    within the track's time range, ``jump`` (M,) ambiguous because of a backward clock step.
    """

    position: F64
    quaternion: F64
    velocity: F64
    angular_velocity: F64
    gap_ns: I64
    nearest_ns: I64
    inside: NDArray[np.bool_]
    jump: NDArray[np.bool_]

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Rows that hold an interpolated pose (inside the range and not at a time jump)."""
        return self.inside & ~self.jump


def finite_difference(stamp_ns: I64, values: F64) -> F64:
    """Time derivative ``(N, D)`` of samples ``(N, D)`` at strictly increasing, possibly uneven stamps.

    Second-order differences for non-uniform spacing: central inside, three-point one-sided at the two ends
    (first-order with only two samples). Units: ``values`` per second.
    """
    t = (np.asarray(stamp_ns, dtype=np.int64) - int(stamp_ns[0])).astype(np.float64) * 1e-9
    v = np.asarray(values, dtype=np.float64)
    out = np.empty_like(v)
    if len(t) < 2:
        return np.zeros_like(v)
    out[0] = (v[1] - v[0]) / (t[1] - t[0])
    out[-1] = (v[-1] - v[-2]) / (t[-1] - t[-2])
    if len(t) > 2:
        a, b = t[1] - t[0], t[2] - t[1]
        out[0] = -(2 * a + b) / (a * (a + b)) * v[0] + (a + b) / (a * b) * v[1] - a / (b * (a + b)) * v[2]
        a, b = t[-1] - t[-2], t[-2] - t[-3]
        out[-1] = (2 * a + b) / (a * (a + b)) * v[-1] - (a + b) / (a * b) * v[-2] + a / (b * (a + b)) * v[-3]
        h0 = (t[1:-1] - t[:-2])[:, None]
        h1 = (t[2:] - t[1:-1])[:, None]
        out[1:-1] = (
            -h1 / (h0 * (h0 + h1)) * v[:-2]
            + (h1 - h0) / (h0 * h1) * v[1:-1]
            + h0 / (h1 * (h0 + h1)) * v[2:]
        )
    return out


def angular_velocity_from_quaternions(stamp_ns: I64, quaternion: F64) -> F64:
    """Body angular velocity ``(N, 3)`` rad/s from consecutive attitudes (mean of the adjacent intervals)."""
    t = np.asarray(stamp_ns, dtype=np.int64)
    dt = np.diff(t).astype(np.float64) * 1e-9
    rates = quat_log_delta(quaternion[:-1], quaternion[1:]) / dt[:, None]
    out = np.empty((len(t), 3))
    out[0] = rates[0]
    out[-1] = rates[-1]
    out[1:-1] = 0.5 * (rates[:-1] + rates[1:])
    return out


def segments(stamp_ns: I64) -> list[slice]:
    """Split sample indices at backward (or repeated) steps of ``stamp_ns`` into strictly increasing runs."""
    t = np.asarray(stamp_ns, dtype=np.int64)
    cuts = np.flatnonzero(np.diff(t) <= 0) + 1
    bounds = np.concatenate([[0], cuts, [len(t)]])
    return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]


def _interp_monotonic(track: PoseTrack, query_ns: I64) -> tuple[F64, F64, F64, F64, I64, I64, NDArray[np.bool_]]:
    t = track.stamp_ns
    n = len(t)
    inside = (query_ns >= t[0]) & (query_ns <= t[-1])
    left = np.clip(np.searchsorted(t, query_ns, side="right") - 1, 0, n - 2)
    right = left + 1
    t0 = t[left]
    gap = t[right] - t0
    h = gap.astype(np.float64) * 1e-9
    s = (query_ns - t0).astype(np.float64) / gap.astype(np.float64)
    vel = track.velocity if track.velocity is not None else finite_difference(t, track.position)
    p0, p1 = track.position[left], track.position[right]
    m0, m1 = vel[left] * h[:, None], vel[right] * h[:, None]
    s1 = s[:, None]
    s2, s3 = s1 * s1, s1 * s1 * s1
    pos = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s1) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1
    dpos = ((6 * s2 - 6 * s1) * p0 + (3 * s2 - 4 * s1 + 1) * m0 + (-6 * s2 + 6 * s1) * p1 + (3 * s2 - 2 * s1) * m1)
    velocity = dpos / h[:, None]
    quat = quat_slerp(track.quaternion[left], track.quaternion[right], s)
    omega = (
        track.angular_velocity
        if track.angular_velocity is not None
        else angular_velocity_from_quaternions(t, track.quaternion)
    )
    ang = (1 - s1) * omega[left] + s1 * omega[right]
    nearest = np.minimum(np.abs(query_ns - t0), np.abs(t[right] - query_ns))
    nearest = np.where(inside, nearest, np.minimum(np.abs(query_ns - t[0]), np.abs(query_ns - t[-1])))
    gap = np.where(inside, gap, -1)
    return pos, quat, velocity, ang, gap.astype(np.int64), nearest.astype(np.int64), inside


def interpolate(track: PoseTrack, query_ns: I64) -> Interpolated:
    """Poses of ``track`` at ``query_ns`` (M,) int64 ns: Hermite position, slerp attitude, no extrapolation.

    Backward steps in ``track.stamp_ns`` split it into segments; stamps that two segments cover, or that fall
    between segments, are flagged ``jump`` and left NaN rather than interpolated across the jump.
    """
    query = np.asarray(query_ns, dtype=np.int64)
    m = len(query)
    pos = np.full((m, 3), np.nan)
    quat = np.full((m, 4), np.nan)
    vel = np.full((m, 3), np.nan)
    ang = np.full((m, 3), np.nan)
    gap = np.full(m, -1, dtype=np.int64)
    nearest = np.full(m, np.iinfo(np.int64).max, dtype=np.int64)
    cover = np.zeros(m, dtype=np.int64)
    parts = [track.subset(sl) for sl in segments(track.stamp_ns)]
    parts = [p for p in parts if len(p.stamp_ns) >= 2] if len(parts) > 1 else parts
    for part in parts:
        if len(part.stamp_ns) < 2:
            raise SyncError("a pose track needs at least 2 increasing samples to interpolate")
        p, q, v, w, g, nr, ins = _interp_monotonic(part, query)
        cover += ins
        pos[ins], quat[ins], vel[ins], ang[ins], gap[ins] = p[ins], q[ins], v[ins], w[ins], g[ins]
        nearest = np.minimum(nearest, nr)
    lo = min(int(p.stamp_ns[0]) for p in parts)
    hi = max(int(p.stamp_ns[-1]) for p in parts)
    within = (query >= lo) & (query <= hi)
    jump = (cover > 1) | (within & (cover == 0))
    inside = within
    bad = jump | ~inside
    for arr in (pos, quat, vel, ang):
        arr[bad] = np.nan
    gap[bad] = -1
    return Interpolated(pos, quat, vel, ang, gap, nearest, inside, jump)
