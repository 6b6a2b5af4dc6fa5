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
When the vehicle moves, the yaw level comes instead from the GPS course corrected by the estimate's slip angle
(:func:`gps_heading`): independent of the estimate's own heading error.
"""

from __future__ import annotations

import numpy as np

from costmap_data.errors import SyncError
from costmap_data.geometry.rotations import (
    quat_continuous,
    quat_log_delta,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    rot_from_quat,
    rpy_from_quat,
)
from costmap_data.sync.filter import GpsFixes
from costmap_data.sync.interp import PoseTrack, interpolate
from costmap_data.types import F64, I64


def _exp(rotvec: F64) -> F64:
    """Unit quaternions (N, 4) of rotation vectors (N, 3) rad."""
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([rotvec * scale, np.cos(half)], axis=-1)


def _integrate(q0: F64, omega: F64, dt: F64) -> F64:
    """Attitudes (N, 4) from ``q0`` by the body rates (N, 3) rad/s held over ``dt`` (N-1,) s (midpoint rule).

    The running product ``q0 ⊗ δ1 ⊗ … ⊗ δk`` is a prefix scan (Hillis–Steele: log2 N vectorised products,
    valid because the quaternion product is associative), renormalised at the end.
    """
    prod = np.concatenate([np.asarray(q0, dtype=np.float64)[None, :],
                           _exp(0.5 * (omega[1:] + omega[:-1]) * dt[:, None])])
    shift = 1
    while shift < len(prod):
        prod[shift:] = quat_multiply(prod[:-shift], prod[shift:])
        shift *= 2
    return quat_normalize(prod)


def local_linear_smooth(values: F64, sigma_samples: float, weights: F64 | None = None) -> F64:
    """Gaussian-weighted local linear regression of evenly spaced samples (N, D): trends survive at the ends.

    ``weights`` (N,) weigh the samples (e.g. ``1/σ²``; zero: no sample there); default all ones.
    """
    n = len(values)
    x = np.arange(n, dtype=np.float64)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    half = int(np.ceil(4.0 * sigma_samples))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma_samples) ** 2)
    kernel /= kernel.sum()

    m = len(kernel)
    nfft = 1 << int(n + m - 2).bit_length()  # >= the full convolution's length: no wrap-around
    spectrum = np.fft.rfft(kernel, nfft)

    def gauss(a: F64) -> F64:  # zero padding outside the samples; FFT because kernels span thousands of samples
        # scipy.signal.fftconvolve(a, kernel, mode="same") along axis 0 (numpy's FFT: no scipy.signal import,
        # ~0.5 s per process); the centred n samples of the full convolution
        k = spectrum if a.ndim == 1 else spectrum[:, None]
        full = np.fft.irfft(np.fft.rfft(a, nfft, axis=0) * k, nfft, axis=0)
        return np.ascontiguousarray(full[(m - 1) // 2 : (m - 1) // 2 + n])

    s0 = np.maximum(gauss(w), 1e-300)
    s1 = gauss(w * x)
    s2 = gauss(w * x * x)
    sy = gauss(values * w[:, None])
    sxy = gauss(values * (w * x)[:, None])
    # local line a + b (x - x_k) evaluated at x_k, with centred moments for conditioning
    m1 = s1 / s0 - x
    c2 = s2 / s0 - 2 * x * (s1 / s0) + x * x - m1 * m1
    my = sy / s0[:, None]
    cxy = sxy / s0[:, None] - x[:, None] * my - m1[:, None] * my
    slope = np.where(c2[:, None] > 1e-12, cxy / np.where(c2 > 1e-12, c2, 1.0)[:, None], 0.0)
    return my - slope * m1[:, None]


def gyro_smoothed_attitude(
    stamp_ns: I64, quaternion: F64, gyro_ns: I64, gyro_body: F64, sigma_s: float,
    heading: tuple[I64, F64, F64] | None = None,
) -> tuple[F64, F64, F64]:
    """Attitudes (N, 4) at ``stamp_ns`` combining absolute ``quaternion`` (N, 4) with gyro rates (M, 3).

    ``gyro_body`` is in ``base_link`` (rad/s) at ``gyro_ns`` (M,), evenly spaced. ``heading`` optionally gives
    independent yaw measurements ``(stamp_ns (K,), yaw (K,) rad, σ (K,) rad)`` (:func:`gps_heading`); where
    present they set the yaw level instead of ``quaternion`` (whose yaw then only fills gaps). Returns the
    refined quaternions at ``stamp_ns``, the bias-corrected body rates (N, 3) at ``stamp_ns``, and the bias (3,).
    Stamps outside the gyro's range keep the absolute attitude.
    """
    g_ns = np.asarray(gyro_ns, dtype=np.int64)
    if len(g_ns) < 10 or np.any(np.diff(g_ns) <= 0):
        raise SyncError("gyro-aided attitude needs at least 10 strictly increasing IMU samples")
    track = PoseTrack(np.asarray(stamp_ns, np.int64), np.zeros((len(stamp_ns), 3)), quat_continuous(quaternion))
    absolute = interpolate(track, g_ns)
    ok = absolute.valid
    if ok.sum() < 10:
        raise SyncError("the IMU and the state estimate hardly overlap in time; cannot aid the attitude")
    idx = np.flatnonzero(ok)
    g_ns, omega, q_abs = g_ns[idx], np.asarray(gyro_body)[idx], absolute.quaternion[idx]
    t = (g_ns - g_ns[0]) * 1e-9
    dt = np.diff(t)
    q_g = _integrate(q_abs[0], omega, dt)
    delta = quat_log_delta(q_g, q_abs)  # body-frame q_g⁻¹ q_abs; the world-frame error is R_g · this
    world = quat_rotate(q_g, delta)
    r_g = rot_from_quat(q_g)
    a = -np.concatenate([np.zeros((1, 3, 3)), np.cumsum(0.5 * (r_g[1:] + r_g[:-1]) * dt[:, None, None], 0)])
    step = max(1, len(t) // 4000)
    rows = np.concatenate([np.tile(np.eye(3), (len(t[::step]), 1, 1)), a[::step]], axis=2).reshape(-1, 6)
    sol, *_ = np.linalg.lstsq(rows, world[::step].reshape(-1), rcond=None)
    bias = sol[3:]
    omega_c = omega - bias
    q_g = _integrate(q_abs[0], omega_c, dt)
    world = quat_rotate(q_g, quat_log_delta(q_g, q_abs))
    period = float(np.median(dt))
    sig = max(sigma_s / period, 1.0)
    smooth = local_linear_smooth(world, sig)
    if heading is not None and len(heading[0]) >= 5:
        h_ns, h_yaw, h_sig = (np.asarray(a) for a in heading)
        j = np.clip(np.searchsorted(g_ns, h_ns), 0, len(g_ns) - 1)
        inside = (h_ns >= g_ns[0]) & (h_ns <= g_ns[-1])
        j, h_yaw, h_sig = j[inside], h_yaw[inside], h_sig[inside]
        yaw_g = rpy_from_quat(q_g[j])[:, 2]
        dz = np.angle(np.exp(1j * (h_yaw - yaw_g)))  # yaw of the measurement relative to q_g, wrapped
        w = np.zeros(len(g_ns))
        vals = world[:, 2].copy()
        w_gps = 1.0 / np.maximum(h_sig, 1e-4) ** 2
        w[:] = 1e-4 * float(np.median(w_gps))  # the source's yaw only where no heading is near
        w[j] = w_gps
        vals[j] = dz
        smooth[:, 2] = local_linear_smooth(vals[:, None], sig, w)[:, 0]
    refined = quat_continuous(quat_multiply(_exp(smooth), q_g))
    out = PoseTrack(g_ns, np.zeros((len(g_ns), 3)), refined)
    at = interpolate(out, np.asarray(stamp_ns, np.int64))
    q_out = np.where(at.valid[:, None], at.quaternion, quaternion)
    tq = (np.asarray(stamp_ns, np.int64) - g_ns[0]) * 1e-9
    rates = np.stack([np.interp(tq, t, omega_c[:, k]) for k in range(3)], axis=1)
    return q_out, rates, bias


def gps_heading(track: PoseTrack, gps: GpsFixes, *, base_p_gps: F64 | None = None, min_speed: float = 1.5,
                max_span_s: float = 0.6, lag: int = 2) -> tuple[I64, F64, F64]:
    """Yaw measurements from GPS course over ground and the state estimate's own velocity direction.

    The estimate's world velocity ``v = map_R_base · v_body`` has the course ``c_est``; a yaw error ``e`` of the
    estimate turns it by ``e``. The GPS course ``c_gps`` of the base (central difference of antenna fixes,
    ``lag`` fixes either side, minus the lever arm's ``map_R_base (ω × base_p_gps)``) does not. So
    ``yaw = yaw_est + (c_gps − c_est)``: the slip angle comes from the estimate's body velocity and cancels.
    Only fixes at ``min_speed`` m/s or more
    with neighbours at most ``max_span_s`` apart are used. Returns ``(stamp_ns, yaw, σ)`` with ``σ`` from the
    fixes' horizontal σ over the differencing span and the speed.
    """
    if track.velocity is None or len(gps.stamp_ns) < 2 * lag + 1:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    t = gps.stamp_ns
    span = (t[2 * lag:] - t[:-2 * lag]) * 1e-9
    v_ant = (gps.position[2 * lag:] - gps.position[:-2 * lag]) / np.maximum(span, 1e-9)[:, None]
    mid = t[lag:-lag]
    at = interpolate(track, mid)
    lever = np.zeros(3) if base_p_gps is None else np.asarray(base_p_gps, dtype=np.float64)
    ok = at.valid & (span <= max_span_s) & (span > 0)
    q = np.where(ok[:, None], at.quaternion, [0, 0, 0, 1.0])
    w = np.where(ok[:, None], at.angular_velocity, 0.0)
    v_base = v_ant - quat_rotate(q, np.cross(w, np.broadcast_to(lever, w.shape)))
    v_est = np.where(ok[:, None], at.velocity, 0.0)
    speed = np.hypot(v_est[:, 0], v_est[:, 1])
    ok &= (speed >= min_speed) & (np.hypot(v_base[:, 0], v_base[:, 1]) >= min_speed)
    c_gps = np.arctan2(v_base[:, 1], v_base[:, 0])
    c_est = np.arctan2(v_est[:, 1], v_est[:, 0])
    yaw = rpy_from_quat(q)[:, 2] + np.angle(np.exp(1j * (c_gps - c_est)))
    sig_h = np.hypot(gps.sigma[2 * lag:, 0], gps.sigma[:-2 * lag, 0])
    sigma = sig_h / np.maximum(span, 1e-9) / np.maximum(speed, 1e-9)
    return mid[ok], yaw[ok], sigma[ok]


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
    z = gps.position[use] - quat_rotate(at.quaternion[use], np.broadcast_to(lever, (int(use.sum()), 3)))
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
