"""Procedural tracks: closed, simple, drivable tracks drawn from a seeded distribution (``synth --tracks random``).

A track is built from its curvature along the arc length, as a sequence of *features*: long straights, corners,
hairpins, chicanes (a quick left-right or right-left) and S-bends (two opposite corners), each a run of constant
curvature pieces. Their signed turns are drawn first and a few closing corners make the total turn exactly
``2 pi`` (a counter-clockwise loop); the profile is then smoothed with a periodic raised-cosine window (which keeps
the total turn exactly, and only lowers the peak curvature), integrated to a centreline, and the leftover gap
between its ends is closed by one straight inserted where the heading points along the gap (every heading occurs
on a loop that turns by ``2 pi``, so one always exists and the closure is exact). Last the whole track is scaled to
the drawn lap length, which scales curvature by the inverse factor; draws whose tightest radius would fall below
:data:`MIN_RADIUS_M` or whose lap misses the range are rejected and redrawn.

Width varies smoothly along the lap in ``width_range`` and is narrowed where the centreline is tight so the inner
boundary never folds (half-width <= radius - 1 m). A draw is accepted only if the boundaries make a valid
:class:`Track` (no self-intersection, no crossing, inner inside outer) and non-adjacent parts of the track keep a
clearance of :data:`CLEARANCE_M` beyond their half-widths. Everything random comes from the generator given, so a
seed gives the same track on every machine (numpy's PCG64 and plain float arithmetic).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from costmap_data.geometry.geodesy import MARIETTA_DATUM
from costmap_data.track.errors import BoundaryError, TrackError
from costmap_data.track.track import Track

MIN_RADIUS_M = 3.0
"""Tightest centreline radius (curvature <= 1/3 m^-1)."""
CLEARANCE_M = 3.0
"""Least gap (m) between the edges of two parts of the track that are not neighbours along the lap."""
SPACING_M = 0.05
"""Boundary point spacing (m)."""
MAX_ATTEMPTS = 400
RADIUS_MARGIN = 1.12
"""The centreline is drawn with radius >= this x ``min_radius``: the equidistant line of boundaries whose width
varies differs a little from it, and that line is what the track's users measure."""


@dataclass(frozen=True)
class TrackSpec:
    """The distribution of procedural tracks."""

    lap_range: tuple[float, float] = (50.0, 300.0)
    width_range: tuple[float, float] = (2.0, 6.0)
    min_radius: float = MIN_RADIUS_M
    features: tuple[int, int] = (3, 11)
    """How many features (before the closing corners) a lap has: about one per 22 m of lap, in this range."""
    smooth_m: float = 4.0
    """Length of the raised-cosine window that smooths the curvature (transitions into and out of corners)."""


@dataclass
class ProceduralTrack:
    """A drawn track and what it was drawn from: ``features`` names the lap's features in order."""

    track: Track
    centerline: np.ndarray
    curvature: np.ndarray
    width: np.ndarray
    lap_m: float
    features: list[str] = field(default_factory=list)
    attempts: int = 1


def _feature(rng: np.random.Generator, kind: str) -> list[tuple[float, float]]:
    """``[(curvature 1/m, length m), ...]`` of one feature at unit scale (before the lap scaling)."""
    sign = 1.0 if rng.random() < 0.6 else -1.0
    if kind == "straight":
        return [(0.0, float(rng.uniform(10.0, 35.0)))]
    if kind == "corner":
        r, turn = rng.uniform(6.0, 22.0), np.deg2rad(rng.uniform(30.0, 110.0))
        return [(0.0, float(rng.uniform(2, 6))), (sign / r, float(r * turn))]
    if kind == "hairpin":
        r, turn = rng.uniform(3.6, 5.5), np.deg2rad(rng.uniform(150.0, 185.0))
        return [(0.0, float(rng.uniform(6, 14))), (sign / r, float(r * turn)), (0.0, float(rng.uniform(6, 14)))]
    if kind == "chicane":
        r, turn = rng.uniform(5.0, 9.0), np.deg2rad(rng.uniform(25.0, 50.0))
        gap = float(rng.uniform(1.0, 4.0))
        return [(0.0, 4.0), (sign / r, float(r * turn)), (0.0, gap), (-sign / r, float(r * turn)), (0.0, 4.0)]
    if kind == "s-bend":
        r1, r2 = rng.uniform(6.0, 15.0, 2)
        t1, t2 = np.deg2rad(rng.uniform(50.0, 95.0, 2))
        return [(0.0, 3.0), (sign / r1, float(r1 * t1)), (0.0, float(rng.uniform(0.5, 3.0))),
                (-sign / r2, float(r2 * t2)), (0.0, 3.0)]
    raise ValueError(f"unknown feature {kind!r}")


