"""GPS fixes into ``map`` and the least-squares rigid fit of a state estimate's ``odom`` frame to them.

GPS (WGS84 latitude, longitude, ellipsoidal altitude) goes to the survey's local ENU ``map`` frame through pyproj
(geodetic → ECEF → ENU at the survey's datum; no flat-earth shortcut). Fixes with ``status < 0`` (ROS
``STATUS_NO_FIX``) are excluded; each kept fix is weighted by ``1/σ²`` with ``σ²`` the mean of its horizontal
position variances (``position_covariance`` xx, yy), or a default σ when the covariance type is unknown (0).

The odom→map transform ``map_T_odom`` is the rigid motion (no scale) minimising the weighted squared distances
between the GPS antenna positions predicted from the state estimate, ``odom_p_base + odom_R_base · base_p_gps``
(the antenna lever arm from the rig extrinsics; zero when not given), and the GPS fixes in ``map``. Two models:

- ``yaw`` (default): rotation about z plus a 3D translation (4 DOF), for a gravity-aligned odom frame (REP-105);
- ``full``: any rotation plus translation (6 DOF), weighted Kabsch/Umeyama without scale.

One pass of outlier rejection (residuals above ``outlier_factor`` × the RMS and 0.1 m) is followed by a refit.
The fit is refused with :class:`AlignmentError` when its residual RMS exceeds a threshold, or when the GPS track
lies far from the surveyed track: both mean the survey and the log (or the GPS topic) do not belong together.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from costmap_data.errors import SyncError
from costmap_data.geometry.rotations import quat_rotate
from costmap_data.sync.interp import PoseTrack, interpolate
from costmap_data.types import F64

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563


class AlignmentError(SyncError):
    """The state estimate cannot be aligned to the survey's ``map`` frame."""


class DatumLike(Protocol):
    """Anything with the survey datum's ``lat``, ``lon`` (degrees) and ``alt`` (m, ellipsoidal)."""

    lat: float
    lon: float
    alt: float


def gps_to_map(lat: F64, lon: F64, alt: F64, datum: DatumLike) -> F64:
    """WGS84 fixes (N,) degrees / metres → ``map`` ENU positions (N, 3) m at ``datum``.

    Through :class:`costmap_data.geometry.geodesy.LocalENU` (pyproj: geodetic → geocentric → topocentric ENU
    at the datum, exact; no flat-earth shortcut).
    """
    from costmap_data.geometry.geodesy import Datum, LocalENU

    enu = LocalENU(Datum(float(datum.lat), float(datum.lon), float(datum.alt)))
    e, n, u = enu.to_enu(np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64),
                         np.asarray(alt, dtype=np.float64))
    return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1).astype(np.float64)


def fix_weights(
    position_covariance: F64 | None, covariance_type: NDArray[Any] | None, n: int, default_sigma_m: float
) -> F64:
    """Weights ``1/σ²`` (N,) from ROS NavSatFix covariances (N, 9); type 0 (unknown) gets ``default_sigma_m``."""
    w = np.full(n, 1.0 / default_sigma_m**2)
    if position_covariance is None:
        return w
    cov = np.asarray(position_covariance, dtype=np.float64).reshape(n, 9)
    var = 0.5 * (cov[:, 0] + cov[:, 4])
    known = np.isfinite(var) & (var > 0)
    if covariance_type is not None:
        known &= np.asarray(covariance_type) > 0
    w[known] = 1.0 / var[known]
    return w


@dataclass(frozen=True)
class RigidFit:
    """``dst_T_src`` (4, 4) from a weighted rigid fit and its residuals (m) on the points it used."""

    dst_T_src: F64
    rms_m: float
    rms_xy_m: float
    residuals: F64
    used: NDArray[np.bool_]
    mode: str
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def yaw(self) -> float:
        """Rotation about z of the fit, radians."""
        return float(np.arctan2(self.dst_T_src[1, 0], self.dst_T_src[0, 0]))

    def apply(self, points: F64) -> F64:
        """Map points (N, 3) from ``src`` to ``dst``."""
        return np.asarray(points) @ self.dst_T_src[:3, :3].T + self.dst_T_src[:3, 3]


def _fit_once(src: F64, dst: F64, w: F64, mode: str) -> F64:
    wn = w / w.sum()
    cs = wn @ src
    cd = wn @ dst
    a = src - cs
    b = dst - cd
    if mode == "yaw":
        h = (a[:, :2] * wn[:, None]).T @ b[:, :2]
        theta = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
        c, s = np.cos(theta), np.sin(theta)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    elif mode == "full":
        h = (a * wn[:, None]).T @ b
        u, _, vt = np.linalg.svd(h)
        d = np.sign(np.linalg.det(vt.T @ u.T))
        rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    else:
        raise SyncError(f"unknown alignment mode {mode!r}; use 'yaw' or 'full'")
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = cd - rot @ cs
    return out


