"""The fixed scenery of a synthetic world, and per-run appearance (used by :mod:`costmap_data.sim.render`).

A :class:`World` is drawn once per world seed: ground textures (a fine grain tile and a low-frequency patch
field, both periodic), the tyre-mark pattern on the track, the palette of dirt / grass / pipe, and distant
landmarks (buildings and trees) standing on a ring 40-80 m from the track's centre, so the view tells where on
the track the car is. An :class:`Appearance` is drawn once per run: lighting, exposure, white balance, sun
direction, haze, vignetting, sensor noise and the JPEG quality the logger should use.

Colours are BGR in 0..255 (as OpenCV). Positions are in ``map`` (m).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from costmap_data.sim.scenery import Landmark, TyreMark, periodic_noise  # re-exported
from costmap_data.types import F32, F64

GRAIN_TILE = 1024
"""Grain tile size (texels); at :data:`GRAIN_RESOLUTION` it repeats every 5.12 m."""
GRAIN_RESOLUTION = 0.005
"""Metres per grain texel."""
PATCH_TILE = 256
CLOUD_TILE = 256
CLOUD_RESOLUTION = 80.0
"""Metres per cloud texel on the cloud layer (the field repeats every ~20 km)."""
CLOUD_HEIGHT = 1000.0
"""Height of the cloud layer above the ground (m)."""
PATCH_RESOLUTION = 0.25
"""Metres per patch-field texel (the field repeats every 64 m)."""
MAX_ALBEDO_TEXELS = 4.0e6
"""Largest ground raster (texels); a 40 x 40 m survey fits at 2 cm, a 100 x 100 m one gets 5 cm."""
LANDMARK_RING = (40.0, 80.0)
"""Landmark distances from the track centre (m), widened so they stay >= 20 m from the track."""


def _resample_ring(ring: F64, n: int) -> F64:
    """``n`` points evenly spaced by arc length along a closed ring ``(N, 2)``."""
    closed = np.vstack([ring, ring[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.column_stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])])


def _signed_area(ring: F64) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def lateral_lines(inner: F64, outer: F64, fractions: F64, n: int = 800) -> list[F64]:
    """Closed lines between the boundaries at lateral ``fractions`` (0 = inner, 1 = outer), ``(n, 2)`` each.

    Both rings are resampled to ``n`` points by arc length, oriented alike and aligned at the outer point
    nearest to the inner ring's first point; good for smooth, roughly convex tracks like AutoRally's.
    """
    a = _resample_ring(np.asarray(inner, dtype=np.float64), n)
    b = _resample_ring(np.asarray(outer, dtype=np.float64), n)
    if np.sign(_signed_area(a)) != np.sign(_signed_area(b)):
        b = b[::-1]
    k = int(np.argmin(np.linalg.norm(b - a[0], axis=1)))
    b = np.roll(b, -k, axis=0)
    return [(1.0 - f) * a + f * b for f in np.asarray(fractions, dtype=np.float64)]


@dataclass
class World:
    """Everything fixed for a world seed (see the module docstring)."""

    seed: int
    grain: NDArray[np.uint8]
    """(GRAIN_TILE, GRAIN_TILE) luminance grain, mean 128, periodic."""
    patches: F32
    """(PATCH_TILE, PATCH_TILE, 3) periodic low-frequency fields in ~[-2.5, 2.5]: dirt, grass, loose-dirt mix."""
    tyre_marks: list[TyreMark]
    landmarks: list[Landmark]
    palette: dict[str, tuple[float, float, float]]
    clouds: F32 = field(default_factory=lambda: np.zeros((8, 8), np.float32))
    """(CLOUD_TILE, CLOUD_TILE) periodic field, values spread uniformly over [0, 1): where it exceeds
    ``1 - Appearance.cloud_cover`` the sky is cloudy."""
    grain_resolution: float = GRAIN_RESOLUTION
    patch_resolution: float = PATCH_RESOLUTION
    surface: str = "dirt"
    """Track surface kind (:data:`costmap_data.sim.variety.SURFACES`)."""
    offtrack: str = "grass"
    boundary: str = "pipes"
    """Boundary markers: pipes, tyres, cones, berms, none (:func:`costmap_data.sim.variety.draw_boundary`)."""

    @classmethod
    def generate(cls, track: Any, seed: int, varied: bool = False) -> World:
        """Draw a world for ``track`` (anything with ``inner`` (N, 2) and ``outer`` (M, 2) map boundaries).

        ``varied``: also draw the surface, off-track ground, boundary kind, grain and scenery density and trees
        near the track (:func:`costmap_data.sim.variety.vary_world`); without it the world is as it always was.
        """
        world = cls._generate(track, seed)
        if not varied:
            return world
        from costmap_data.sim.variety import vary_world

        return vary_world(world, track, np.random.default_rng([int(seed), 0x5CE9E, 5]))

    @classmethod
    def _generate(cls, track: Any, seed: int) -> World:
        def stream(part: int) -> np.random.Generator:  # one generator per part: editing one leaves the others
            return np.random.default_rng([int(seed), 0x5CE9E, part])

        rng = stream(0)
        inner = np.asarray(track.inner, dtype=np.float64)
        outer = np.asarray(track.outer, dtype=np.float64)
        # grain: fine speckle (stones, clods) plus a little mid-frequency texture
        g = 0.7 * periodic_noise(rng, GRAIN_TILE, 0.3)[..., 0] + 0.5 * periodic_noise(rng, GRAIN_TILE, 1.6)[..., 0]
        grain = np.clip(128.0 + 22.0 * g, 0, 255).astype(np.uint8)
        patches = periodic_noise(rng, PATCH_TILE, 2.4, channels=3)
        # tyre marks: racing lines at a few lateral positions, each with a little wander
        marks: list[TyreMark] = []
        n_lines = int(rng.integers(5, 10))
        fracs = np.clip(rng.normal(0.5, 0.17, n_lines), 0.12, 0.88)
        for line in lateral_lines(inner, outer, fracs):
            wobble = periodic_noise(rng, 64, 3.0)[:, 0, 0]
            t = np.linspace(0.0, 64.0, len(line), endpoint=False)
            offs = np.interp(t, np.arange(65), np.append(wobble, wobble[0])) * 0.12
            tangent = np.roll(line, -1, axis=0) - np.roll(line, 1, axis=0)
            normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
            normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-12
            for side in (-1.0, 1.0):  # the two wheel tracks of the 1:5 car, ~0.5 m apart
                pts = line + normal * (offs[:, None] + side * rng.uniform(0.22, 0.28))
                marks.append(TyreMark(pts, float(rng.uniform(0.04, 0.08)), float(rng.uniform(0.1, 0.25))))
        centre = 0.5 * (outer.min(axis=0) + outer.max(axis=0))
        track_radius = float(np.max(np.linalg.norm(outer - centre, axis=1)))
        r_lo = max(LANDMARK_RING[0], track_radius + 20.0)
        r_hi = r_lo + (LANDMARK_RING[1] - LANDMARK_RING[0])
        landmarks = _landmarks(stream(1), centre, r_lo, r_hi)
        rng = stream(2)
        # dirt: brightness varies by world, hue only a little (it stays brown: red > green > blue)
        jitter = rng.uniform(0.88, 1.12) * (1.0 + rng.uniform(-0.03, 0.03, 3))
        palette = {
            "dirt": tuple(float(v) for v in np.array([72.0, 108.0, 152.0]) * jitter),  # Georgia red clay
            "loose_dirt": tuple(float(v) for v in np.array([70.0, 98.0, 130.0]) * jitter),
            "grass": tuple(float(v) for v in np.array([52.0, 112.0, 78.0]) * rng.uniform(0.85, 1.15, 3)),
            "pipe": (26.0, 27.0, 30.0),
            "pipe_highlight": (58.0, 60.0, 64.0),
            "sky_horizon": (235.0, 222.0, 205.0),
            "sky_zenith": tuple(float(v) for v in np.array([200.0, 140.0, 85.0]) * rng.uniform(0.9, 1.1, 3)),
            "haze": (215.0, 205.0, 195.0),
            "cloud": (238.0, 236.0, 234.0),
            "cloud_shadow": (190.0, 186.0, 184.0),
            "window": (70.0, 62.0, 55.0),
        }
        field_ = periodic_noise(stream(3), CLOUD_TILE, 3.2)[..., 0].ravel()
        clouds = np.empty_like(field_)
        clouds[np.argsort(field_)] = np.arange(field_.size, dtype=np.float32) / field_.size  # uniform ranks
        return cls(seed=int(seed), grain=grain, patches=patches, tyre_marks=marks, landmarks=landmarks,
                   palette=palette, clouds=clouds.reshape(CLOUD_TILE, CLOUD_TILE))  # type: ignore[arg-type]


def _landmarks(rng: np.random.Generator, centre: F64, r_lo: float, r_hi: float) -> list[Landmark]:
    out: list[Landmark] = []
    n_buildings, n_trees = int(rng.integers(12, 20)), int(rng.integers(40, 70))
    walls = np.array([[170, 180, 190], [120, 130, 150], [80, 90, 140], [200, 200, 200], [150, 150, 140]], float)
    for _ in range(n_buildings):
        a, r = rng.uniform(0, 2 * np.pi), rng.uniform(r_lo + 5.0, r_hi)
        x, y = centre + r * np.array([np.cos(a), np.sin(a)])
        wall = walls[rng.integers(len(walls))] * rng.uniform(0.85, 1.15)
        roof = np.array([60.0, 60.0, 70.0]) * rng.uniform(0.6, 1.4)
        out.append(Landmark("building", float(x), float(y), float(rng.uniform(6, 22)), float(rng.uniform(6, 16)),
                            float(rng.uniform(3.5, 14.0)), float(rng.uniform(0, np.pi)),
                            tuple(float(v) for v in wall), tuple(float(v) for v in roof),  # type: ignore[arg-type]
                            windows=bool(rng.uniform() < 0.7)))
    for _ in range(n_trees):
        a, r = rng.uniform(0, 2 * np.pi), rng.uniform(r_lo, r_hi)
        x, y = centre + r * np.array([np.cos(a), np.sin(a)])
        crown = float(rng.uniform(3.0, 8.0))
        leaf = np.array([40.0, 90.0, 55.0]) * rng.uniform(0.6, 1.3, 3)
        shape = 1.0 + 0.15 * periodic_noise(rng, 16, 1.0)[:, 0, 0]
        out.append(Landmark("tree", float(x), float(y), crown, crown, float(crown + rng.uniform(1.5, 6.0)), 0.0,
                            tuple(float(v) for v in leaf), (40.0, 55.0, 70.0),  # type: ignore[arg-type]
                            trunk_height=float(rng.uniform(1.5, 3.5)), shape=shape.astype(np.float64)))
    return out


def _white_balance(temperature: float, tint: float) -> tuple[float, float, float]:
    """BGR gains of a white-balance error: ``temperature`` > 0 is warmer (more red, less blue), ``tint`` > 0
    greener; the two axes along which a camera's automatic white balance actually errs."""
    return (1.0 - temperature, 1.0 + tint, 1.0 + temperature)


