"""Varied worlds for ``synth --tracks random``: surfaces, boundaries, off-track ground and scenery drawn per world,
cast shadows of the scenery for a run's sun, lens dirt, and motion blur from the car's motion during the exposure.

Nothing here is used by the built-in world unless asked for (``World.generate(..., varied=True)``, an
:class:`~costmap_data.sim.render_world.Appearance` with ``shadows`` / ``exposure_s`` / ``lens_dirt`` > 0), so the
default synthetic data sets keep their bytes.

Shadows (:func:`shadow_raster`): a landmark's shadow on the flat ground is its outline moved away from the sun by
``height / tan(elevation)`` per metre of height: a tree's crown (a sphere of radius ``r`` centred ``hc`` above the
ground) casts an ellipse with semi-axes ``r / sin(elevation)`` along the sun's azimuth and ``r`` across it, centred
``hc / tan(elevation)`` from the trunk on the side away from the sun; the trunk casts a band; a building the convex
hull of its footprint and the footprint moved by ``height / tan(elevation)``. The raster is softened by a penumbra
blur and darkens the ground albedo by ``Appearance.shadows`` (0 = overcast, no visible shadow).

Motion blur (:func:`motion_blur`): during the exposure ``t`` the camera yaws by ``yaw_rate * t`` (every pixel moves
sideways by about ``fx * yaw_rate * t``) and moves forward by ``speed * t``; a ground point seen at depression
``alpha`` then moves down the image by ``fy * speed * t * sin(alpha)^2 / h`` pixels (``h`` the camera height). The
frame is box-filtered along those directions, the vertical blur per band of rows.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from costmap_data.types import F64

SURFACES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    # kind: (track colour, loose edge colour), BGR
    "dirt": ((72.0, 108.0, 152.0), (70.0, 98.0, 130.0)),
    "dark-dirt": ((55.0, 72.0, 92.0), (60.0, 78.0, 96.0)),
    "sand": ((120.0, 160.0, 185.0), (110.0, 150.0, 172.0)),
    "gravel": ((112.0, 118.0, 124.0), (98.0, 104.0, 110.0)),
    "grass": ((60.0, 120.0, 95.0), (55.0, 100.0, 110.0)),
    "asphalt": ((62.0, 62.0, 64.0), (80.0, 84.0, 88.0)),
}
OFFTRACK: dict[str, tuple[float, float, float]] = {
    "grass": (52.0, 112.0, 78.0),
    "dry-grass": (70.0, 130.0, 140.0),
    "dirt": (65.0, 95.0, 125.0),
    "gravel": (118.0, 122.0, 128.0),
    "mulch": (40.0, 55.0, 75.0),
}
BOUNDARIES = ("pipes", "tyres", "cones", "berms", "none")


def vary_world(world: Any, track: Any, rng: np.random.Generator) -> Any:
    """``world`` with a drawn surface, off-track ground, boundary kind, grain strength and scenery density, plus
    trees close to the track (whose shadows fall on it). ``rng`` is the world's own stream."""
    from costmap_data.sim.scenery import periodic_noise

    surface = str(rng.choice(list(SURFACES)))
    offtrack = str(rng.choice([k for k in OFFTRACK if k != surface] or list(OFFTRACK)))
    if surface == "grass" and offtrack == "grass":
        offtrack = "dirt"
    boundary = str(rng.choice(BOUNDARIES, p=[0.3, 0.15, 0.15, 0.2, 0.2]))
    tone = rng.uniform(0.8, 1.2) * (1.0 + rng.uniform(-0.05, 0.05, 3))
    track_c, loose_c = (np.asarray(c) * tone for c in SURFACES[surface])
    pal = dict(world.palette)
    pal["dirt"] = tuple(float(v) for v in np.clip(track_c, 5, 250))
    pal["loose_dirt"] = tuple(float(v) for v in np.clip(loose_c, 5, 250))
    pal["grass"] = tuple(float(v) for v in np.clip(np.asarray(OFFTRACK[offtrack]) * rng.uniform(0.8, 1.2, 3), 5, 250))
    pal["cone"] = (30.0, 110.0, 235.0) if rng.random() < 0.7 else (230.0, 230.0, 230.0)
    pal["tyre"] = (28.0, 28.0, 30.0)
    pal["berm"] = tuple(float(v) for v in np.clip(loose_c * 1.15, 5, 250))
    amp = float(rng.uniform(10.0, 34.0))
    g = 0.7 * periodic_noise(rng, world.grain.shape[0], 0.3)[..., 0] + 0.5 * periodic_noise(
        rng, world.grain.shape[0], 1.6)[..., 0]
    grain = np.clip(128.0 + amp * g, 0, 255).astype(np.uint8)
    density = float(rng.uniform(0.3, 1.8))
    far = [lm for lm in world.landmarks if rng.random() < min(1.0, density)]
    near = near_trees(track, rng, int(rng.integers(0, 4) * 4 * density) + int(rng.integers(0, 6)))
    marks = world.tyre_marks if surface != "asphalt" or rng.random() < 0.3 else []
    return replace(world, palette=pal, grain=grain, landmarks=far + near, tyre_marks=marks,
                   surface=surface, offtrack=offtrack, boundary=boundary)


