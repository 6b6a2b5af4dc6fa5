"""Camera − pose time offset: estimated by aligning image-to-image rotation with the rotation the IMU measured.

What is observable. The camera stamps are the only clock that can disagree with the poses, and only the images
show when the camera really fired. Between frames the image motion of distant scenery is horizontal and
proportional to the camera's pan (a pan of ``Δψ`` shifts it by ``≈ fx · Δψ`` pixels); nearby ground also moves
with the car's translation, so only a band of upper rows is used (``offset_rows``). The horizontal shift ``u_k``
between frames ``k`` and ``k + step`` is measured by phase correlation (downscaled grey images, Hanning window,
DFT-upsampled sub-pixel peak) and compared with the pan angle ``ψ`` over the same interval, evaluated at the
*corrected* stamps ``t − τ``:

    u_k ≈ s · (ψ(t_{k+step} − τ) − ψ(t_k − τ)) + b

``ψ`` is what the caller passes: the stage integrates the gyro rotated into the camera's optical frame (the
rotation about the image's vertical axis; a pitched-down camera also pans when the car rolls, and roll lags yaw
rate in a turn, which biased a plain-yaw version by ~6 ms on synthetic runs), or the pose track's yaw without an
IMU. Optional extra regressors (sideways motion) enter the same linear fit. ``s`` (pixels per radian; sign and
focal length need not be known) and ``b`` are solved in closed form for each candidate ``τ`` on a grid (``step_ms``
over ``±search_ms``); the best ``τ`` is refined by a parabola through the three grid points around the minimum of
the residual sum of squares, after one pass that drops outlier pairs (residuals above 3.5 robust σ). The
uncertainty is the Gauss–Newton standard error ``σ_τ = σ_res · sqrt(step / Σ (s · ∂Δψ/∂τ)²)`` with
``∂Δψ/∂τ = −(ω(t_{k+step} − τ) − ω(t_k − τ))``; the factor ``step`` accounts for overlapping pairs sharing their
images' noise. It does not include errors of ``ψ`` itself.

Convention: the camera clock runs ahead of the pose clock by ``τ`` (``camera_offset_ns``): an image stamped
``t`` was taken at pose time ``t − τ``, and the synced stamp is ``t − τ``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from costmap_data.errors import SyncError
from costmap_data.types import F64, I64


class OffsetError(SyncError):
    """The camera time offset cannot be estimated from the data."""


@dataclass(frozen=True)
class OffsetEstimate:
    """``offset_ns`` ± ``sigma_ns`` (camera − pose clock), the fit's ``r2``, ``scale`` px/rad, pairs used."""

    offset_ns: int
    sigma_ns: float
    r2: float
    scale: float
    pairs: int
    curve_ns: I64
    curve_r2: F64

    def as_dict(self) -> dict[str, float | int]:
        """Summary for reports (ms units)."""
        return {"offset_ms": self.offset_ns / 1e6, "sigma_ms": self.sigma_ns / 1e6, "r2": self.r2,
                "scale_px_per_rad": self.scale, "pairs": self.pairs}


def decode_gray(data: bytes | NDArray[np.uint8], reduce: int = 4) -> F64:
    """Decode encoded image bytes (JPEG/PNG) to a float32 grey image reduced by ``reduce`` (1, 2, 4 or 8)."""
    import cv2

    flags = {1: cv2.IMREAD_GRAYSCALE, 2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
             8: cv2.IMREAD_REDUCED_GRAYSCALE_8}
    if reduce not in flags:
        raise SyncError(f"image reduction must be 1, 2, 4 or 8, got {reduce}")
    img = cv2.imdecode(np.frombuffer(bytes(data), dtype=np.uint8), flags[reduce])
    if img is None:
        raise SyncError("an image of the run cannot be decoded (not a JPEG or PNG?)")
    return img.astype(np.float32)


def _spectrum(img: F64, window: F64 | None) -> NDArray[np.complex128]:
    """Real FFT (H, W//2+1) of a grey image, windowed."""
    return np.fft.rfft2(img if window is None else img * window)