@dataclass
class Appearance:
    """Per-run conditions. Gains multiply linear-ish BGR; ``noise_sigma`` is in 8-bit digital numbers."""

    light: float = 1.0
    """Sun / overcast brightness gain."""
    exposure: float = 1.0
    """Camera exposure gain."""
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Per-channel BGR gains."""
    sun_azimuth: float = 0.8
    """Sun direction azimuth in map (rad, from +x towards +y)."""
    sun_elevation: float = 0.8
    """Sun elevation (rad)."""
    haze_distance: float = 800.0
    """Distance (m) at which ~63 % of the colour is haze."""
    vignetting: float = 0.25
    """Brightness loss at the image corners (0..1)."""
    noise_sigma: float = 2.0
    """Std of the additive sensor noise (DN)."""
    cloud_cover: float = 0.3
    """Fraction of the sky covered by clouds (0 = clear)."""
    jpeg_quality: int = 90
    """JPEG quality the camera driver encodes with (used by the logger, not the renderer)."""
    shadows: float = 0.0
    """Darkening of the ground in the scenery's cast shadows (0: none, e.g. overcast; ~0.6: bright sun)."""
    exposure_s: float = 0.0
    """Exposure time (s): motion blur from the car's speed and yaw rate (0: none)."""
    lens_dirt: float = 0.0
    """Strongest light loss of the smudges on the lens (0: clean)."""
    lens_dirt_seed: int = 0
    drift_exposure: float = 0.0
    """Relative amplitude of the auto-exposure's slow drift over the run."""
    drift_white_balance: float = 0.0
    """Amplitude of the white balance's slow drift (temperature units of :func:`_white_balance`)."""
    drift_period_s: float = 20.0
    drift_phase: float = 0.0

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Appearance:
        """Draw a run's conditions (overcast to bright sun, warm to cool white balance)."""
        return cls(
            light=float(rng.uniform(0.75, 1.2)),
            exposure=float(rng.uniform(0.9, 1.1)),
            white_balance=_white_balance(float(rng.uniform(-0.08, 0.08)), float(rng.uniform(-0.03, 0.03))),
            sun_azimuth=float(rng.uniform(0, 2 * np.pi)),
            sun_elevation=float(rng.uniform(np.deg2rad(20), np.deg2rad(70))),
            haze_distance=float(rng.uniform(400.0, 1500.0)),
            vignetting=float(rng.uniform(0.1, 0.35)),
            noise_sigma=float(rng.uniform(1.0, 4.0)),
            jpeg_quality=int(rng.integers(80, 96)),
            cloud_cover=float(rng.uniform(0.0, 0.8)),
        )

    def varied(self, rng: np.random.Generator) -> Appearance:
        """These conditions widened for randomised worlds: overcast to hard sun with cast shadows, lower sun,
        longer exposures (motion blur), lens dirt, exposure and white-balance drift, JPEG quality 55-95."""
        from dataclasses import replace as _replace

        overcast = float(rng.uniform(0.0, 1.0)) ** 1.5
        light = float(rng.uniform(0.55, 0.85) if overcast > 0.6 else rng.uniform(0.8, 1.3))
        return _replace(
            self, light=light, exposure=float(rng.uniform(0.8, 1.2)),
            white_balance=_white_balance(float(rng.uniform(-0.12, 0.12)), float(rng.uniform(-0.05, 0.05))),
            sun_elevation=float(rng.uniform(np.deg2rad(12), np.deg2rad(75))),
            cloud_cover=float(np.clip(overcast + rng.uniform(-0.1, 0.1), 0.0, 1.0)),
            shadows=float((1.0 - overcast) * rng.uniform(0.35, 0.7)),
            exposure_s=float(np.exp(rng.uniform(np.log(0.001), np.log(0.012)))),
            lens_dirt=float(rng.uniform(0.05, 0.25)) if rng.random() < 0.5 else 0.0,
            lens_dirt_seed=int(rng.integers(1 << 30)),
            vignetting=float(rng.uniform(0.05, 0.5)), noise_sigma=float(rng.uniform(1.0, 6.0)),
            drift_exposure=float(rng.uniform(0.0, 0.15)), drift_white_balance=float(rng.uniform(0.0, 0.04)),
            drift_period_s=float(rng.uniform(8.0, 40.0)), drift_phase=float(rng.uniform(0.0, 2 * np.pi)),
            jpeg_quality=int(rng.integers(55, 96)),
        )

    def frame_gains(self, t_s: float) -> tuple[float, float, float] | None:
        """BGR multipliers of the exposure / white-balance drift at ``t_s`` into the run (None: no drift)."""
        if self.drift_exposure == 0.0 and self.drift_white_balance == 0.0:
            return None
        ph = 2.0 * np.pi * t_s / self.drift_period_s + self.drift_phase
        e = 1.0 + self.drift_exposure * np.sin(ph)
        wb = _white_balance(self.drift_white_balance * np.sin(0.61 * ph + 1.0), 0.0)
        return (float(e * wb[0]), float(e * wb[1]), float(e * wb[2]))

    def gains(self) -> F64:
        """BGR gains (3,) = light * exposure * white balance."""
        return self.light * self.exposure * np.asarray(self.white_balance, dtype=np.float64)

    def key(self) -> tuple[float, ...]:
        """A hashable identity (for the renderer's per-appearance caches)."""
        return (self.light, self.exposure, *self.white_balance, self.sun_azimuth, self.sun_elevation,
                self.haze_distance, self.vignetting, self.noise_sigma, self.cloud_cover, self.shadows,
                self.lens_dirt, self.lens_dirt_seed)


