"""Renderer: the image agrees with the geometry (camera model + pose), sky above the horizon, determinism."""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
import pytest

from costmap_data.geometry.homography import camera_T_map_of, pixel_ground_points, project_ground
from costmap_data.geometry.rig import default_rig
from costmap_data.geometry.rotations import pose_matrix
from costmap_data.sim.render import Appearance, Renderer, World
from costmap_data.sim.render_world import Landmark

A, B = 11.0, 7.0  # semi-axes of the centreline ellipse (m)
HALF = 0.12  # boundaries at rho = 1 -+ HALF: track 1.7-2.6 m wide


@dataclass
class EllipseTrack:
    """Analytic test track: boundaries are the ellipses rho = 1 -+ HALF, rho = |(x / A, y / B)|."""

    inner: np.ndarray
    outer: np.ndarray


@dataclass
class EllipseCost:
    """channel0 of the ellipse track: |rho - 1| / HALF (0 on the centreline, 1 on the boundaries)."""

    x_bounds: tuple[float, float] = (-A * 1.3, A * 1.3)
    y_bounds: tuple[float, float] = (-B * 1.4, B * 1.4)
    resolution: float = 0.05

    def sample(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        rho = np.sqrt((np.asarray(x) / A) ** 2 + (np.asarray(y) / B) ** 2)
        return np.minimum(np.abs(rho - 1.0) / HALF, 2.5).astype(np.float32)


def ellipse(rho: float, n: int) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([rho * A * np.cos(t), rho * B * np.sin(t)])


TRACK = EllipseTrack(ellipse(1 - HALF, 720), ellipse(1 + HALF, 720))
COST = EllipseCost()
APPEARANCE = Appearance(light=0.95, exposure=1.05, white_balance=(1.06, 0.96, 0.94), vignetting=0.2,
                        noise_sigma=3.0, haze_distance=500.0)


@pytest.fixture(scope="module")
def world() -> World:
    return World.generate(TRACK, seed=4)


@pytest.fixture(scope="module")
def renderer(world: World) -> Renderer:
    return Renderer(default_rig(), TRACK, COST, world, image_size=(640, 512))


def pose_on_track(th: float, lateral: float = 0.0, roll: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """Pose on the centreline at parameter ``th``, heading along it (counter-clockwise), shifted ``lateral`` m."""
    p = np.array([A * np.cos(th), B * np.sin(th)])
    tangent = np.array([-A * np.sin(th), B * np.cos(th)])
    tangent /= np.linalg.norm(tangent)
    p = p + lateral * np.array([-tangent[1], tangent[0]])
    return pose_matrix([p[0], p[1], 0.0], [roll, pitch, np.arctan2(tangent[1], tangent[0])])


def _vignette(r: Renderer, uv: np.ndarray, strength: float) -> np.ndarray:
    x = 2 * uv[:, 0] / (r.width - 1) - 1
    y = 2 * uv[:, 1] / (r.height - 1) - 1
    return 1 - strength * (x * x + y * y) / 2


def _pixels(r: Renderer, img: np.ndarray, camera_T_map: np.ndarray, pts: np.ndarray, rng_m: tuple[float, float],
            map_T_base: np.ndarray, min_width_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """BGR values (float) and pixels of map ground points seen at ranges within ``rng_m``.

    With ``min_width_px``, only points where a 0.12 m band across the curve through ``pts`` (the pipe) projects to
    at least that many pixels are kept: a thinner band is not resolved by any camera (it averages into its
    neighbours), so it cannot be checked pixel by pixel.
    """
    tangent = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    d = np.linalg.norm(pts - map_T_base[:2, 3], axis=1)
    keep = (d > rng_m[0]) & (d < rng_m[1])
    pts, normal = pts[keep], normal[keep]
    uv, ok = project_ground(r.camera, camera_T_map, pts)
    ok &= r.camera.in_image(uv, margin=-3.0)
    if min_width_px > 0:
        # the band's thickness in the image: across the curve's image direction, not along it
        a, ok_a = project_ground(r.camera, camera_T_map, pts + 0.06 * normal)
        b, ok_b = project_ground(r.camera, camera_T_map, pts - 0.06 * normal)
        t, ok_t = project_ground(r.camera, camera_T_map, pts + 0.02 * tangent[keep] / np.linalg.norm(
            tangent[keep], axis=1, keepdims=True))
        along = np.nan_to_num(t - uv)
        along /= np.maximum(np.linalg.norm(along, axis=1, keepdims=True), 1e-9)
        across = np.nan_to_num(a - b)
        thick = np.abs(along[:, 0] * across[:, 1] - along[:, 1] * across[:, 0])
        ok &= ok_a & ok_b & ok_t & (thick >= min_width_px)
    uv = uv[ok]
    ij = np.rint(uv).astype(int)
    return img[ij[:, 1], ij[:, 0]].astype(float), uv


def _brown(bgr: np.ndarray) -> np.ndarray:
    return (bgr[:, 2] > 1.08 * bgr[:, 1]) & (bgr[:, 2] > 1.08 * bgr[:, 0])


def _dense(ring: np.ndarray, step: float = 0.02) -> np.ndarray:
    closed = np.vstack([ring, ring[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    t = np.arange(0, s[-1], step)
    return np.column_stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])])


POSES = [(-0.3, 0.0, 0.0, 0.0), (1.2, 0.35, 0.02, -0.015), (2.9, -0.3, -0.03, 0.02), (4.4, 0.1, 0.01, 0.03)]


@pytest.mark.parametrize("pose", POSES)
def test_centreline_on_dirt_and_boundary_on_pipe(renderer: Renderer, pose: tuple[float, ...]) -> None:
    rig = default_rig()
    map_T_base = pose_on_track(*pose)
    img = renderer.render(map_T_base, APPEARANCE, np.random.default_rng(0))
    assert img.shape == (512, 640, 3) and img.dtype == np.uint8
    camera_T_map = camera_T_map_of(map_T_base, rig.base_T_camera)
    colors = renderer.material_colors(APPEARANCE)
    dirt_lum = colors["dirt"].mean()
    # centreline: dirt-coloured (brown: red clearly above green and blue, and far brighter than the pipe)
    # (colour judged on the 3x3 mean around each pixel: the sensor noise alone would flip a few dark ones)
    bgr, uv = _pixels(renderer, cv2.blur(img, (3, 3)), camera_T_map, _dense(ellipse(1.0, 2000)), (1.0, 12.0),
                      map_T_base)
    assert len(bgr) > 200
    lum = bgr.mean(axis=1)
    dirt = _brown(bgr) & (lum > 0.45 * dirt_lum)
    assert dirt.mean() >= 0.95, f"only {dirt.mean():.1%} of centreline pixels are dirt"
    # boundaries: dark pipe pixels
    for ring in (TRACK.inner, TRACK.outer):
        bgr, uv = _pixels(renderer, img, camera_T_map, _dense(ring), (1.0, 12.0), map_T_base, 2.5)
        if len(bgr) < 30:
            continue
        dark = bgr.mean(axis=1) < 0.6 * dirt_lum * _vignette(renderer, uv, APPEARANCE.vignetting)
        assert dark.mean() >= 0.95, f"only {dark.mean():.1%} of boundary pixels are pipe-dark"
    # just outside the outer boundary (0.5-1.5 m): not dirt-bright-brown-and-unlit-by-pipe, i.e. off-track colours
    outside = _dense(ellipse(1 + HALF + 0.1, 1500))
    bgr, _ = _pixels(renderer, img, camera_T_map, outside, (1.0, 8.0), map_T_base)
    if len(bgr) > 30:
        dirt_out = (bgr[:, 2] > bgr[:, 1] * 1.12) & (bgr.mean(axis=1) > 0.8 * dirt_lum)
        assert dirt_out.mean() < 0.5


def test_the_boundary_check_sees_a_25_cm_pose_error(renderer: Renderer) -> None:
    """The pipe check above is sharp: projecting with a pose 0.25 m off sideways misses the pipe."""
    map_T_base = pose_on_track(*POSES[0])
    img = renderer.render(map_T_base, APPEARANCE, np.random.default_rng(0))
    wrong = map_T_base.copy()
    wrong[:2, 3] += 0.25 * wrong[:2, 1]  # 25 cm to the left
    dirt_lum = renderer.material_colors(APPEARANCE)["dirt"].mean()
    fractions = []
    for pose in (map_T_base, wrong):
        camera_T_map = camera_T_map_of(pose, default_rig().base_T_camera)
        bgr, uv = _pixels(renderer, img, camera_T_map, _dense(TRACK.outer), (1.0, 12.0), pose, 2.5)
        fractions.append(np.mean(bgr.mean(axis=1) < 0.6 * dirt_lum * _vignette(renderer, uv, 0.2)))
    assert fractions[0] >= 0.95 and fractions[1] < 0.3, fractions


def test_full_resolution_frame_agrees_too(world: World) -> None:
    r = Renderer(default_rig(), TRACK, COST, world)
    assert (r.width, r.height) == (1280, 1024)
    map_T_base = pose_on_track(0.7, 0.2)
    img = r.render(map_T_base, APPEARANCE, np.random.default_rng(1))
    camera_T_map = camera_T_map_of(map_T_base, default_rig().base_T_camera)
    dirt_lum = r.material_colors(APPEARANCE)["dirt"].mean()
    bgr, _ = _pixels(r, cv2.blur(img, (3, 3)), camera_T_map, _dense(ellipse(1.0, 2000)), (1.0, 12.0), map_T_base)
    dirt = _brown(bgr) & (bgr.mean(axis=1) > 0.45 * dirt_lum)
    assert len(bgr) > 300 and dirt.mean() >= 0.95
    for ring in (TRACK.inner, TRACK.outer):
        bgr, uv = _pixels(r, img, camera_T_map, _dense(ring), (1.0, 12.0), map_T_base, 2.5)
        if len(bgr) >= 30:
            dark = bgr.mean(axis=1) < 0.6 * dirt_lum * _vignette(r, uv, APPEARANCE.vignetting)
            assert dark.mean() >= 0.95


def test_sky_above_horizon_ground_below(world: World) -> None:
    bare = replace(world, landmarks=[])
    r = Renderer(default_rig(), TRACK, COST, bare, image_size=(320, 256))
    map_T_base = pose_on_track(2.0, 0.0, roll=0.04, pitch=-0.02)
    img = r.render(map_T_base, APPEARANCE, np.random.default_rng(2)).astype(float)
    camera_T_map = camera_T_map_of(map_T_base, default_rig().base_T_camera)
    g = pixel_ground_points(default_rig().camera, camera_T_map, 320, 256)
    above = np.isnan(g[..., 0])
    assert 0.1 < above.mean() < 0.5  # horizon in the upper part of the image
    # sky: blue-ish (B > R) and bright, a few pixels away from the horizon
    rays = r.camera.pixel_rays()
    elev = (rays @ camera_T_map[:3, :3])[..., 2]  # map z of the ray = sin(elevation)
    sky = img[elev > np.sin(np.deg2rad(3))]
    assert len(sky) > 1000
    assert np.mean((sky[:, 0] > sky[:, 2]) & (sky.mean(axis=1) > 120)) > 0.99
    near = img[~above & (np.nan_to_num(np.linalg.norm(g - map_T_base[:2, 3], axis=-1), nan=1e9) < 15)]
    assert np.mean(near[:, 0] > near[:, 2] + 20) < 0.01  # no sky colour on the near ground
    # the sky brightens towards the horizon-haze and turns bluer towards the zenith
    lo = img[(elev > np.sin(np.deg2rad(1))) & (elev < np.sin(np.deg2rad(3)))]
    hi = img[elev > np.sin(np.deg2rad(10))]
    assert len(lo) > 100 and len(hi) > 100
    assert (hi[:, 0] - hi[:, 2]).mean() > (lo[:, 0] - lo[:, 2]).mean()


def test_landmark_is_drawn_where_the_camera_projects_it_and_parallaxes(world: World) -> None:
    tower = Landmark("building", x=40.0, y=0.0, width=4.0, depth=4.0, height=12.0, yaw=0.0,
                     color=(40.0, 40.0, 220.0), roof_color=(40.0, 40.0, 220.0))
    w1 = replace(world, landmarks=[tower])
    r = Renderer(default_rig(), TRACK, COST, w1, image_size=(640, 512))
    app = replace(APPEARANCE, noise_sigma=0.0, haze_distance=1e6, vignetting=0.0)
    rig = default_rig()
    seen = []
    for x in (0.0, 6.0):
        map_T_base = pose_matrix([x, 3.0, 0.0], [0.0, 0.0, 0.0])  # looking along +x at the red tower
        img = r.render(map_T_base, app, np.random.default_rng(0))
        camera_T_map = camera_T_map_of(map_T_base, rig.base_T_camera)
        # the centre of the tower's near face, 5 m up
        uv, ok = project_ground(r.camera, camera_T_map, np.array([[38.0, 0.0, 5.0]]))
        assert ok[0] and r.camera.in_image(uv)[0]
        u, v = np.rint(uv[0]).astype(int)
        px = img[v, u].astype(float)
        assert px[2] > 90 and px[2] > 3 * px[0], f"pixel {(u, v)} is {px}, not the red tower"
        # a point 3 m beside the tower is not red
        uv2, _ = project_ground(r.camera, camera_T_map, np.array([[38.0, 5.0, 5.0]]))
        u2, v2 = np.rint(uv2[0]).astype(int)
        assert not int(img[v2, u2, 2]) > 2 * int(img[v2, u2, 0])
        seen.append(uv[0])
    # moving 6 m closer makes the tower grow and move away from the image centre line (parallax)
    assert abs(seen[1][0] - seen[0][0]) > 2.0


def test_deterministic_and_noise_from_rng(renderer: Renderer, world: World) -> None:
    pose = pose_on_track(0.4)
    a = renderer.render(pose, APPEARANCE, np.random.default_rng(7))
    b = renderer.render(pose, APPEARANCE, np.random.default_rng(7))
    c = renderer.render(pose, APPEARANCE, np.random.default_rng(8))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.abs(a.astype(int) - c.astype(int)).mean() < 6  # only the noise differs
    # the world and the appearance are reproducible from their seeds
    again = World.generate(TRACK, seed=4)
    assert np.array_equal(again.grain, world.grain)
    assert [lm.x for lm in again.landmarks] == [lm.x for lm in world.landmarks]
    assert World.generate(TRACK, seed=5).landmarks[0].x != world.landmarks[0].x
    assert Appearance.sample(np.random.default_rng(3)) == Appearance.sample(np.random.default_rng(3))
    r2 = Renderer(default_rig(), TRACK, COST, again, image_size=(640, 512))
    assert np.array_equal(r2.render(pose, APPEARANCE, np.random.default_rng(7)), a)


def test_appearance_changes_brightness_and_white_balance(renderer: Renderer) -> None:
    pose = pose_on_track(1.0)
    base = Appearance(noise_sigma=0.0)
    bright = replace(base, light=1.2)
    warm = replace(base, white_balance=(0.9, 1.0, 1.1))
    m0 = renderer.render(pose, base, np.random.default_rng(0)).reshape(-1, 3).mean(axis=0)
    m1 = renderer.render(pose, bright, np.random.default_rng(0)).reshape(-1, 3).mean(axis=0)
    m2 = renderer.render(pose, warm, np.random.default_rng(0)).reshape(-1, 3).mean(axis=0)
    assert np.all(m1 > m0 * 1.12)
    assert m2[2] / m2[0] > 1.15 * m0[2] / m0[0]
    for _ in range(5):
        app = Appearance.sample(np.random.default_rng(_))
        assert 0.9 <= min(app.white_balance) and max(app.white_balance) <= 1.1
        assert 80 <= app.jpeg_quality <= 95


def test_off_the_survey_is_grass_and_bad_pose_is_refused(renderer: Renderer) -> None:
    from costmap_data.geometry.errors import GeometryError

    far = pose_matrix([300.0, -250.0, 0.0], [0.0, 0.0, 1.0])  # far outside the cost map's raster
    img = renderer.render(far, APPEARANCE, np.random.default_rng(0)).astype(float)
    bottom = img[-100:].reshape(-1, 3)
    assert np.mean(bottom[:, 1] > bottom[:, 2]) > 0.95  # green dominates: grass
    with pytest.raises(GeometryError, match="4x4"):
        renderer.render(np.eye(3), APPEARANCE, np.random.default_rng(0))


def test_world_layout(world: World) -> None:
    centre = 0.5 * (TRACK.outer.min(axis=0) + TRACK.outer.max(axis=0))
    r = np.array([np.hypot(lm.x - centre[0], lm.y - centre[1]) for lm in world.landmarks])
    track_r = np.max(np.linalg.norm(TRACK.outer - centre, axis=1))
    assert len(world.landmarks) >= 30
    assert r.min() >= max(40.0, track_r + 20.0) - 1e-9 and r.max() <= max(40.0, track_r + 20.0) + 40.0 + 1e-9
    assert {lm.kind for lm in world.landmarks} == {"building", "tree"}
    # tyre marks lie on the track surface (cost < 1 at their points)
    pts = np.concatenate([m.points for m in world.tyre_marks])
    assert np.mean(COST.sample(pts[:, 0], pts[:, 1]) < 1.0) > 0.98
    assert world.grain.dtype == np.uint8 and abs(float(world.grain.mean()) - 128) < 3


def test_half_size_render_is_the_full_frame_downsampled(world: World, renderer: Renderer) -> None:
    """The 640x512 camera (CameraModel.scaled convention) sees what the 1280x1024 one sees, pixel for pixel."""
    full = Renderer(default_rig(), TRACK, COST, world)
    app = replace(APPEARANCE, noise_sigma=0.0)
    pose = pose_on_track(5.5, 0.2)
    big = full.render(pose, app, np.random.default_rng(0))
    small = renderer.render(pose, app, np.random.default_rng(0)).astype(float)
    down = cv2.resize(big, (640, 512), interpolation=cv2.INTER_AREA).astype(float)
    core = (slice(40, -40), slice(40, -40))

    def err(du: int, dv: int) -> float:
        shifted = np.roll(np.roll(down, dv, axis=0), du, axis=1)
        return float(np.abs(shifted[core] - small[core]).mean())

    e0 = err(0, 0)
    assert e0 < 4.0  # same scene (measured 1.4); differences are texture filtering only
    assert all(e0 < err(du, dv) for du, dv in [(1, 0), (-1, 0), (0, 1), (0, -1)])  # and no shift between them


def test_camera_whose_distortion_cannot_be_inverted_is_refused(world: World) -> None:
    from costmap_data.geometry.camera import CameraModel
    from costmap_data.geometry.errors import GeometryError
    from costmap_data.geometry.rig import Rig

    cam = CameraModel(64, 48, np.array([[30.0, 0, 31.5], [0, 30.0, 23.5], [0, 0, 1]]), np.array([-0.4, 0, 0, 0, 0]))
    rig = Rig(cam, default_rig().base_T_camera)
    with pytest.raises(GeometryError, match="ray cannot be computed"):
        Renderer(rig, TRACK, COST, world)


def test_large_survey_gets_a_coarser_bounded_ground_raster(world: World) -> None:
    from costmap_data.sim.render_world import MAX_ALBEDO_TEXELS, ground_albedo

    assert MAX_ALBEDO_TEXELS <= 5e6  # ~300 MB of float intermediates at most
    big = EllipseCost(x_bounds=(-100.0, 100.0), y_bounds=(-100.0, 100.0), resolution=0.1)
    g = ground_albedo(world, TRACK, big, resolution=0.02, max_texels=1e5)  # a small cap keeps the test fast
    h, w = g.levels[0].shape[:2]
    assert h * w <= 1e5 * 1.02
    assert g.resolution == pytest.approx(200.0 / np.sqrt(1e5))
