"""Refining a state estimate with the raw sensors: GPS for its position, the gyro for its attitude.

A state estimate (odom, aligned to ``map``) is locally smooth in velocity but carries slowly varying position and
attitude errors (centimetres, a few tenths of a degree, correlated over seconds). Two small smoothers reduce them:

Position — :func:`fuse_velocity_gps`. Per map axis, a one-state Kalman filter whose process is the state
estimate's own world velocity, ``p' = p + ½ (v_k + v_{k+1}) dt`` with white velocity noise of density
``velocity_noise`` (m/s/√Hz), and whose measurements are the GPS fixes of the antenna moved to ``base_link``
with the estimate's attitude (``z = gps − map_R_base · base_p_gps``, σ from each fix's covariance). A
Rauch–Tung–Striebel pass smooths it backwards. The estimate's positions are used only through its velocities.

Attitude — :func:`gyro_smoothed_attitude`. The gyro (rotated into ``base_link``) is integrated from the first
attitude into ``q_g``; the world-frame disagreement ``Δ = log(q_abs ⊗ q_g⁻¹)`` grows with the gyro bias ``b`` as
``Δ(t) ≈ Δ0 − (∫ R_g dt) b``, which is solved by linear least squares for ``b`` (then the gyro is re-integrated
without it). The remaining ``Δ(t)`` is the absolute attitude's own error plus slow gyro random walk: it is
smoothed by a Gaussian-weighted local linear fit of width ``sigma_s`` (linear trends survive, also at the ends)
and the result is ``q = exp(Δ̂) ⊗ q_g``: the gyro's short-term shape with the absolute attitude's long-term level.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from costmap_data.errors import SyncError
from costmap_data.sync import _rot
from costmap_data.sync.filter import GpsFixes
from costmap_data.sync.interp import PoseTrack, interpolate

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


def _exp(rotvec: F64) -> F64:
    """Unit quaternions (N, 4) of rotation vectors (N, 3) rad."""
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([rotvec * scale, np.cos(half)], axis=-1)


def _integrate(q0: F64, omega: F64, dt: F64) -> F64:
    """Attitudes (N, 4) from ``q0`` by the body rates (N, 3) rad/s held over ``dt`` (N-1,) s (midpoint rule)."""
    steps = _exp(0.5 * (omega[1:] + omega[:-1]) * dt[:, None]).tolist()
    out = np.empty((len(omega), 4))
    x, y, z, w = (float(v) for v in q0)
    out[0] = (x, y, z, w)
    for k, (bx, by, bz, bw) in enumerate(steps, start=1):
        x, y, z, w = (w * bx + x * bw + y * bz - z * by, w * by - x * bz + y * bw + z * bx,
                      w * bz + x * by - y * bx + z * bw, w * bw - x * bx - y * by - z * bz)
        n = (x * x + y * y + z * z + w * w) ** 0.5
        x, y, z, w = x / n, y / n, z / n, w / n
        out[k] = (x, y, z, w)
    return out


def local_linear_smooth(values: F64, sigma_samples: float) -> F64:
    """Gaussian-weighted local linear regression of evenly spaced samples (N, D): trends survive at the ends."""
    from scipy.ndimage import gaussian_filter1d

    n = len(values)
    x = np.arange(n, dtype=np.float64)
    kw = {"sigma": sigma_samples, "axis": 0, "mode": "constant", "cval": 0.0, "truncate": 4.0}
    s0 = gaussian_filter1d(np.ones(n), **kw)
    s1 = gaussian_filter1d(x, **kw)
    s2 = gaussian_filter1d(x * x, **kw)
    sy = gaussian_filter1d(values, **kw)
    sxy = gaussian_filter1d(values * x[:, None], **kw)
    # local line a + b (x - x_k) evaluated at x_k, with centred moments for conditioning
    m1 = s1 / s0 - x
    c2 = s2 / s0 - 2 * x * (s1 / s0) + x * x - m1 * m1
    my = sy / s0[:, None]
    cxy = sxy / s0[:, None] - x[:, None] * my - m1[:, None] * my
    slope = np.where(c2[:, None] > 1e-12, cxy / np.where(c2 > 1e-12, c2, 1.0)[:, None], 0.0)
    return my - slope * m1[:, None]


def gyro_smoothed_attitude(
    stamp_ns: I64, quaternion: F64, gyro_ns: I64, gyro_body: F64, sigma_s: float
) -> tuple[F64, F64, F64]:
    """Attitudes (N, 4) at ``stamp_ns`` combining absolute ``quaternion`` (N, 4) with gyro rates (M, 3).

    ``gyro_body`` is in ``base_link`` (rad/s) at ``gyro_ns`` (M,), evenly spaced. Returns the refined
    quaternions at ``stamp_ns``, the bias-corrected body rates (N, 3) at ``stamp_ns``, and the bias (3,).
    Stamps outside the gyro's range keep the absolute attitude.
    """
    g_ns = np.asarray(gyro_ns, dtype=np.int64)
    if len(g_ns) < 10 or np.any(np.diff(g_ns) <= 0):
        raise SyncError("gyro-aided attitude needs at least 10 strictly increasing IMU samples")
    track = PoseTrack(np.asarray(stamp_ns, np.int64), np.zeros((len(stamp_ns), 3)), _rot.continuous(quaternion))
    absolute = interpolate(track, g_ns)
    ok = absolute.valid
    if ok.sum() < 10:
        raise SyncError("the IMU and the state estimate hardly overlap in time; cannot aid the attitude")
    idx = np.flatnonzero(ok)
    g_ns, omega, q_abs = g_ns[idx], np.asarray(gyro_body)[idx], absolute.quaternion[idx]
    t = (g_ns - g_ns[0]) * 1e-9
    dt = np.diff(t)
    q_g = _integrate(q_abs[0], omega, dt)
    delta = _rot.log_delta(q_g, q_abs)  # body-frame q_g⁻¹ q_abs; the world-frame error is R_g · this
    world = _rot.rotate(q_g, delta)
    r_g = _rot.to_matrix(q_g)
    a = -np.concatenate([np.zeros((1, 3, 3)), np.cumsum(0.5 * (r_g[1:] + r_g[:-1]) * dt[:, None, None], 0)])
    step = max(1, len(t) // 4000)
    rows = np.concatenate([np.tile(np.eye(3), (len(t[::step]), 1, 1)), a[::step]], axis=2).reshape(-1, 6)
    sol, *_ = np.linalg.lstsq(rows, world[::step].reshape(-1), rcond=None)
    bias = sol[3:]
    omega_c = omega - bias
    q_g = _integrate(q_abs[0], omega_c, dt)
    world = _rot.rotate(q_g, _rot.log_delta(q_g, q_abs))
    period = float(np.median(dt))
    smooth = local_linear_smooth(world, max(sigma_s / period, 1.0))
    refined = _rot.continuous(_rot.mul(_exp(smooth), q_g))
    out = PoseTrack(g_ns, np.zeros((len(g_ns), 3)), refined)
    at = interpolate(out, np.asarray(stamp_ns, np.int64))
    q_out = np.where(at.valid[:, None], at.quaternion, quaternion)
    tq = (np.asarray(stamp_ns, np.int64) - g_ns[0]) * 1e-9
    rates = np.stack([np.interp(tq, t, omega_c[:, k]) for k in range(3)], axis=1)
    return q_out, rates, bias


def fuse_velocity_gps(
    track: PoseTrack, gps: GpsFixes, *, base_p_gps: F64 | None = None, velocity_noise: float = 0.02
) -> tuple[F64, F64]:
    """Positions (N, 3) at ``track.stamp_ns`` from its world velocities and the GPS fixes (module docstring).

    ``track`` is in ``map`` and must carry ``velocity``; ``gps`` holds valid antenna fixes in ``map``.
    Returns the smoothed positions and their σ (N, 3) m.
    """
    if track.velocity is None:
        raise SyncError("GPS position fusion needs the state estimate's velocities (odom twist)")
    lever = np.zeros(3) if base_p_gps is None else np.asarray(base_p_gps, dtype=np.float64)
    at = interpolate(track, gps.stamp_ns)
    use = at.valid
    if use.sum() < 2:
        raise SyncError("fewer than 2 GPS fixes fall within the state estimate's time range")
    g_ns = gps.stamp_ns[use]
    z = gps.position[use] - _rot.rotate(at.quaternion[use], np.broadcast_to(lever, (int(use.sum()), 3)))
    r = np.maximum(gps.sigma[use], 1e-4) ** 2
    stamps = np.union1d(track.stamp_ns, g_ns)
    vel = interpolate(track, stamps).velocity
    t = (stamps - stamps[0]) * 1e-9
    dt = np.diff(t)
    meas = np.searchsorted(stamps, g_ns)
    q2 = velocity_noise**2
    pos = np.empty((len(stamps), 3))
    sig = np.empty((len(stamps), 3))
    for axis in range(3):
        zk = np.full(len(stamps), np.nan)
        rk = np.full(len(stamps), np.nan)
        zk[meas], rk[meas] = z[:, axis], r[:, axis]
        pos[:, axis], sig[:, axis] = _smooth_1d(dt.tolist(), (0.5 * (vel[1:, axis] + vel[:-1, axis])).tolist(),
                                                zk.tolist(), rk.tolist(), q2, float(z[0, axis]))
    keep = np.searchsorted(stamps, track.stamp_ns)
    return pos[keep], sig[keep]


def _smooth_1d(dt: list[float], vel: list[float], z: list[float], r: list[float], q2: float,
               p0: float) -> tuple[F64, F64]:
    """Scalar random-walk-with-input Kalman filter and RTS smoother (plain floats)."""
    n = len(z)
    xp, pp, xf, pf = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
    x, p = p0, 100.0
    for k in range(n):
        if k > 0:
            x += vel[k - 1] * dt[k - 1]
            p += q2 * dt[k - 1]
        xp[k], pp[k] = x, p
        zk = z[k]
        if zk == zk:
            g = p / (p + r[k])
            x += g * (zk - x)
            p *= 1 - g
        xf[k], pf[k] = x, p
    xs, ps = xf[:], pf[:]
    for k in range(n - 2, -1, -1):
        c = pf[k] / pp[k + 1]
        xs[k] = xf[k] + c * (xs[k + 1] - xp[k + 1])
        ps[k] = pf[k] + c * c * (ps[k + 1] - pp[k + 1])
    return np.asarray(xs), np.sqrt(np.asarray(ps))