FEATURES = ("straight", "corner", "hairpin", "chicane", "s-bend")
FEATURE_WEIGHTS = np.array([0.28, 0.30, 0.14, 0.14, 0.14])


def _profile(rng: np.random.Generator, spec: TrackSpec,
             lap_target: float) -> tuple[list[tuple[float, float]], list[str]]:
    """Pieces of a lap whose signed turns add up to ``2 pi``, and the feature names."""
    lo, hi = spec.features
    n = int(rng.integers(lo, min(hi, max(lo, int(round(lap_target / 22.0)))) + 1))
    kinds = [str(k) for k in rng.choice(FEATURES, size=n, p=FEATURE_WEIGHTS)]
    if "straight" not in kinds:
        kinds[int(rng.integers(n))] = "straight"
    pieces: list[tuple[float, float]] = []
    for k in kinds:
        pieces.extend(_feature(rng, k))
    turn = sum(kappa * length for kappa, length in pieces)
    rest = 2.0 * np.pi - turn
    # closing corners (spread over the lap between features), each turning at most ~110 degrees
    n_close = max(1, int(np.ceil(abs(rest) / np.deg2rad(110.0))))
    slots = sorted(int(v) for v in rng.integers(0, len(pieces) + 1, n_close))
    for at in reversed(slots):
        r = float(rng.uniform(7.0, 20.0))
        part = rest / n_close
        pieces.insert(at, (float(np.sign(part)) / r, abs(part) * r))
        pieces.insert(at, (0.0, 2.0))
    kinds.extend(["corner"] * n_close)
    return pieces, kinds


def _integrate(kappa: np.ndarray, ds: float, heading0: float) -> tuple[np.ndarray, np.ndarray]:
    theta = heading0 + np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds)])
    dx = 0.5 * (np.cos(theta[1:]) + np.cos(theta[:-1])) * ds
    dy = 0.5 * (np.sin(theta[1:]) + np.sin(theta[:-1])) * ds
    xy = np.column_stack([np.concatenate([[0.0], np.cumsum(dx)]), np.concatenate([[0.0], np.cumsum(dy)])])
    return xy, theta