def rigid_fit(src: F64, dst: F64, weights: F64 | None = None, *, mode: str = "yaw",
              outlier_factor: float = 4.0) -> RigidFit:
    """Weighted least-squares rigid transform ``dst ≈ R · src + t`` for corresponding points (N, 3), m.

    ``mode`` ``yaw`` (rotation about z + translation) or ``full`` (3D rotation + translation), never scale.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise SyncError(f"rigid fit needs two (N, 3) point sets, got {src.shape} and {dst.shape}")
    n = len(src)
    need = 2 if mode == "yaw" else 3
    if n < need:
        raise AlignmentError(f"rigid fit ({mode}) needs at least {need} valid GPS fixes, got {n}")
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=np.float64)
    used = np.isfinite(src).all(1) & np.isfinite(dst).all(1) & (w > 0)
    if used.sum() < need:
        raise AlignmentError(f"rigid fit ({mode}) needs at least {need} valid GPS fixes, got {int(used.sum())}")
    t = _fit_once(src[used], dst[used], w[used], mode)
    res = np.linalg.norm(src @ t[:3, :3].T + t[:3, 3] - dst, axis=1)
    rms = float(np.sqrt(np.mean(res[used] ** 2)))
    keep = used & (res <= max(outlier_factor * rms, 0.1))
    if keep.sum() >= max(need, int(0.8 * used.sum())) and keep.sum() < used.sum():
        used = keep
        t = _fit_once(src[used], dst[used], w[used], mode)
    delta = src @ t[:3, :3].T + t[:3, 3] - dst
    res = np.linalg.norm(delta, axis=1)
    return RigidFit(
        dst_T_src=t,
        rms_m=float(np.sqrt(np.mean(res[used] ** 2))),
        rms_xy_m=float(np.sqrt(np.mean(np.sum(delta[used, :2] ** 2, axis=1)))),
        residuals=res,
        used=used,
        mode=mode,
    )


def antenna_positions(track: PoseTrack, stamp_ns: NDArray[np.int64], base_p_gps: F64) -> tuple[F64, NDArray[np.bool_]]:
    """GPS antenna positions (M, 3) in the track's frame at ``stamp_ns``, and which stamps the track covers."""
    at = interpolate(track, stamp_ns)
    lever = np.broadcast_to(np.asarray(base_p_gps, dtype=np.float64), at.position.shape)
    pos = at.position + quat_rotate(np.where(at.valid[:, None], at.quaternion, [0, 0, 0, 1.0]), lever)
    return pos, at.valid


def align_odom_to_map(
    odom: PoseTrack,
    gps_ns: NDArray[np.int64],
    gps_map: F64,
    weights: F64,
    *,
    base_p_gps: F64 | None = None,
    mode: str = "yaw",
    max_rms_m: float = 1.0,
    track_bounds: F64 | None = None,
    max_track_distance_m: float = 200.0,
    where: str = "",
) -> RigidFit:
    """Fit ``map_T_odom`` from a state estimate and GPS fixes already in ``map`` (invalid fixes: weight 0).

    ``track_bounds`` ``[[xmin, ymin], [xmax, ymax]]`` of the surveyed track in ``map`` enables the "different
    places" check. Raises :class:`AlignmentError` when the fit is refused (see the module docstring).
    """
    lever = np.zeros(3) if base_p_gps is None else np.asarray(base_p_gps, dtype=np.float64)
    ant, covered = antenna_positions(odom, np.asarray(gps_ns, dtype=np.int64), lever)
    w = np.where(covered, weights, 0.0)
    place = f" ({where})" if where else ""
    hint = ("the survey and the log probably come from different places (or the GPS topic or datum is wrong); "
            "pass the survey of the track this log was recorded on")
    ok = w > 0
    if track_bounds is not None and ok.any():
        lo, hi = np.asarray(track_bounds, dtype=np.float64)
        d = np.linalg.norm(np.maximum(np.maximum(lo - gps_map[ok, :2], gps_map[ok, :2] - hi), 0.0), axis=1)
        dist = float(np.median(d))
        if dist > max_track_distance_m:
            raise AlignmentError(
                f"GPS fixes lie a median {dist:.0f} m from the surveyed track{place}, more than "
                f"{max_track_distance_m:.0f} m", hint=hint)
    fit = rigid_fit(ant, gps_map, w, mode=mode)
    if fit.rms_m > max_rms_m:
        raise AlignmentError(
            f"odom→map rigid fit residual RMS {fit.rms_m:.2f} m over {int(fit.used.sum())} GPS fixes exceeds "
            f"{max_rms_m:.2f} m{place}", hint=hint + ", or the state estimate drifts")
    return fit