def _wrap_pyramid(tile: NDArray[np.uint8], levels: int) -> list[NDArray[np.uint8]]:
    """Gaussian pyramid of a periodic tile (wrap-padded so level edges stay seamless)."""
    import cv2

    out = [np.ascontiguousarray(tile)]
    for _ in range(levels):
        prev = out[-1]
        if min(prev.shape[:2]) < 8:
            break
        pad = np.pad(prev, [(4, 4), (4, 4)] + [(0, 0)] * (prev.ndim - 2), mode="wrap")
        out.append(np.ascontiguousarray(cv2.pyrDown(pad)[2:-2, 2:-2]))
    return out


@dataclass
class GroundRaster:
    """The track area's ground albedo in map: texel (i, j) centre at ``(x0 + j * res, y0 + i * res)``."""

    levels: list[NDArray[np.uint8]]
    """Gaussian pyramid of the (H, W, 3) BGR albedo; level L has texels 2**L times larger."""
    x0: float
    y0: float
    resolution: float
    outside: tuple[float, float, float]
    """Albedo used beyond the raster (plain grass)."""


def ground_albedo(world: World, track: Any, costmap: Any, resolution: float = 0.02, levels: int = 6,
                  max_texels: float = MAX_ALBEDO_TEXELS) -> GroundRaster:
    """Rasterise the ground of the cost map's extent: dirt where channel0 < 1 (with tyre marks), dark pipes
    (0.12 m, centred on the surveyed boundaries), loose dirt just outside, grass beyond.

    ``costmap`` needs ``x_bounds``, ``y_bounds``, ``resolution`` (or ``pixels_per_meter``) and a vectorised
    ``sample(x, y)``. ``resolution`` (m per texel) is coarsened if the raster would exceed ``max_texels``.
    """
    import cv2

    (xa, xb), (ya, yb) = costmap.x_bounds, costmap.y_bounds
    # bounded memory for large surveys (the float intermediates are ~60 bytes per texel)
    resolution = max(float(resolution), float(np.sqrt((xb - xa) * (yb - ya) / max_texels)))
    cost_res = float(getattr(costmap, "resolution", 0.0) or 1.0 / float(costmap.pixels_per_meter))
    k = max(1, int(round(min(0.05, cost_res) / resolution)))  # cost sampled every k texels
    ncx, ncy = int(np.ceil((xb - xa) / (resolution * k))), int(np.ceil((yb - ya) / (resolution * k)))
    nx, ny = ncx * k, ncy * k
    x0, y0 = xa + 0.5 * resolution, ya + 0.5 * resolution
    xs_c = x0 + (np.arange(ncx) * k + (k - 1) / 2) * resolution
    ys_c = y0 + (np.arange(ncy) * k + (k - 1) / 2) * resolution
    cost_c = costmap.sample(xs_c[None, :], ys_c[:, None]).astype(np.float32)
    cost = cv2.resize(cost_c, (nx, ny), interpolation=cv2.INTER_LINEAR) if k > 1 else cost_c
    # low-frequency patches, periodic, sampled at every texel
    jj, ii = np.meshgrid(np.arange(nx, dtype=np.float32), np.arange(ny, dtype=np.float32))
    scale = resolution / world.patch_resolution
    px = (jj * scale + np.float32((x0 / world.patch_resolution) % PATCH_TILE)).astype(np.float32)
    py = (ii * scale + np.float32((y0 / world.patch_resolution) % PATCH_TILE)).astype(np.float32)
    del jj, ii
    patch = cv2.remap(world.patches, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    del px, py
    pal = {k_: np.asarray(v, dtype=np.float32) for k_, v in world.palette.items()}
    dirt = pal["dirt"] * (1.0 + 0.08 * patch[..., :1])
    loose = pal["loose_dirt"] * (1.0 + 0.10 * patch[..., 2:3])
    grass = pal["grass"] * (1.0 + 0.16 * patch[..., 1:2])
    w_loose = np.clip((1.3 + 0.2 * patch[..., 2:3] - cost[..., None]) / 0.15, 0.0, 1.0)
    col = grass + (loose - grass) * w_loose
    del loose, grass, w_loose
    w_track = np.clip((1.0 - cost[..., None]) / 0.02 + 0.5, 0.0, 1.0)
    # tyre marks darken the dirt only
    marks = np.zeros((ny, nx), np.uint8)
    shift = 4
    for mark in world.tyre_marks:
        pts = np.round(((mark.points - [x0, y0]) / resolution) * (1 << shift)).astype(np.int32)
        cv2.polylines(marks, [pts], True, int(round(255 * mark.strength)), max(1, round(mark.width / resolution)),
                      cv2.LINE_AA, shift)
    mk = cv2.GaussianBlur(marks, (0, 0), 1.0).astype(np.float32)[..., None] / 255.0
    dirt *= 1.0 - mk
    col += (dirt - col) * w_track
    del dirt, mk, w_track
    if world.boundary != "pipes":
        from costmap_data.sim.variety import draw_boundary

        rings = [np.asarray(r, np.float64) for r in (track.inner, track.outer)]
        m, marker = draw_boundary(world.boundary, rings, float(x0), float(y0), resolution, (ny, nx), pal)
        col += (marker - col) * m
        return _albedo_raster(col, levels, pal, x0, y0, resolution)
    # boundary pipes, flat on the ground, with a faint highlight along their crest
    pipe = np.zeros((ny, nx), np.uint8)
    crest = np.zeros((ny, nx), np.uint8)
    for ring in (track.inner, track.outer):
        pts = np.round(((np.asarray(ring, np.float64) - [x0, y0]) / resolution) * (1 << shift)).astype(np.int32)
        cv2.polylines(pipe, [pts], True, 255, max(1, round(0.12 / resolution)), cv2.LINE_AA, shift)
        cv2.polylines(crest, [pts], True, 160, max(1, round(0.025 / resolution)), cv2.LINE_AA, shift)
    m = pipe.astype(np.float32)[..., None] / 255.0
    pipe_col = pal["pipe"] + (pal["pipe_highlight"] - pal["pipe"]) * (crest.astype(np.float32)[..., None] / 255.0)
    col += (pipe_col - col) * m
    return _albedo_raster(col, levels, pal, x0, y0, resolution)


def _albedo_raster(col: Any, levels: int, pal: dict[str, Any], x0: float, y0: float,
                   resolution: float) -> GroundRaster:
    import cv2

    albedo = np.clip(col, 0, 255).astype(np.uint8)
    pyramid = [albedo]
    for _ in range(levels - 1):
        if min(pyramid[-1].shape[:2]) < 16:
            break
        pyramid.append(cv2.pyrDown(pyramid[-1]))
    grass = pal["grass"]
    return GroundRaster(pyramid, float(x0), float(y0), float(resolution),
                        (float(grass[0]), float(grass[1]), float(grass[2])))


def grain_pyramid(world: World, levels: int = 9) -> list[NDArray[np.uint8]]:
    """Pyramid of the world's grain tile (each level periodic)."""
    return _wrap_pyramid(world.grain, levels)
