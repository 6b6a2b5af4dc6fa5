"""The camera renderer of the synthetic world: what the car's camera sees from a pose, fast.

Every pixel's ray goes through the exact camera model (plumb_bob distortion included): the rays are computed once
(:meth:`CameraModel.pixel_rays`), and per frame one 3x3 transform of them gives, for every pixel, the homogeneous
texel of the ground point it sees (ground = plane z = 0 of ``map``), so the ground is a few ``cv2.remap`` calls
from a Gaussian pyramid of the ground albedo (level chosen per band of rows by the pixel footprint, i.e. mip
mapping). Above the horizon a sky gradient; distant landmarks (buildings, trees) are 3-D boxes and billboards whose
outlines are clipped, densified and projected through the same camera model, so they parallax with the pose. Then
haze, lighting / exposure / white balance, vignetting and sensor noise. No per-pixel Python.

Limitation: the mip level is chosen per band of rows (the coarsest the row needs), which is right for the small
body roll of the car (< ~0.1 rad); with a strongly tilted horizon the far ground on the low side of a row is
rendered blurrier than a camera would see it.

The ground rendered on track is exactly where the cost map's channel0 < 1, and the dark pipe band (0.12 m) is
centred on the surveyed boundaries, so labels projected through the same camera and pose agree with the image.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from costmap_data.geometry.errors import GeometryError
from costmap_data.geometry.rig import Rig
from costmap_data.geometry.rotations import invert_se3
from costmap_data.sim.render_world import (
    CLOUD_HEIGHT,
    CLOUD_RESOLUTION,
    Appearance,
    GroundRaster,
    Landmark,
    World,
    grain_pyramid,
    ground_albedo,
)

__all__ = ["Appearance", "Renderer", "World"]

F32 = NDArray[Any]
"""float32 arrays (OpenCV's stubs type its results loosely)."""
U8 = NDArray[Any]
"""uint8 images."""

MAX_GROUND_RANGE = 1500.0
"""Ground farther than this (m) is drawn as haze (keeps texel coordinates bounded)."""
NOISE_PAD = 48
"""Extra rows/columns of the precomputed noise bank; each frame uses a random window of it."""
SKY_LUT = 256
SKY_SIN_MAX = 0.4
"""The sky LUT spans sin(elevation) in [0, SKY_SIN_MAX] (0-23.6 deg); higher sky takes the last colour."""
EDGE_STEPS = 10
"""Segments per landmark edge: straight 3-D edges bend under lens distortion, so outlines are densified."""
CLOUD_SUB = 4
"""Clouds are computed every CLOUD_SUB pixels and upsampled (they are smooth)."""
TERRAIN_SUB = 8
"""The terrain's texel shift is computed every TERRAIN_SUB pixels and interpolated (it is smooth)."""
TERRAIN_RANGE = 120.0
"""Beyond this distance (m) the ground is drawn on the plane z = 0."""
NEAR_Z = 0.3
"""Near clipping plane for landmarks (m, optical z)."""


def _clip_near(poly: NDArray[np.float64], z_near: float) -> NDArray[np.float64]:
    """Sutherland-Hodgman clip of a 3-D polygon ``(N, 3)`` (optical frame) to ``z >= z_near``."""
    if poly[:, 2].min() >= z_near:  # the usual case: wholly in front
        return poly
    out: list[NDArray[np.float64]] = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= z_near, b[2] >= z_near
        if ina:
            out.append(a)
        if ina != inb:
            t = (z_near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


def _densify(poly: NDArray[np.float64], steps: int) -> NDArray[np.float64]:
    if steps <= 1:
        return poly
    t = np.arange(steps)[:, None] / steps
    nxt = np.roll(poly, -1, axis=0)
    return (poly[:, None, :] + t[None] * (nxt - poly)[:, None, :]).reshape(-1, 3)


class Renderer:
    """Renders BGR frames of a world from vehicle poses.

    ``rig``: camera model and ``base_T_camera``; ``image_size`` ``(width, height)`` renders the camera scaled to
    that size (e.g. ``(640, 512)``), default the calibration's size. Construction precomputes the rays (cached
    on the camera model) and the ground albedo pyramid, 1-3 s; :meth:`render` then takes ~30-35 ms per
    1280x1024 frame and ~13-15 ms per 640x512 frame on one core (BENCHMARKS.md, ``scripts/bench_render.py``).
    ``ground_resolution``: metres per albedo texel. Not thread-safe (per-appearance caches).
    """

    def __init__(
        self, rig: Rig, track: Any, costmap: Any, world: World, image_size: tuple[int, int] | None = None,
        ground_resolution: float = 0.02, grain_subsample: int | None = None, terrain: Any = None,
    ) -> None:
        cam = rig.camera
        w, h = image_size if image_size is not None else cam.size
        self.width, self.height = int(w), int(h)
        self.camera = cam if (self.width, self.height) == cam.size else cam.scaled(self.width, self.height)
        self.base_T_camera = np.asarray(rig.base_T_camera, dtype=np.float64)
        self.world = world
        self.terrain = terrain if terrain is not None and not terrain.is_flat else None
        """:class:`costmap_data.sim.harder.Terrain` the ground follows (None: the plane z = 0)."""
        self.grain_subsample = int(grain_subsample) if grain_subsample else (2 if self.width > 800 else 1)
        """The grain (fine ground texture) is computed every ``grain_subsample`` pixels and upsampled: at
        1280x1024 the default 2 gives the grain detail of a 640x512 frame (the network's input) at a quarter of
        the cost."""
        rays = cam.pixel_rays(self.width, self.height)
        if not np.all(np.isfinite(rays)):
            raise GeometryError("camera model has pixels whose ray cannot be computed (distortion not invertible)")
        self._rays = np.ascontiguousarray(rays.astype(np.float32))  # (H, W, 3) unit rays, optical frame
        self._rays_sub = np.ascontiguousarray(self._rays[::CLOUD_SUB, ::CLOUD_SUB])
        self.ground: GroundRaster = ground_albedo(world, track, costmap, ground_resolution)
        self._grain = grain_pyramid(world)
        self._grain_mosaic = [np.ascontiguousarray(np.tile(g, (2, 2))) for g in self._grain]
        self._grain_k = self.ground.resolution / world.grain_resolution
        u, v = np.meshgrid(np.linspace(-1, 1, self.width, dtype=np.float32),
                           np.linspace(-1, 1, self.height, dtype=np.float32))
        self._r2 = (u * u + v * v) / 2.0  # 0 at the centre, 1 at the corners
        bank_rng = np.random.default_rng([int(world.seed), 0x401_5E])
        self._noise = bank_rng.standard_normal(
            (self.height + NOISE_PAD, self.width + NOISE_PAD, 3), dtype=np.float32).astype(np.float16)
        self._view_half_angle = float(np.arccos(np.clip(rays[..., 2].min(), -1.0, 1.0)))
        lms = world.landmarks
        self._lm_centres = np.array([[lm.x, lm.y, lm.height / 2] for lm in lms]).reshape(-1, 3)
        self._lm_radii = np.array([0.5 * np.sqrt(lm.width ** 2 + lm.depth ** 2 + lm.height ** 2) for lm in lms])
        self._cache_key: tuple[float, ...] | None = None
        self._cache: dict[str, Any] = {}

    # -- per-appearance state ---------------------------------------------------------------------------------
    def material_colors(self, appearance: Appearance) -> dict[str, NDArray[np.float64]]:
        """Expected BGR (0..255) of the plain materials under ``appearance`` (before grain, vignetting, noise)."""
        g = appearance.gains()
        return {k: np.asarray(v, dtype=np.float64) * g for k, v in self.world.palette.items()}

    def _prepare(self, appearance: Appearance) -> dict[str, Any]:
        key = appearance.key()
        if key == self._cache_key:
            return self._cache
        g = appearance.gains()
        scal = (float(g[0]), float(g[1]), float(g[2]), 0.0)
        pal = self.material_colors(appearance)
        levels = [cv2.multiply(lv, scal) for lv in self.ground.levels]
        if appearance.shadows > 0 and self.world.landmarks:
            levels = self._shadowed(levels, appearance)
        outside = tuple(float(v) for v in np.asarray(self.ground.outside) * g)
        # sky colour vs sqrt(sin(elevation)): haze at the horizon, horizon colour, then zenith
        t = np.sqrt(np.linspace(0.0, SKY_SIN_MAX, SKY_LUT))[:, None]  # LUT index i <-> sin(elev) = i / 255 * max
        hz, hor, zen = pal["haze"], pal["sky_horizon"], pal["sky_zenith"]
        up = np.clip((t - 0.15) / 0.85, 0.0, 1.0) ** 0.8
        lut = np.where(t < 0.15, hz + (hor - hz) * (t / 0.15), hor + (zen - hor) * up)
        sky_lut = np.clip(lut, 0, 255).astype(np.uint8)[None]  # (1, SKY_LUT, 3)
        trans = 1.0 - appearance.vignetting * self._r2
        if appearance.lens_dirt > 0:
            from costmap_data.sim.variety import lens_dirt

            trans = trans * lens_dirt(appearance.lens_dirt_seed, appearance.lens_dirt, self.width, self.height)
        vig = np.clip(255.0 * trans, 0, 255).astype(np.uint8)
        noise = self._noise.astype(np.float32) * np.float32(appearance.noise_sigma)
        pos = np.clip(np.rint(noise), 0, 255).astype(np.uint8)
        neg = np.clip(np.rint(-noise), 0, 255).astype(np.uint8)
        sun = np.array([np.cos(appearance.sun_elevation) * np.cos(appearance.sun_azimuth),
                        np.cos(appearance.sun_elevation) * np.sin(appearance.sun_azimuth),
                        np.sin(appearance.sun_elevation)])
        self._cache = {
            "levels": levels, "outside": outside, "sky_lut": sky_lut, "vig": cv2.merge([vig, vig, vig]),
            "noise_pos": pos, "noise_neg": neg, "gains": g, "haze": pal["haze"], "sun": sun,
            "haze_distance": appearance.haze_distance, "cloud_cover": appearance.cloud_cover,
            "cloud": pal["cloud"], "cloud_shadow": pal["cloud_shadow"], "window": pal["window"],
        }
        self._cache_key = key
        return self._cache

    def _shadowed(self, levels: list[U8], appearance: Appearance) -> list[U8]:
        """The albedo pyramid darkened in the scenery's cast shadows for this appearance's sun."""
        from costmap_data.sim.variety import shadow_raster

        gr = self.ground
        ny, nx = gr.levels[0].shape[:2]
        cover = shadow_raster(self.world.landmarks, appearance.sun_azimuth, appearance.sun_elevation,
                              gr.x0, gr.y0, gr.resolution, (ny, nx))
        if not cover.any():
            return levels
        light = np.clip(255.0 * (1.0 - appearance.shadows * cover), 0, 255).astype(np.uint8)
        out = []
        for lv in levels:
            f = light if lv.shape[:2] == light.shape else cv2.resize(light, (lv.shape[1], lv.shape[0]),
                                                                       interpolation=cv2.INTER_AREA)
            out.append(cv2.multiply(lv, cv2.merge([f, f, f]), scale=1.0 / 255.0))
        return out

    # -- rendering ----------------------------------------------------------------------------------------------
    def render(self, map_T_base: NDArray[np.float64], appearance: Appearance, rng: np.random.Generator,
               motion: tuple[float, float] | None = None, gains: tuple[float, float, float] | None = None) -> U8:
        """The camera frame ``(H, W, 3)`` uint8 BGR seen from the vehicle pose ``map_T_base`` (4, 4).

        ``motion`` ``(speed m/s, yaw rate rad/s)`` blurs the frame over ``appearance.exposure_s``; ``gains``
        (BGR) multiply it (exposure / white-balance drift). Deterministic given the inputs and the generator's
        state (``rng`` draws only the sensor noise).
        """
        T = np.asarray(map_T_base, dtype=np.float64)
        if T.shape != (4, 4):
            raise GeometryError(f"map_T_base must be 4x4, got shape {T.shape}")
        st = self._prepare(appearance)
        map_T_cam = T @ self.base_T_camera
        st["map_T_cam"] = map_T_cam
        R, c = map_T_cam[:3, :3], map_T_cam[:3, 3]
        H, W = self.height, self.width
        out = np.empty((H, W, 3), np.uint8)
        gr = self.ground
        cz = float(c[2])
        if cz > 1e-3:
            # homogeneous texel (col * w, row * w, w) of the ground point of each ray; w = -d_z (> 0 on ground)
            M = np.array([[cz / gr.resolution, 0.0, -(c[0] - gr.x0) / gr.resolution],
                          [0.0, cz / gr.resolution, -(c[1] - gr.y0) / gr.resolution],
                          [0.0, 0.0, -1.0]])
        else:  # camera at or below the ground plane: nothing of the ground is visible
            M = np.diag([1.0, 1.0, -1.0])
        A = (M @ R).astype(np.float32)
        hom = cv2.transform(self._rays, A)
        sin_dep = cv2.transform(self._rays, A[2:3])  # (H, W) = hom[..., 2]: sine of each ray's depression
        thr = cz / MAX_GROUND_RANGE if cz > 1e-3 else np.inf  # ground: sin(depression) above the far limit
        row_max = sin_dep.max(axis=1)
        row_min = sin_dep.min(axis=1)
        rows_g = np.flatnonzero(row_max > thr)
        rows_s = np.flatnonzero(row_min <= thr)
        r_sky = int(rows_s[-1]) + 1 if len(rows_s) else 0  # rows [0, r_sky) hold some sky
        if len(rows_g):
            self._draw_ground(out, hom, sin_dep, row_min, thr, int(rows_g[0]), r_sky, st, cz)
        if r_sky:
            cv2.copyTo(self._sky(sin_dep, map_T_cam, r_sky, st), (sin_dep[:r_sky] <= thr).view(np.uint8),
                       out[:r_sky])
        self._draw_landmarks(out, map_T_cam, st)
        if motion is not None and appearance.exposure_s > 0:
            from costmap_data.sim.variety import motion_blur

            out = motion_blur(out, row_max, float(self.camera.K[0, 0]), float(self.camera.K[1, 1]), cz,
                              float(motion[0]), float(motion[1]), appearance.exposure_s)
        if gains is not None:
            cv2.multiply(out, (*gains, 0.0), out)
        cv2.multiply(out, st["vig"], out, scale=1.0 / 255.0)
        oy, ox = (int(v) for v in rng.integers(0, NOISE_PAD + 1, 2))
        cv2.add(out, st["noise_pos"][oy:oy + H, ox:ox + W], out)
        cv2.subtract(out, st["noise_neg"][oy:oy + H, ox:ox + W], out)
        return out

    def _draw_ground(self, out: U8, hom: F32, sin_dep: F32, row_min: F32, thr: float, r0: int, r_sky: int,
                     st: dict[str, Any], cz: float) -> None:
        """Ground rows ``[r0, H)``; rows below ``r_sky`` also hold sky (their texel coordinates are clamped)."""
        W = self.width
        hb = hom[r0:]
        if r_sky > r0:
            view = hb[: r_sky - r0, :, 2]
            np.maximum(view, np.float32(thr), out=view)  # keep the texel coordinates of sky pixels bounded
        coords = cv2.convertPointsFromHomogeneous(hb.reshape(-1, 1, 3)).reshape(len(hb), W, 2)
        if self.terrain is not None:
            coords += self._terrain_shift(st["map_T_cam"], r0)
        # footprint per row (level-0 texels) from the row and column steps at a few columns: the albedo level
        # follows the finer of the two (keeps thin pipes and marks crossing the view), the grain level their
        # geometric mean (the grain is noise; blurring it more avoids shimmer)
        cols = np.linspace(0, W - 2, 9).astype(int)
        d_r = np.linalg.norm(coords[1:, cols] - coords[:-1, cols], axis=-1)
        d_r = np.concatenate([d_r, d_r[-1:]], axis=0)
        d_c = np.linalg.norm(coords[:, cols + 1] - coords[:, cols], axis=-1)
        on = sin_dep[r0:, cols] > thr
        fp_min = np.where(on, np.minimum(d_r, d_c), 0.0).max(axis=1)
        fp_gm = np.where(on, np.sqrt(d_r * d_c), 0.0).max(axis=1)
        n_m, n_g = len(st["levels"]) - 1, len(self._grain) - 1
        lev_m = np.minimum(np.floor(np.log2(np.maximum(fp_min, 1.0))).astype(int), n_m)
        lod_g = np.log2(np.maximum(fp_gm * self._grain_k * self.grain_subsample, 1.0))
        lev_g = np.minimum(np.floor(lod_g).astype(int), n_g)
        change = (np.diff(lev_m) != 0) | (np.diff(lev_g) != 0)
        bounds = np.flatnonzero(change) + 1
        starts = np.concatenate([[0], bounds]).astype(int)
        ends = np.concatenate([bounds, [len(lev_m)]]).astype(int)
        for a, b in zip(starts, ends, strict=True):
            lg, lm = int(lev_g[a]), int(lev_m[a])
            cm = coords[a:b]
            if lm:
                sm = 0.5 ** lm
                cm_l = cv2.transform(cm, np.array([[sm, 0, 0.5 * sm - 0.5], [0, sm, 0.5 * sm - 0.5]], np.float32))
            else:
                cm_l = cm
            band = out[r0 + a:r0 + b]  # rendered in place
            cv2.remap(st["levels"][lm], cm_l, None, cv2.INTER_LINEAR, dst=band, borderMode=cv2.BORDER_CONSTANT,
                      borderValue=st["outside"])
            sub = self.grain_subsample
            if sub > 1 and b - a >= 2 * sub:  # grain on a coarser pixel grid, then upsampled (it is noise)
                coarse_px = np.ascontiguousarray(cm[::sub, ::sub])
                grain = cv2.resize(self._grain_trilinear(coarse_px, lod_g[a:b:sub], lg, n_g), (W, b - a),
                                   interpolation=cv2.INTER_LINEAR)
            else:
                grain = self._grain_trilinear(cm, lod_g[a:b], lg, n_g)
            cv2.multiply(band, cv2.cvtColor(grain, cv2.COLOR_GRAY2BGR), band, scale=1.0 / 128.0)
        # haze over the far ground: rows whose farthest ground pixel is beyond 3 % of the haze distance
        L = float(st["haze_distance"])
        sd = sin_dep[r0:]
        far_rows = np.flatnonzero(row_min[r0:] < cz / (0.03 * L))
        if len(far_rows):
            r1 = int(far_rows[-1]) + 1
            dist = np.float32(cz) / np.maximum(sd[:r1], np.float32(1e-6))
            f = np.exp(dist * np.float32(-1.0 / L))  # fraction of the ground colour that remains
            f[sd[:r1] <= thr] = 1.0  # sky pixels of these rows keep their colour
            part = out[r0:r0 + r1]
            haze = np.empty_like(part)
            haze[:] = np.clip(st["haze"], 0, 255).astype(np.uint8)
            part[:] = cv2.blendLinear(part, haze, f, np.float32(1.0) - f)

    def _terrain_shift(self, map_T_cam: NDArray[np.float64], r0: int) -> F32:
        """Texel shift ``(H - r0, W, 2)`` from the plane z = 0 hit of each pixel's ray to its terrain hit.

        The terrain is smooth (tens of metres), so the shift is computed every TERRAIN_SUB pixels and
        interpolated; rays whose plane hit lies beyond TERRAIN_RANGE m keep the plane (the far ground is haze).
        """
        R, c = map_T_cam[:3, :3], map_T_cam[:3, 3]
        rays = self._rays[r0::TERRAIN_SUB, ::TERRAIN_SUB].astype(np.float64)
        d = rays @ R.T
        dz = d[..., 2]
        down = dz < -1e-6
        t0 = np.where(down, -c[2] / np.where(down, dz, -1.0), np.inf)
        assert self.terrain is not None
        p, ok = self.terrain.intersect(c, d, iterations=4)
        shift = (p[..., :2] - (c[:2] + t0[..., None] * d[..., :2])) / self.ground.resolution
        keep = ok & down & (t0 < TERRAIN_RANGE) & np.all(np.isfinite(shift), axis=-1)
        shift[~keep] = 0.0
        return np.asarray(cv2.resize(shift.astype(np.float32), (self.width, self.height - r0),
                                     interpolation=cv2.INTER_LINEAR), np.float32)

    def _grain_trilinear(self, cm: F32, lod: NDArray[np.float64], lg: int, n_g: int) -> U8:
        """Grain at texel coordinates ``cm`` (rows, cols, 2): level ``lg`` blended towards ``lg + 1`` by each
        row's fractional level ``lod - lg`` (trilinear filtering: no seams where the level changes)."""
        grain = self._grain_band(cm, lg)
        if lg < n_g:  # weights quantised to 1/8 and applied per run of rows
            q = np.rint(np.clip(lod - lg, 0.0, 1.0) * 8).astype(int)
            if q.max() > 0:
                first = int(np.argmax(q > 0))
                coarse = self._grain_band(cm[first:], lg + 1)
                runs = np.flatnonzero(np.diff(q[first:])) + 1
                for ra, rb in zip(np.r_[0, runs], np.r_[runs, len(q) - first], strict=True):
                    wq = q[first + ra] / 8.0
                    g = grain[first + ra:first + rb]
                    cv2.addWeighted(g, 1.0 - wq, coarse[ra:rb], wq, 0.0, dst=g)
        return grain

    def _grain_band(self, cm: F32, lg: int) -> U8:
        """Grain (level ``lg``) at level-0 albedo texel coordinates ``cm`` (rows, W, 2)."""
        gr = self.ground
        # grain texel (level lg) = ((x0 + col * res) / g_res + 0.5) * 2^-lg - 0.5, shifted by whole periods
        sg = 0.5 ** lg
        scale = self._grain_k * sg
        off = (np.array([gr.x0, gr.y0]) / self.world.grain_resolution + 0.5) * sg - 0.5
        edge = np.concatenate([cm[0], cm[-1], cm[:, 0], cm[:, -1]])[::7]
        edge = edge[np.all(np.isfinite(edge), axis=1)]
        period = self._grain[lg].shape[0]
        src, border = self._grain[lg], cv2.BORDER_WRAP
        if len(edge):
            lo, hi = edge.min(axis=0) * scale + off, edge.max(axis=0) * scale + off
            if np.all(hi - lo < period - 2):  # the band fits the 2x2 mosaic: no wrapping needed (fast path)
                off = off - np.floor(lo / period) * period
                src, border = self._grain_mosaic[lg], cv2.BORDER_REPLICATE
        cg = cv2.transform(cm, np.array([[scale, 0, off[0]], [0, scale, off[1]]], np.float32))
        return cv2.remap(src, cg, None, cv2.INTER_LINEAR, borderMode=border)

    def _sky(self, sin_dep: F32, map_T_cam: NDArray[np.float64], rows: int, st: dict[str, Any]) -> U8:
        """The sky of image rows ``[0, rows)`` (BGR): a gradient in elevation and a cloud layer (a periodic field
        on the plane z = CLOUD_HEIGHT); both are smooth, so they are computed every CLOUD_SUB pixels and
        upsampled. Pixels below the horizon get the horizon colour (they are covered by the ground)."""
        W = self.width
        sub = self._rays_sub[: -(-rows // CLOUD_SUB)]
        sin_el = np.maximum(-np.ascontiguousarray(sin_dep[:rows:CLOUD_SUB, ::CLOUD_SUB]), np.float32(0.0))
        idx8 = np.minimum(sin_el * np.float32(255.0 / SKY_SIN_MAX), np.float32(255.0)).astype(np.uint8)
        sky = cv2.LUT(cv2.merge([idx8, idx8, idx8]), st["sky_lut"])
        cover = float(st["cloud_cover"])
        if cover > 0:
            c = map_T_cam[:3, 3]
            k = CLOUD_HEIGHT / CLOUD_RESOLUTION
            # homogeneous cloud texel (u * dz, v * dz, dz) of each ray direction d = R ray
            M = np.array([[k, 0.0, c[0] / CLOUD_RESOLUTION], [0.0, k, c[1] / CLOUD_RESOLUTION], [0.0, 0.0, 1.0]])
            hom = cv2.transform(sub, (M @ map_T_cam[:3, :3]).astype(np.float32))
            np.maximum(hom[..., 2], np.float32(0.02), out=hom[..., 2])
            uv = cv2.convertPointsFromHomogeneous(hom.reshape(-1, 1, 3)).reshape(sub.shape[0], sub.shape[1], 2)
            uv = np.mod(uv, np.float32(self.world.clouds.shape[0]))
            v = cv2.remap(self.world.clouds, uv, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            alpha = np.clip((v - np.float32(1.0 - cover)) / np.float32(0.25), 0.0, 0.95)
            alpha *= np.clip(sin_el / np.float32(0.12), 0.0, 1.0)  # thin out towards the horizon (into the haze)
            shade = np.clip((v - np.float32(1.0 - cover)) / np.float32(0.35), 0.0, 1.0)[..., None]  # thick: darker
            g = st["gains"].astype(np.float32)
            lit, dark = np.asarray(st["cloud"], np.float32) * g, np.asarray(st["cloud_shadow"], np.float32) * g
            colour = lit + (dark - lit) * shade
            blend = sky.astype(np.float32)
            blend += (colour - blend) * alpha[..., None]
            sky = np.clip(blend, 0, 255).astype(np.uint8)
        return cv2.resize(sky, (W, rows), interpolation=cv2.INTER_LINEAR)

    def _draw_landmarks(self, out: U8, map_T_cam: NDArray[np.float64], st: dict[str, Any]) -> None:
        """Landmarks far to near (painter's order); only those whose bounding sphere meets the view cone."""
        if not self.world.landmarks:
            return
        cam_T_map = invert_se3(map_T_cam)
        c = map_T_cam[:3, 3]
        rel = self._lm_centres - c
        dist = np.linalg.norm(rel, axis=1)
        cos_axis = rel @ map_T_cam[:3, 2] / np.maximum(dist, 1e-9)
        ang = np.arccos(np.clip(cos_axis, -1.0, 1.0))
        visible = (ang < self._view_half_angle + np.arcsin(np.clip(self._lm_radii / np.maximum(dist, 1e-9), 0, 1)))
        visible |= dist < self._lm_radii  # camera inside the bounding sphere: draw (clipping handles it)
        polys: list[NDArray[np.float64]] = []
        colours: list[NDArray[np.float64]] = []
        for i in np.flatnonzero(visible)[np.argsort(-dist[visible])]:
            lm = self.world.landmarks[int(i)]
            haze = 1.0 - np.exp(-float(np.hypot(*rel[i, :2])) / float(st["haze_distance"]))
            for poly_map, colour, steps in self._landmark_faces(lm, c, st):
                pc = _clip_near(poly_map @ cam_T_map[:3, :3].T + cam_T_map[:3, 3], NEAR_Z)
                if len(pc) < 3:
                    continue
                col = np.asarray(colour) * st["gains"]
                polys.append(_densify(pc, steps))
                colours.append(col + (st["haze"] - col) * haze)
        if not polys:
            return
        uv, ok = self.camera.project(np.concatenate(polys))
        splits = np.cumsum([len(p) for p in polys])[:-1]
        for puv, pok, col in zip(np.split(uv, splits), np.split(ok, splits), colours, strict=True):
            if not pok.all():
                continue
            if (puv[:, 0].max() < -1 or puv[:, 0].min() > self.width or puv[:, 1].max() < -1
                    or puv[:, 1].min() > self.height):
                continue
            pts = np.round(np.clip(puv, -1e4, 1e4) * 16).astype(np.int32)
            cv2.fillPoly(out, [pts], tuple(float(v) for v in np.clip(col, 0, 255)), cv2.LINE_AA, 4)

    def _landmark_faces(self, lm: Landmark, cam: NDArray[np.float64], st: dict[str, Any]) -> list[Any]:
        """``(polygon (N, 3) in map, BGR colour before gains, edge subdivisions)`` to draw in this order."""
        sun = st["sun"]
        faces: list[Any] = []
        if lm.kind == "building":
            cy, sy = np.cos(lm.yaw), np.sin(lm.yaw)
            ax, ay = np.array([cy, sy]) * lm.width / 2, np.array([-sy, cy]) * lm.depth / 2
            base = np.array([lm.x, lm.y])
            corners = [base + ax + ay, base - ax + ay, base - ax - ay, base + ax - ay]
            for i in range(4):
                p, q = corners[i], corners[(i + 1) % 4]
                mid = (p + q) / 2
                normal = np.append(mid - base, 0.0)
                normal /= np.linalg.norm(normal)
                if np.dot(normal[:2], cam[:2] - mid) <= 0:  # back face
                    continue
                shade = 0.55 + 0.45 * max(0.0, float(normal @ sun))
                poly = np.array([[*p, 0.0], [*q, 0.0], [*q, lm.height], [*p, lm.height]])
                faces.append((poly, np.asarray(lm.color) * shade, EDGE_STEPS))
                if lm.windows:
                    faces.extend(self._windows(p, q, normal, lm.height, np.asarray(st["window"]) * shade))
            if cam[2] > lm.height:
                roof = np.array([[*p, lm.height] for p in corners])
                faces.append((roof, np.asarray(lm.roof_color) * (0.6 + 0.4 * sun[2]), EDGE_STEPS))
            return faces
        # tree: trunk and crown billboards facing the camera
        view = np.array([lm.x - cam[0], lm.y - cam[1]])
        view /= np.linalg.norm(view) + 1e-12
        side = np.array([-view[1], view[0], 0.0])
        r = lm.width / 2
        tw = max(0.15, 0.06 * lm.width)
        top = lm.height - 1.2 * r
        base = np.array([lm.x, lm.y, 0.0])
        trunk = np.array([base - side * tw, base + side * tw, base + side * tw + [0, 0, top],
                          base - side * tw + [0, 0, top]])
        faces.append((trunk, np.asarray(lm.roof_color) * 0.8, EDGE_STEPS))
        centre = np.array([lm.x, lm.y, lm.height - r])
        ang = np.linspace(0, 2 * np.pi, len(lm.shape), endpoint=False)
        up = np.array([0.0, 0.0, 1.0])
        crown = centre + r * lm.shape[:, None] * (np.cos(ang)[:, None] * side + np.sin(ang)[:, None] * up)
        lit = 0.7 + 0.3 * max(0.0, float(sun[2]))
        faces.append((crown, np.asarray(lm.color) * lit, 2))
        return faces

    @staticmethod
    def _windows(p: NDArray[np.float64], q: NDArray[np.float64], normal: NDArray[np.float64], height: float,
                 colour: NDArray[np.float64]) -> list[Any]:
        """Window quads on the wall from ``p`` to ``q`` (ground corners), 2 cm proud of it."""
        length = float(np.linalg.norm(q - p))
        along = (q - p) / max(length, 1e-9)
        n_cols, n_rows = int(length // 3.0), int((height - 0.8) // 3.2)
        out: list[Any] = []
        if n_cols < 1 or n_rows < 1:
            return out
        margin = (length - (n_cols - 1) * 3.0) / 2
        for i in range(n_cols):
            centre = p + along * (margin + 3.0 * i) + normal[:2] * 0.02
            a, b = centre - along * 0.6, centre + along * 0.6
            for j in range(n_rows):
                z0 = 1.0 + 3.2 * j
                out.append((np.array([[*a, z0], [*b, z0], [*b, z0 + 1.4], [*a, z0 + 1.4]]), colour, 1))
        return out