def _shift_from_spectra(fa: NDArray[np.complex128], fb: NDArray[np.complex128], shape: tuple[int, int],
                        power: float) -> tuple[float, float, float]:
    h, w = shape
    raw = fb * np.conj(fa)
    mag = np.maximum(np.abs(raw), 1e-12)
    corr = np.fft.irfft2(raw / mag, s=shape)
    iy, ix = np.unravel_index(int(np.argmax(corr)), corr.shape)
    peak = float(corr[iy, ix])
    u0 = ix if ix < w / 2 else ix - w
    v0 = iy if iy < h / 2 else iy - h
    ky = np.fft.fftfreq(h)
    row = ((raw / mag**power) * np.exp(2j * np.pi * ky * v0)[:, None]).sum(axis=0)  # (W//2+1,) at v = v0
    kx = np.arange(row.shape[0]) / w
    weight = np.full(row.shape[0], 2.0)
    weight[0] = 1.0
    if w % 2 == 0:
        weight[-1] = 1.0  # Nyquist column appears once in the full spectrum
    row = row * weight

    def surface(u: F64) -> F64:
        return np.real(np.exp(2j * np.pi * np.outer(u, kx)) @ row)

    centre = float(u0)
    for half, n in ((1.0, 21), (0.1, 21)):  # coarse-to-fine: 0.1 px then 0.01 px
        u = centre + np.linspace(-half, half, n)
        vals = surface(u)
        j = int(np.clip(np.argmax(vals), 1, n - 2))
        c_m, c_0, c_p = vals[j - 1], vals[j], vals[j + 1]
        den = c_m - 2 * c_0 + c_p
        frac = 0.5 * (c_m - c_p) / den if den < 0 else 0.0
        centre = float(u[j] + np.clip(frac, -1.0, 1.0) * (u[1] - u[0]))
    return centre, float(v0), peak


def horizontal_shifts(images: Iterable[F64], step: int = 1) -> tuple[F64, F64]:
    """Horizontal (u) shift in pixels and phase-correlation peak between images ``k`` and ``k + step``.

    ``images``: grey float arrays of one size. Returns ``(shift (K-step,), peak (K-step,))``; a positive shift
    means the content moved right (+u). A longer ``step`` gives larger, relatively more precise shifts. Each
    image is transformed once.
    """
    from collections import deque

    import cv2

    shifts: list[float] = []
    peaks: list[float] = []
    recent: deque[NDArray[np.complex128]] = deque(maxlen=step)
    window = None
    shape: tuple[int, int] | None = None
    for img in images:
        cur = np.asarray(img, dtype=np.float64)
        if window is None:
            window = np.asarray(cv2.createHanningWindow((cur.shape[1], cur.shape[0]), cv2.CV_64F), np.float64)
            shape = (cur.shape[0], cur.shape[1])
        if cur.shape != shape:
            raise SyncError(f"images change size within a run ({shape} then {cur.shape})")
        spec = _spectrum(cur, window)
        if len(recent) == step:
            du, _dv, peak = _shift_from_spectra(recent[0], spec, cur.shape, 0.5)
            shifts.append(du)
            peaks.append(peak)
        recent.append(spec)
    return np.asarray(shifts, dtype=np.float64), np.asarray(peaks, dtype=np.float64)


def _hermite(t: F64, y: F64, dy: F64, tq: F64) -> tuple[F64, F64]:
    """Cubic Hermite value and derivative of samples ``(t, y, dy)`` at ``tq`` (clamped to the range)."""
    tq = np.clip(tq, t[0], t[-1])
    i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
    h = t[i + 1] - t[i]
    s = (tq - t[i]) / h
    s2, s3 = s * s, s * s * s
    m0, m1 = dy[i] * h, dy[i + 1] * h
    val = (2 * s3 - 3 * s2 + 1) * y[i] + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * y[i + 1] + (s3 - s2) * m1
    der = ((6 * s2 - 6 * s) * y[i] + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * y[i + 1]
           + (3 * s2 - 2 * s) * m1) / h
    return val, der


def _r2_multi(xs: list[F64], y: F64) -> tuple[F64, F64, F64]:
    """Per τ row: r² and coefficients of ``y ≈ Σ c_j x_j + b`` for regressors ``x_j`` (G, K); coefs (G, J)."""
    xm = np.stack([x - x.mean(axis=1, keepdims=True) for x in xs], axis=-1)  # (G, K, J)
    ym = y - y.mean()
    sxx = np.einsum("gkj,gki->gji", xm, xm)
    sxy = np.einsum("gkj,k->gj", xm, ym)
    syy = float(ym @ ym)
    coef = np.linalg.solve(sxx + 1e-12 * np.eye(len(xs)), sxy[..., None])[..., 0]
    ssr = np.einsum("gj,gj->g", coef, sxy)
    r2 = ssr / syy if syy > 0 else np.zeros(len(ssr))
    intercept = y.mean() - np.einsum("gj,gj->g", coef, np.stack([x.mean(axis=1) for x in xs], axis=-1))
    return r2, coef, intercept


