"""Varied worlds: cast shadows move with the sun, motion blur grows with yaw rate and speed, boundary kinds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from costmap_data.sim.render import Appearance, Renderer
from costmap_data.sim.render_world import Landmark
from costmap_data.sim.variety import BOUNDARIES, shadow_raster

SIZE = (320, 256)


def _tree(x: float, y: float, crown: float = 4.0) -> Landmark:
    return Landmark("tree", x, y, crown, crown, crown + 3.0, 0.0, (40.0, 90.0, 55.0), (40.0, 55.0, 70.0),
                    trunk_height=2.0)


def _centroid(cover: np.ndarray, x0: float, y0: float, res: float) -> np.ndarray:
    i, j = np.nonzero(cover > 0.5)
    return np.array([x0 + j.mean() * res, y0 + i.mean() * res])


@pytest.mark.parametrize("azimuth", [0.0, np.pi / 2, 2.5, -2.0])
def test_shadow_falls_away_from_the_sun(azimuth: float) -> None:
    res, x0, y0 = 0.05, -20.0, -20.0
    cover = shadow_raster([_tree(0.0, 0.0)], azimuth, np.deg2rad(35.0), x0, y0, res, (800, 800))
    c = _centroid(cover, x0, y0, res)
    away = -np.array([np.cos(azimuth), np.sin(azimuth)])
    assert float(c @ away) > 0.8 * (7.0 - 2.0) / np.tan(np.deg2rad(35.0))  # crown centre 5 m up
    assert abs(float(c @ np.array([-away[1], away[0]]))) < 0.3  # nothing sideways


def test_lower_sun_longer_shadow() -> None:
    res, x0, y0 = 0.05, -30.0, -30.0
    lengths = []
    for el in (60.0, 40.0, 20.0):
        cover = shadow_raster([_tree(0.0, 0.0)], 0.0, np.deg2rad(el), x0, y0, res, (1200, 1200))
        lengths.append(-_centroid(cover, x0, y0, res)[0])
    assert lengths[0] < lengths[1] < lengths[2]


@pytest.fixture(scope="module")
def scene() -> dict:
    from costmap_data.sim.synth import SynthConfig, build_world

    world = build_world(SynthConfig(image_size=SIZE))
    track = world.track
    start = track.point_at(0.0)
    heading = float(track.heading_at(0.0))
    fwd = np.array([np.cos(heading), np.sin(heading)])
    left = np.array([-fwd[1], fwd[0]])
    tree = _tree(*(start + 9.0 * fwd + 2.5 * left))
    scenery = replace(world.scene, landmarks=[tree], tyre_marks=[])
    renderer = Renderer(world.rig, track, world.costmap, scenery)
    from costmap_data.geometry.rotations import pose_matrix

    pose = pose_matrix(np.array([*start, 0.0]), np.array([0.0, 0.0, heading]))
    return {"renderer": renderer, "pose": pose, "heading": heading}


def _frame(scene: dict, app: Appearance, motion: tuple[float, float] | None = None) -> np.ndarray:
    return scene["renderer"].render(scene["pose"], app, np.random.default_rng(0), motion=motion).astype(np.float64)


def test_rendered_shadow_moves_with_the_sun(scene: dict) -> None:
    base = Appearance(noise_sigma=0.0, vignetting=0.0, cloud_cover=0.0, sun_elevation=np.deg2rad(30.0))
    h = scene["heading"]
    centroids = {}
    for name, az in (("from_left", h + np.pi / 2), ("from_right", h - np.pi / 2)):
        lit = _frame(scene, replace(base, sun_azimuth=az))
        shaded = _frame(scene, replace(base, sun_azimuth=az, shadows=0.6))
        dark = (lit - shaded).sum(axis=2) > 15.0
        assert dark.sum() > 50, name
        v, u = np.nonzero(dark)
        centroids[name] = u.mean()
    # sun from the car's left throws the tree's shadow to the right of it in the image, and vice versa
    assert centroids["from_left"] > centroids["from_right"] + 10


def _sharpness(img: np.ndarray, axis: int) -> float:
    return float(np.mean(np.abs(np.diff(img.mean(axis=2), axis=axis))))


def test_blur_grows_with_yaw_rate_and_speed(scene: dict) -> None:
    app = Appearance(noise_sigma=0.0, exposure_s=0.008)
    sharp_u = [_sharpness(_frame(scene, app, (0.0, w)), axis=1) for w in (0.0, 1.5, 3.0, 6.0)]
    assert all(a > b for a, b in zip(sharp_u, sharp_u[1:], strict=False)), sharp_u
    low = slice(SIZE[1] * 3 // 4, None)  # the near ground smears most with forward speed
    sharp_v = [_sharpness(_frame(scene, app, (v, 0.0))[low], axis=0) for v in (0.0, 4.0, 10.0)]
    assert sharp_v[0] > sharp_v[1] > sharp_v[2], sharp_v
    no_exposure = Appearance(noise_sigma=0.0)
    np.testing.assert_array_equal(_frame(scene, no_exposure, (8.0, 2.0)), _frame(scene, no_exposure))


def test_every_boundary_kind_renders(scene: dict) -> None:
    from costmap_data.sim.synth import SynthConfig, build_world

    world = build_world(SynthConfig(image_size=SIZE))
    frames = {}
    for kind in BOUNDARIES:
        scenery = replace(world.scene, boundary=kind, palette={**world.scene.palette, "cone": (30.0, 110.0, 235.0),
                                                                "tyre": (28.0, 28.0, 30.0),
                                                                "berm": (90.0, 120.0, 150.0)})
        r = Renderer(world.rig, world.track, world.costmap, scenery, ground_resolution=0.04)
        frames[kind] = r.render(scene["pose"], Appearance(noise_sigma=0.0), np.random.default_rng(0))
    for kind in BOUNDARIES[:-1]:
        changed = np.abs(frames[kind].astype(int) - frames["none"]).sum(axis=2) > 30
        assert changed.sum() > 20, kind  # the markers show (cones: a few discs)