def _periodic_smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Circular convolution with a normalised raised-cosine window (keeps the sum exactly)."""
    if window < 3:
        return values
    kernel = np.hanning(window + 2)[1:-1]
    kernel /= kernel.sum()
    spec = np.fft.rfft(values) * np.fft.rfft(np.roll(np.pad(kernel, (0, len(values) - len(kernel))),
                                                     -(len(kernel) // 2)))
    return np.fft.irfft(spec, n=len(values))


def _closed_curvature(pieces: list[tuple[float, float]], spec: TrackSpec, heading0: float,
                      ds: float) -> np.ndarray | None:
    """Curvature samples (spacing ``ds``) of the closed lap: smoothed pieces plus the closing straight."""
    kappa = np.concatenate([np.full(max(1, int(round(length / ds))), k) for k, length in pieces])
    kappa *= 2.0 * np.pi / (kappa.sum() * ds)  # rounding of piece lengths: total turn exactly 2 pi again
    kappa = _periodic_smooth(kappa, int(round(spec.smooth_m / ds)))
    xy, theta = _integrate(np.append(kappa, kappa[0]), ds, heading0)
    gap = xy[0] - xy[-1]
    glen = float(np.hypot(*gap))
    if glen > 1e-9:
        want = np.arctan2(gap[1], gap[0])
        diff = np.angle(np.exp(1j * (theta[:-1] - want)))
        at = int(np.argmin(np.abs(diff)))
        if abs(diff[at]) > 0.05:
            return None
        kappa = np.concatenate([kappa[:at], np.zeros(int(round(glen / ds))), kappa[at:]])
    return kappa


def _width(rng: np.random.Generator, kappa: np.ndarray, ds: float, lap_m: float, spec: TrackSpec) -> np.ndarray:
    """Smooth width along the lap in ``width_range``, narrowed where the centreline turns tightly."""
    lo, hi = spec.width_range
    n = len(kappa)
    s = np.arange(n) * ds
    base = rng.uniform(lo + 0.4, min(hi, lo + 0.6 * (hi - lo) + 1.0))
    w = np.full(n, base)
    for waves in (1, 2, 3, 5, 8):
        w += rng.uniform(0.0, 0.25 * (hi - lo)) / waves ** 0.5 * np.sin(2 * np.pi * waves * s / lap_m
                                                                       + rng.uniform(0, 2 * np.pi))
    radius = 1.0 / np.maximum(np.abs(kappa), 1e-9)
    w = np.minimum(w, 2.0 * (radius - 1.0))
    w = _periodic_smooth(w, int(round(6.0 / ds)))
    return np.clip(np.minimum(w, 2.0 * (radius - 1.0)), lo, hi)


def _clearance_ok(center: np.ndarray, width: np.ndarray, lap_m: float) -> bool:
    """Parts of the lap more than ~2 widths apart along it keep ``CLEARANCE_M`` between their edges."""
    from scipy.spatial import cKDTree

    step = max(1, int(round(0.5 / (lap_m / len(center)))))
    pts, half = center[::step], 0.5 * width[::step]
    s = np.arange(len(pts)) * (lap_m / len(pts))
    reach = 2.0 * float(half.max()) + CLEARANCE_M
    pairs = cKDTree(pts).query_pairs(reach, output_type="ndarray")
    if len(pairs) == 0:
        return True
    i, j = pairs[:, 0], pairs[:, 1]
    along = np.abs(s[i] - s[j])
    along = np.minimum(along, lap_m - along)
    d = np.linalg.norm(pts[i] - pts[j], axis=1)
    far_along = along > 1.6 * d + 2.0 * (half[i] + half[j])  # neighbours along the lap are close by nature
    return not np.any(far_along & (d < half[i] + half[j] + CLEARANCE_M))


def random_track(rng: np.random.Generator, spec: TrackSpec | None = None, name: str = "procedural") -> ProceduralTrack:
    """Draw one track (see the module docstring); raises :class:`TrackError` if no draw is accepted."""
    spec = spec or TrackSpec()
    lap_lo, lap_hi = spec.lap_range
    for attempt in range(1, MAX_ATTEMPTS + 1):
        lap_target = float(np.exp(rng.uniform(np.log(lap_lo), np.log(lap_hi))))
        pieces, kinds = _profile(rng, spec, lap_target)
        heading0 = float(rng.uniform(0.0, 2.0 * np.pi))
        ds0 = 0.05
        kappa = _closed_curvature(pieces, spec, heading0, ds0)
        if kappa is None:
            continue
        lap0 = len(kappa) * ds0
        scale = lap_target / lap0
        r_gen = RADIUS_MARGIN * spec.min_radius
        if np.abs(kappa).max() / scale > 1.0 / r_gen:
            scale = r_gen * float(np.abs(kappa).max()) * 1.001  # as small as the radius allows
            if not lap_lo <= scale * lap0 <= lap_hi:
                continue
        ds = ds0 * scale
        kappa = kappa / scale
        lap_m = len(kappa) * ds
        full, theta = _integrate(np.append(kappa, kappa[0]), ds, heading0)
        xy, theta = full[:-1], theta[:-1]
        xy = xy - np.outer(np.arange(len(xy)) / len(xy), full[-1] - full[0])  # residue of the closing straight
        xy -= 0.5 * (xy.max(axis=0) + xy.min(axis=0))
        width = _width(rng, kappa, ds, lap_m, spec)
        if not _clearance_ok(xy, width, lap_m):
            continue
        keep = max(1, int(round(SPACING_M / ds)))
        left = np.column_stack([-np.sin(theta), np.cos(theta)])
        inner = (xy + left * (0.5 * width)[:, None])[::keep]
        outer = (xy - left * (0.5 * width)[:, None])[::keep]
        try:
            track = Track(inner, outer, name=name, datum=MARIETTA_DATUM)
        except BoundaryError:
            continue
        if track.min_radius() < spec.min_radius:  # the boundaries' equidistant line, as every user measures it
            continue
        return ProceduralTrack(track, xy, kappa, width, lap_m, kinds, attempt)
    raise TrackError(f"no procedural track accepted in {MAX_ATTEMPTS} draws (spec {spec})")


def track_for_run(seed: int, index: int, spec: TrackSpec | None = None) -> ProceduralTrack:
    """The procedural track of run ``index`` of a world seed (its own seed stream: adding runs changes none)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 0x7AC4]))
    return random_track(rng, spec, name=f"procedural-{seed}-{index:03d}")