def near_trees(track: Any, rng: np.random.Generator, count: int) -> list[Any]:
    """``count`` trees 2-14 m off the track (outside it or in the infield), none over the track."""
    from scipy.spatial import cKDTree

    from costmap_data.sim.scenery import Landmark, periodic_noise

    if count <= 0:
        return []
    rings = [np.asarray(track.inner, np.float64), np.asarray(track.outer, np.float64)]
    pts = np.concatenate(rings)
    tree = cKDTree(pts[:: max(1, len(pts) // 4000)])
    out: list[Any] = []
    for _ in range(count * 8):
        if len(out) >= count:
            break
        ring = rings[int(rng.integers(2))]
        i = int(rng.integers(len(ring)))
        d = ring[(i + 1) % len(ring)] - ring[i - 1]
        normal = np.array([d[1], -d[0]]) / (np.hypot(*d) + 1e-12)
        crown = float(rng.uniform(2.5, 7.0))
        p = ring[i] + normal * rng.choice([-1.0, 1.0]) * rng.uniform(crown / 2 + 2.0, crown / 2 + 14.0)
        if tree.query(p)[0] < crown / 2 + 1.5 or bool(track.contains(p[None])[0]):
            continue
        leaf = np.array([40.0, 90.0, 55.0]) * rng.uniform(0.6, 1.3, 3)
        shape = 1.0 + 0.15 * periodic_noise(rng, 16, 1.0)[:, 0, 0]
        out.append(Landmark("tree", float(p[0]), float(p[1]), crown, crown, float(crown + rng.uniform(1.5, 5.0)),
                            0.0, tuple(float(v) for v in leaf), (40.0, 55.0, 70.0),  # type: ignore[arg-type]
                            trunk_height=float(rng.uniform(1.5, 3.0)), shape=shape.astype(np.float64)))
    return out


def draw_boundary(kind: str, rings: list[F64], x0: float, y0: float, res: float, shape: tuple[int, int],
                  pal: dict[str, NDArray[np.float32]]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """``(weight (H, W, 1), colour (H, W, 3))`` of the boundary markers of ``kind`` on the albedo raster."""
    import cv2

    ny, nx = shape
    shift = 4
    mask = np.zeros((ny, nx), np.uint8)
    colour = np.zeros((ny, nx, 3), np.float32)
    if kind == "none":
        return np.zeros((ny, nx, 1), np.float32), colour

    def px(p: F64) -> NDArray[np.int32]:
        return np.round(((p - [x0, y0]) / res) * (1 << shift)).astype(np.int32)

    from costmap_data.track import polyline

    if kind == "berms":
        for ring in rings:
            cv2.polylines(mask, [px(ring)], True, 200, max(1, round(0.45 / res)), cv2.LINE_AA, shift)
        colour[:] = pal["berm"]
        return cv2.GaussianBlur(mask, (0, 0), max(1.0, 0.08 / res)).astype(np.float32)[..., None] / 255.0, colour
    spacing, radius, key = (0.42, 0.2, "tyre") if kind == "tyres" else (3.0, 0.13, "cone")
    for ring in rings:
        per = polyline.perimeter(ring)
        pts = polyline.resample(ring, count=max(3, int(per / spacing)))
        for p in px(pts):
            cv2.circle(mask, (int(p[0]), int(p[1])), max(1, round(radius / res)) << shift, 255, -1, cv2.LINE_AA,
                       shift)
    colour[:] = pal[key]
    if kind == "tyres":  # the tyres' open centres show the ground: lighter dots in the dark ring
        hole = np.zeros((ny, nx), np.uint8)
        for ring in rings:
            pts = polyline.resample(ring, count=max(3, int(polyline.perimeter(ring) / spacing)))
            for p in px(pts):
                cv2.circle(hole, (int(p[0]), int(p[1])), max(1, round(0.08 / res)) << shift, 255, -1,
                           cv2.LINE_AA, shift)
        mask = np.asarray(cv2.subtract(mask, (hole.astype(np.float32) * 0.6).astype(np.uint8)), np.uint8)
    return mask.astype(np.float32)[..., None] / 255.0, colour


def shadow_raster(landmarks: list[Any], sun_azimuth: float, sun_elevation: float, x0: float, y0: float,
                  res: float, shape: tuple[int, int]) -> NDArray[np.float32]:
    """``(H, W)`` float32 shadow cover 0..1 of the landmarks on the ground raster (texel (i, j) centre at
    ``(x0 + j res, y0 + i res)``); see the module docstring for the geometry."""
    import cv2

    ny, nx = shape
    mask = np.zeros((ny, nx), np.uint8)
    el = float(np.clip(sun_elevation, np.deg2rad(5.0), np.deg2rad(89.0)))
    away = -np.array([np.cos(sun_azimuth), np.sin(sun_azimuth)])  # direction shadows fall
    cot = 1.0 / np.tan(el)
    shift = 3
    lo = np.array([x0, y0]) - 0.5 * res
    hi = lo + np.array([nx, ny]) * res

    def px(p: F64) -> NDArray[np.int32]:
        return np.round(((np.asarray(p) - [x0, y0]) / res) * (1 << shift)).astype(np.int32)

    for lm in landmarks:
        base = np.array([lm.x, lm.y])
        reach = lm.height * cot + max(lm.width, lm.depth)
        if np.any(base + reach < lo) or np.any(base - reach > hi):
            continue
        if lm.kind == "building":
            cy, sy = np.cos(lm.yaw), np.sin(lm.yaw)
            ax, ay = np.array([cy, sy]) * lm.width / 2, np.array([-sy, cy]) * lm.depth / 2
            foot = np.array([base + ax + ay, base - ax + ay, base - ax - ay, base + ax - ay])
            hull = cv2.convexHull(px(np.vstack([foot, foot + away * lm.height * cot])).reshape(-1, 1, 2))
            cv2.fillPoly(mask, [hull], 255, cv2.LINE_AA, shift)
            continue
        r = lm.width / 2
        hc = lm.height - r
        centre = base + away * hc * cot
        c = px(centre)
        axes = (max(1, int(round(r / np.sin(el) / res * (1 << shift)))), max(1, int(round(r / res * (1 << shift)))))
        angle = float(np.degrees(np.arctan2(away[1], away[0])))
        cv2.ellipse(mask, (int(c[0]), int(c[1])), axes, angle, 0, 360, 255, -1, cv2.LINE_AA, shift)
        top = base + away * (lm.height - 1.2 * r) * cot
        cv2.line(mask, tuple(int(v) for v in px(base)), tuple(int(v) for v in px(top)), 255,
                 max(1, round(max(0.3, 0.12 * lm.width) / res)), cv2.LINE_AA, shift)
    if not mask.any():
        return np.zeros((ny, nx), np.float32)
    blurred = cv2.GaussianBlur(mask, (0, 0), max(1.0, 0.12 / res))  # penumbra and leaf gaps
    return blurred.astype(np.float32) / 255.0


def lens_dirt(seed: int, strength: float, width: int, height: int) -> NDArray[np.float32]:
    """``(H, W)`` float32 transmission 1 - a few soft smudges (dirt and drops on the lens), min ``1 - strength``."""
    import cv2

    rng = np.random.default_rng([int(seed), 0x1E45])
    sw, sh = max(8, width // 8), max(8, height // 8)
    spots = np.zeros((sh, sw), np.float32)
    for _ in range(int(rng.integers(3, 12))):
        cx, cy = rng.uniform(0, sw), rng.uniform(0, sh)
        r = rng.uniform(0.03, 0.12) * sw
        yy, xx = np.mgrid[0:sh, 0:sw]
        spots += rng.uniform(0.3, 1.0) * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * r * r)).astype(np.float32)
    spots = np.clip(spots, 0.0, 1.0)
    up = cv2.resize(spots, (width, height), interpolation=cv2.INTER_CUBIC).clip(0.0, 1.0)
    return np.asarray(1.0 - strength * up, np.float32)


def motion_blur(image: NDArray[np.uint8], sin_dep_rows: NDArray[Any], fx: float, fy: float, cam_height: float,
                speed: float, yaw_rate: float, exposure_s: float) -> NDArray[np.uint8]:
    """``image`` blurred by the camera's motion during ``exposure_s`` (module docstring); in place where possible.

    ``sin_dep_rows`` (H,): the sine of the depression of each row's rays (the largest over the row).
    """
    import cv2

    out: NDArray[Any] = image
    lh = abs(fx * yaw_rate * exposure_s)
    if lh >= 1.5:
        out = cv2.blur(out, (int(round(lh)), 1))
    if cam_height > 1e-3 and abs(speed) * exposure_s > 1e-4:
        lv = np.floor(fy * abs(speed) * exposure_s * np.maximum(sin_dep_rows, 0.0) ** 2 / cam_height).astype(int)
        lv = np.minimum(lv, 31)
        if lv.max() >= 2:
            src = out
            out = src.copy()
            change = np.flatnonzero(np.diff(lv)) + 1
            starts, ends = np.r_[0, change], np.r_[change, len(lv)]
            for a, b in zip(starts, ends, strict=True):
                k = int(lv[a])
                if k >= 2:
                    lo, hi = max(0, a - k), min(len(lv), b + k)  # context rows so band edges do not show
                    blurred = cv2.blur(src[lo:hi], (1, k))
                    out[a:b] = blurred[a - lo:a - lo + (b - a)]
    return out