def estimate_offset(
    frame_ns: I64,
    shift_px: F64,
    pose_ns: I64,
    pose_yaw: F64,
    pose_yaw_rate: F64 | None = None,
    *,
    pose_lateral: F64 | None = None,
    pose_lateral_velocity: F64 | None = None,
    step: int = 1,
    search_ms: float = 200.0,
    step_ms: float = 1.0,
    min_r2: float = 0.3,
) -> OffsetEstimate:
    """Camera − pose offset from image shifts between frames and the pose yaw (module docstring).

    ``frame_ns`` (K,) raw camera stamps; ``shift_px`` (K-step,) horizontal shifts between frames k and k+step;
    ``pose_ns`` (N,) with the unwrapped yaw ``pose_yaw`` (N,) rad and optionally its rate (N,) rad/s.
    ``pose_lateral`` (N,) m, optional: the integrated sideways (body y) motion with its rate
    ``pose_lateral_velocity`` (N,) m/s; when given it is a second regressor, because sideways motion (slip)
    also moves the nearby ground in the image, and slip lags or leads yaw rate in a turn.
    """
    frame_ns = np.asarray(frame_ns, dtype=np.int64)
    shift_px = np.asarray(shift_px, dtype=np.float64)
    if step < 1 or len(shift_px) != len(frame_ns) - step:
        raise SyncError(f"need one shift per frame pair (k, k+{step}): {len(frame_ns)} frames, "
                        f"{len(shift_px)} shifts")
    base = int(pose_ns[0])
    tp = ((np.asarray(pose_ns, dtype=np.int64) - base) * 1e-9).astype(np.float64)
    signals = _pose_signals(pose_ns, pose_yaw, pose_yaw_rate, pose_lateral, pose_lateral_velocity)
    tf = ((frame_ns - base) * 1e-9).astype(np.float64)
    ta, tb = tf[:-step], tf[step:]
    search = search_ms * 1e-3
    ok = _usable_pairs(ta, tb, tp, shift_px, search)
    if ok.sum() < 20:
        raise OffsetError(f"only {int(ok.sum())} frame pairs lie within the pose track's range "
                          f"(±{search_ms:g} ms search); need at least 20",
                          hint="use a longer run or a smaller offset search range")
    reg = _Regression(tp, signals, ta, tb, shift_px,
                      np.arange(-search, search + 0.5 * step_ms * 1e-3, step_ms * 1e-3))
    best, r2, coef, keep = reg.robust_fit(ok)
    if r2[best] < min_r2:
        raise OffsetError(f"image motion does not follow the pose yaw (best r² = {r2[best]:.2f} < {min_r2:g}): "
                          "the camera offset cannot be estimated from these frames",
                          hint="give --camera-offset-ms instead, or use a run with turning")
    if best == 0 or best == len(reg.taus) - 1:
        raise OffsetError(f"the offset estimate lies at the edge of the ±{search_ms:g} ms search range",
                          hint="widen the search range (offset_search_ms) or check the camera stamps")
    tau, sigma = reg.refine(best, r2, coef[best], keep, step_ms, step)
    return OffsetEstimate(
        offset_ns=int(round(tau * 1e9)),
        sigma_ns=sigma * 1e9,
        r2=float(r2[best]),
        scale=float(coef[best][0]),
        pairs=int(keep.sum()),
        curve_ns=np.round(reg.taus * 1e9).astype(np.int64),
        curve_r2=r2,
    )


def _pose_signals(pose_ns: I64, pose_yaw: F64, pose_yaw_rate: F64 | None, pose_lateral: F64 | None,
                  pose_lateral_velocity: F64 | None) -> list[tuple[F64, F64]]:
    """(value, rate) of each regressor: the yaw, and the sideways motion when given."""
    from costmap_data.sync.interp import finite_difference

    yaw = np.asarray(pose_yaw, dtype=np.float64)
    rate = finite_difference(pose_ns, yaw[:, None])[:, 0] if pose_yaw_rate is None else np.asarray(pose_yaw_rate)
    signals: list[tuple[F64, F64]] = [(yaw, rate)]
    if pose_lateral is not None:
        lat = np.asarray(pose_lateral, dtype=np.float64)
        lat_v = (finite_difference(pose_ns, lat[:, None])[:, 0] if pose_lateral_velocity is None
                 else np.asarray(pose_lateral_velocity, dtype=np.float64))
        signals.append((lat, lat_v))
    return signals


