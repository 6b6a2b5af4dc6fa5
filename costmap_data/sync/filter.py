"""GPS + IMU fusion when the log has no state estimate: a linear Kalman filter with an RTS smoother.

Model (per map axis ``x``, ``y``, ``z`` independently; state ``[p, v]`` of the ``base_link`` origin in ``map``):

- attitude is taken from the IMU, not estimated: ``map_R_base = Rz(δ) · W_R_imu · imu_R_base``, where
  ``W_R_imu`` is the IMU's own orientation output (its world frame ``W`` is gravity aligned but its yaw reference
  may differ from ``map`` by a constant ``δ``) and ``imu_R_base`` comes from the rig extrinsics. ``δ`` is
  estimated once by least squares: within windows of ``window_s`` the GPS track equals ``p0 + v0 t`` plus the
  IMU's double-integrated specific force rotated by ``Rz(δ)`` (see :func:`estimate_yaw_offset`);
- process: the IMU specific force ``f`` drives the state, ``a = map_R_imu f − (0, 0, g)``;
  ``p' = p + v dt + a dt²/2``, ``v' = v + a dt``, with white acceleration noise of spectral density
  ``accel_noise`` (m/s²/√Hz): ``Q = q² [[dt³/3, dt²/2], [dt²/2, dt]]``. Lever-arm terms of the IMU offset from
  ``base_link`` (``ω̇×r + ω×(ω×r)``) and accelerometer biases are neglected (millimetres between 10 Hz fixes);
- measurement: a GPS fix (``status ≥ 0``) of the antenna, ``z = p + map_R_base · base_p_gps + n``, with
  ``n ~ N(0, σ²)`` from the fix's covariance diagonal (``default_sigma_m`` when unknown);
- the filter runs forward over the merged IMU/GPS time line and a Rauch–Tung–Striebel pass smooths it
  backwards, so each pose uses the fixes before and after it.

The result is a :class:`~costmap_data.sync.interp.PoseTrack` in ``map`` at the merged stamps (world velocities,
body angular rates from the gyro) plus the smoothed position σ. During GPS dropouts the smoother bridges with
the integrated IMU, which drifts; the stage flags those frames (``gps_dropout``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from costmap_data.errors import SyncError
from costmap_data.geometry.rotations import (
    quat_conjugate,
    quat_continuous,
    quat_from_rot,
    quat_from_yaw,
    quat_multiply,
    quat_normalize,
    quat_rotate,
)
from costmap_data.sync.interp import PoseTrack
from costmap_data.types import F64, I64

GRAVITY = 9.80665
"""Standard gravity, m/s² (the specific force of an IMU at rest is +g along the world z axis)."""


@dataclass(frozen=True)
class ImuSeries:
    """IMU samples: ``stamp_ns`` (N,), ``orientation`` (N, 4) xyzw ``W←imu``, ``angular_velocity`` (N, 3)
    rad/s and ``linear_acceleration`` (N, 3) m/s² (specific force), both in the IMU frame."""

    stamp_ns: I64
    orientation: F64
    angular_velocity: F64
    linear_acceleration: F64


@dataclass(frozen=True)
class GpsFixes:
    """Valid GPS antenna fixes in ``map``: ``stamp_ns`` (M,), ``position`` (M, 3) m, ``sigma`` (M, 3) m."""

    stamp_ns: I64
    position: F64
    sigma: F64


@dataclass(frozen=True)
class FusedTrack:
    """Smoothed poses (``track``, in ``map``), their position σ (N, 3) m, and the yaw offset δ (rad) used."""

    track: PoseTrack
    position_sigma: F64
    yaw_offset: float


def _imu_displacement_in_world(imu: ImuSeries, t: F64) -> F64:
    """Double integral (N, 3) m in ``W`` of the gravity-compensated specific force (trapezoid, zero start)."""
    acc = quat_rotate(imu.orientation, imu.linear_acceleration) - [0.0, 0.0, GRAVITY]
    h = np.diff(t)[:, None]
    v = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (acc[1:] + acc[:-1]) * h, axis=0)])
    return np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (v[1:] + v[:-1]) * h, axis=0)])


def estimate_yaw_offset(imu: ImuSeries, gps: GpsFixes, window_s: float = 3.0, *, imu_R_base: F64 | None = None,
                        base_p_gps: F64 | None = None) -> float:
    """Constant yaw δ (rad) between the IMU's world frame and ``map``, by least squares over windows.

    In each window of ``window_s`` the GPS positions satisfy ``p(t) = p0 + v0 t + Rz(δ) D(t)`` with ``D`` the
    IMU's double-integrated gravity-compensated specific force in ``W`` plus the antenna lever arm rotated into
    ``W`` (``W_R_imu · imu_R_base · base_p_gps``; both turn with ``Rz(δ)``). The per-window ``p0``, ``v0`` are
    eliminated by projecting out ``[1, t]``; the remaining linear problem in ``(cos δ, sin δ)`` is shared by all
    windows.
    """
    t0 = int(imu.stamp_ns[0])
    ti = ((imu.stamp_ns - t0) * 1e-9).astype(np.float64)
    tg = ((gps.stamp_ns - t0) * 1e-9).astype(np.float64)
    inside = (tg >= ti[0]) & (tg <= ti[-1])
    tg, pg = tg[inside], gps.position[inside, :2]
    d_all = _imu_displacement_in_world(imu, ti)
    if base_p_gps is not None:
        q_imu_base = quat_from_rot(np.eye(3) if imu_R_base is None else np.asarray(imu_R_base))
        q_w_base = quat_multiply(imu.orientation, q_imu_base)
        d_all = d_all + quat_rotate(q_w_base, np.broadcast_to(np.asarray(base_p_gps, float), d_all.shape))
    d = np.stack([np.interp(tg, ti, d_all[:, k]) for k in range(2)], axis=1)
    rows_a: list[F64] = []
    rows_b: list[F64] = []
    if len(tg) >= 2:
        edges = np.arange(tg[0], tg[-1] + window_s, window_s)
        which = np.searchsorted(edges, tg, side="right")
        for seg in np.unique(which):
            idx = np.flatnonzero(which == seg)
            if len(idx) < 5:
                continue
            ts = tg[idx] - tg[idx[0]]
            basis = np.stack([np.ones_like(ts), ts], axis=1)
            proj = np.eye(len(idx)) - basis @ np.linalg.pinv(basis)
            dx, dy = proj @ d[idx, 0], proj @ d[idx, 1]
            px, py = proj @ pg[idx, 0], proj @ pg[idx, 1]
            rows_a += [np.stack([dx, -dy], axis=1), np.stack([dy, dx], axis=1)]
            rows_b += [px, py]
    if not rows_a:
        raise SyncError(f"estimating the IMU yaw reference needs windows of at least 5 GPS fixes within "
                        f"{window_s:g} s; got {int(inside.sum())} fixes in the IMU's time range")
    a = np.concatenate(rows_a)
    b = np.concatenate(rows_b)
    if np.linalg.norm(a) < 1e-3:
        raise SyncError("the vehicle barely accelerates: the IMU yaw reference cannot be estimated",
                        hint="set the filter's yaw offset to 'zero' if the IMU reports map-aligned yaw")
    cs, *_ = np.linalg.lstsq(a, b, rcond=None)
    return float(np.arctan2(cs[1], cs[0]))


def fuse_gps_imu(
    imu: ImuSeries,
    gps: GpsFixes,
    *,
    imu_R_base: F64 | None = None,
    base_p_gps: F64 | None = None,
    accel_noise: float = 0.2,
    estimate_yaw: bool = True,
    yaw_offset: float = 0.0,
    window_s: float = 3.0,
) -> FusedTrack:
    """Smoothed ``map←base_link`` poses at the merged IMU and GPS stamps (model in the module docstring)."""
    n = len(imu.stamp_ns)
    if n < 2 or len(gps.stamp_ns) < 2:
        raise SyncError(f"GPS/IMU fusion needs at least 2 IMU samples and 2 GPS fixes, got {n} and "
                        f"{len(gps.stamp_ns)}")
    if np.any(np.diff(imu.stamp_ns) <= 0) or np.any(np.diff(gps.stamp_ns) <= 0):
        raise SyncError("GPS/IMU fusion needs strictly increasing IMU and GPS stamps (split time jumps first)")
    imu_R_base = np.eye(3) if imu_R_base is None else np.asarray(imu_R_base, dtype=np.float64)
    lever = np.zeros(3) if base_p_gps is None else np.asarray(base_p_gps, dtype=np.float64)
    delta = (estimate_yaw_offset(imu, gps, window_s, imu_R_base=imu_R_base, base_p_gps=lever)
             if estimate_yaw else float(yaw_offset))
    q_delta = quat_from_yaw(np.array(delta))
    q_map_imu = quat_multiply(q_delta, quat_continuous(quat_normalize(imu.orientation)))
    q_imu_base = quat_from_rot(imu_R_base)
    q_map_base = quat_continuous(quat_multiply(q_map_imu, q_imu_base))
    acc_imu = quat_rotate(q_map_imu, imu.linear_acceleration) - [0.0, 0.0, GRAVITY]

    # merged time line: every IMU stamp plus every GPS stamp inside the IMU range
    g_in = (gps.stamp_ns >= imu.stamp_ns[0]) & (gps.stamp_ns <= imu.stamp_ns[-1])
    g_ns = gps.stamp_ns[g_in]
    stamps = np.union1d(imu.stamp_ns, g_ns)
    t = (stamps - int(stamps[0])) * 1e-9
    ti = (imu.stamp_ns - int(stamps[0])) * 1e-9
    acc = np.stack([np.interp(t, ti, acc_imu[:, k]) for k in range(3)], axis=1)
    # position of the base from each antenna fix, using the IMU attitude at the fix
    from costmap_data.sync.interp import interpolate

    att = interpolate(PoseTrack(imu.stamp_ns, np.zeros((n, 3)), q_map_base), g_ns).quaternion
    z_base = gps.position[g_in] - quat_rotate(att, np.broadcast_to(lever, (len(g_ns), 3)))
    r_var = np.maximum(gps.sigma[g_in], 1e-4) ** 2
    meas_at = np.searchsorted(stamps, g_ns)

    k_n = len(stamps)
    zk = np.full((k_n, 3), np.nan)
    rk = np.full((k_n, 3), np.nan)
    zk[meas_at] = z_base
    rk[meas_at] = r_var
    dt = np.diff(t)
    q2 = accel_noise**2
    xs = np.empty((3, k_n, 2))
    ps = np.empty((3, k_n, 3))  # smoothed [Ppp, Ppv, Pvv]
    for axis in range(3):
        xs[axis], ps[axis] = _smooth_axis(dt.tolist(), acc[:, axis].tolist(), zk[:, axis].tolist(),
                                          rk[:, axis].tolist(), q2, float(z_base[0, axis]))
    ang_body = quat_rotate(quat_conjugate(q_imu_base)[None, :], imu.angular_velocity)  # base frame rates
    ang = np.stack([np.interp(t, ti, ang_body[:, k]) for k in range(3)], axis=1)
    quat = interpolate(PoseTrack(imu.stamp_ns, np.zeros((n, 3)), q_map_base), stamps).quaternion
    track = PoseTrack(stamps, xs[:, :, 0].T.copy(), quat, velocity=xs[:, :, 1].T.copy(), angular_velocity=ang)
    return FusedTrack(track=track, position_sigma=np.sqrt(ps[:, :, 0].T), yaw_offset=delta)


def _smooth_axis(dt: list[float], acc: list[float], z: list[float], r: list[float], q2: float,
                 p0: float) -> tuple[F64, F64]:
    """One axis of the constant-input Kalman filter + RTS smoother, in plain floats (2x2 symmetric P)."""
    k_n = len(acc)
    xp = np.empty((k_n, 2))
    pp = np.empty((k_n, 3))
    xf = np.empty((k_n, 2))
    pf = np.empty((k_n, 3))
    x0, x1 = p0, 0.0
    a, b, c = 100.0, 0.0, 100.0  # P = [[a, b], [b, c]]: vague prior on position and velocity
    for k in range(k_n):
        if k > 0:
            h = dt[k - 1]
            u = acc[k - 1]
            x0, x1 = x0 + x1 * h + 0.5 * u * h * h, x1 + u * h
            a, b, c = (a + 2 * h * b + h * h * c + q2 * h**3 / 3, b + h * c + q2 * h * h / 2, c + q2 * h)
        xp[k] = (x0, x1)
        pp[k] = (a, b, c)
        zk = z[k]
        if zk == zk:  # not NaN: a fix at this stamp
            s = a + r[k]
            g0, g1 = a / s, b / s
            innov = zk - x0
            x0, x1 = x0 + g0 * innov, x1 + g1 * innov
            a, b, c = (1 - g0) * a, (1 - g0) * b, c - g1 * b
        xf[k] = (x0, x1)
        pf[k] = (a, b, c)
    xs = xf.copy()
    ps = pf.copy()
    for k in range(k_n - 2, -1, -1):
        h = dt[k]
        fa, fb, fc = pf[k]
        na, nb, nc = pp[k + 1]
        # C = Pf F^T Pp^-1 with F = [[1, h], [0, 1]]
        m00, m01 = fa + h * fb, fb
        m10, m11 = fb + h * fc, fc
        det = na * nc - nb * nb
        i00, i01, i11 = nc / det, -nb / det, na / det
        c00, c01 = m00 * i00 + m01 * i01, m00 * i01 + m01 * i11
        c10, c11 = m10 * i00 + m11 * i01, m10 * i01 + m11 * i11
        d0 = xs[k + 1, 0] - xp[k + 1, 0]
        d1 = xs[k + 1, 1] - xp[k + 1, 1]
        xs[k, 0] = xf[k, 0] + c00 * d0 + c01 * d1
        xs[k, 1] = xf[k, 1] + c10 * d0 + c11 * d1
        sa, sb, sc = ps[k + 1]
        ea, eb, ec = sa - na, sb - nb, sc - nc
        # P_s = P_f + C E C^T
        t00, t01 = c00 * ea + c01 * eb, c00 * eb + c01 * ec
        t10, t11 = c10 * ea + c11 * eb, c10 * eb + c11 * ec
        ps[k] = (fa + t00 * c00 + t01 * c01, fb + t00 * c10 + t01 * c11, fc + t10 * c10 + t11 * c11)
    return xs, ps