def _usable_pairs(ta: F64, tb: F64, tp: F64, shift_px: F64, search: float) -> NDArray[np.bool_]:
    """Frame pairs of a regular spacing, with a finite shift, whose whole search window lies in the pose track."""
    dt = tb - ta
    med = float(np.median(dt)) if len(dt) else 0.0
    ok = (dt > 0.5 * med) & (dt < 1.5 * med) & np.isfinite(shift_px)
    ok &= (ta - search >= tp[0]) & (tb + search <= tp[-1])
    return ok


@dataclass
class _Regression:
    """Image shifts against pose-signal changes over each frame pair, for every candidate offset ``taus`` (s)."""

    tp: F64
    signals: list[tuple[F64, F64]]
    ta: F64
    tb: F64
    shift_px: F64
    taus: F64

    def deltas(self, t0: F64, t1: F64) -> tuple[list[F64], list[F64]]:
        vals, ders = [], []
        for y, dy in self.signals:
            v0, d0 = _hermite(self.tp, y, dy, t0)
            v1, d1 = _hermite(self.tp, y, dy, t1)
            vals.append(v1 - v0)
            ders.append(d1 - d0)
        return vals, ders

    def fit(self, mask: NDArray[np.bool_]) -> tuple[int, F64, F64, F64]:
        taus = self.taus
        xs, _ = self.deltas(self.ta[mask][None, :] - taus[:, None], self.tb[mask][None, :] - taus[:, None])
        r2, coef, icpt = _r2_multi(xs, self.shift_px[mask])
        return int(np.argmax(r2)), r2, coef, icpt

    def robust_fit(self, ok: NDArray[np.bool_]) -> tuple[int, F64, F64, NDArray[np.bool_]]:
        """(best offset index, r² per offset, coefficients per offset, pairs kept) after one outlier pass."""
        best, r2, coef, icpt = self.fit(ok)
        # one outlier pass at the coarse optimum
        xs, _ = self.deltas(self.ta - self.taus[best], self.tb - self.taus[best])
        res = self.shift_px - (sum(c * x for c, x in zip(coef[best], xs, strict=True)) + icpt[best])
        mad = float(np.median(np.abs(res[ok] - np.median(res[ok])))) * 1.4826
        keep = ok & (np.abs(res) <= 3.5 * max(mad, 1e-9))
        if keep.sum() >= 20:
            best, r2, coef, icpt = self.fit(keep)
        else:
            keep = ok
        return best, r2, coef, keep

    def refine(self, best: int, r2: F64, c: F64, keep: NDArray[np.bool_], step_ms: float,
               step: int) -> tuple[float, float]:
        """(offset s, its standard error s): a parabola around the best grid point, then Gauss-Newton."""
        taus, shift_px = self.taus, self.shift_px
        # parabola through the SSE ∝ (1 − r²) at the three grid points around the minimum
        e0, e1, e2 = 1 - r2[best - 1], 1 - r2[best], 1 - r2[best + 1]
        curv = e0 - 2 * e1 + e2
        frac = 0.5 * (e0 - e2) / curv if curv > 0 else 0.0
        tau = float(taus[best] + np.clip(frac, -1.0, 1.0) * step_ms * 1e-3)
        # Gauss-Newton standard error at the refined optimum
        xs, ders = self.deltas(self.ta[keep] - tau, self.tb[keep] - tau)
        model = sum(cj * x for cj, x in zip(c, xs, strict=True))
        resid = shift_px[keep] - model - float(np.mean(shift_px[keep] - model))
        dof = max(len(resid) - 2 - len(self.signals), 1)
        jac = -sum(cj * d for cj, d in zip(c, ders, strict=True))
        jac = jac - jac.mean()  # the intercept absorbs the mean
        # pairs (k, k+step) overlap, so neighbouring residuals share image noise: count ~1/step independent pairs
        sigma = float(np.sqrt(np.sum(resid**2) / dof / max(np.sum(jac**2), 1e-300) * step))
        return tau, sigma
