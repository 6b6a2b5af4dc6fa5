"""Labels of synthetic frames against the rendered images (issue 6, "Show"), and what a 20 ms pose-time error does.

The renderer draws the synthetic world from a pose; the label stage's :class:`TargetBuilder` projects the survey's
cost map through the same rig at the same pose. The image is classified by colour, calibrated on the renderer's
own material colours under the run's appearance (:meth:`Renderer.material_colors`):

- *track-coloured*: chromaticity (B/R, G/R) nearest to dirt or loose dirt (of grass, boundary pipe, haze, sky) and
  not dark. Chromaticity is unchanged by the renderer's multiplicative grain, patches, tyre marks and vignetting,
  so only noise and haze move it. Loose dirt (just outside the boundary pipe) cannot be told from dirt by colour,
  which is why the agreement is measured one way: target track pixels that are track-coloured.
- *pipe*: darker than the geometric mean of the dirt and pipe brightness (vignetting applied): the dark boundary
  pipe that the renderer centres on the surveyed boundaries. The target's track edge must lie on it.

Figures are printed (``pytest -s``) and asserted against the issue's thresholds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import pytest

from costmap_data.geometry.rotations import pose_matrix
from costmap_data.label.config import LabelConfig
from costmap_data.label.masks import score_mask
from costmap_data.label.targets import TargetBuilder
from costmap_data.sim.render import Appearance, Renderer
from costmap_data.sim.synth import SynthConfig, build_world, drive

SIZE = (320, 256)
"""Rendered image = image-plane target size (width, height): a quarter of the camera, kept small for speed."""
PIPE_M = 0.12
"""Width of the renderer's boundary pipe (m). Edge agreement is measured where a pixel's ground footprint is
smaller than this in both image directions, i.e. where the pipe is at least a pixel wide whatever its course."""
DT_S = 0.02
"""The pose-time error under test."""
K4 = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)
CHROMA_CLASSES = ("dirt", "loose_dirt", "grass", "pipe", "haze", "sky_horizon", "sky_zenith")
TRACK_CLASSES = 2  # the first two of CHROMA_CLASSES


@dataclass
class Scene:
    world: Any
    renderer: Renderer
    builder: TargetBuilder
    centre: np.ndarray
    heading: np.ndarray


@pytest.fixture(scope="module")
def scene() -> Scene:
    world = build_world(SynthConfig(image_size=SIZE))
    assert world.rig.camera.size == SIZE
    renderer = Renderer(world.rig, world.track, world.costmap, world.scene, image_size=SIZE)
    builder = TargetBuilder(world.rig, world.costmap, LabelConfig(input_size=SIZE, output_size=SIZE))
    centre = world.track.centerline(0.5)
    d = np.roll(centre, -1, axis=0) - np.roll(centre, 1, axis=0)
    return Scene(world, renderer, builder, centre, np.arctan2(d[:, 1], d[:, 0]))


def classify(renderer: Renderer, image: np.ndarray, appearance: Appearance) -> tuple[np.ndarray, np.ndarray]:
    """``(track_coloured, pipe)`` (H, W) bool masks of a rendered BGR frame (see the module docstring)."""
    pal = renderer.material_colors(appearance)
    f = image.astype(np.float32) + 1.0
    chroma = np.stack([f[..., 0] / f[..., 2], f[..., 1] / f[..., 2]], axis=-1)
    cents = np.array([[(pal[n][0] + 1) / (pal[n][2] + 1), (pal[n][1] + 1) / (pal[n][2] + 1)] for n in CHROMA_CLASSES])
    nearest = np.argmin(np.linalg.norm(chroma[..., None, :] - cents, axis=-1), axis=-1)
    h, w = image.shape[:2]
    u, v = np.meshgrid(np.linspace(-1, 1, w), np.linspace(-1, 1, h))
    vignette = 1.0 - appearance.vignetting * (u * u + v * v) / 2.0
    dark = f.sum(axis=-1) < np.sqrt(pal["dirt"].sum() * pal["pipe"].sum()) * vignette
    return (nearest < TRACK_CLASSES) & ~dark, dark


@dataclass
class Agreement:
    track_coloured: float
    """Fraction of the target's track pixels (score mask) that are track-coloured in the render."""
    edge_on_pipe: float
    """Fraction of the target's resolved track-edge pixels with a rendered pipe pixel within 1 px."""
    edge_px: float
    """Mean distance (px) from those edge pixels to the nearest rendered pipe pixel."""
    centring_px: float
    """Mean |d_in - d_out| / 2 over those edge pixels: how far (px) the target's edge lies from the pipe's middle
    (d_in, d_out: distance to the nearest non-pipe pixel on the target's track side, and on its off side)."""
    centred: float
    """Fraction of those edge pixels whose |d_in - d_out| / 2 <= 0.5 px (the edge is in the pipe's middle pixel)."""


def agreement(builder: TargetBuilder, map_T_base: np.ndarray, track_coloured: np.ndarray, pipe: np.ndarray,
              near: np.ndarray) -> Agreement:
    """Agreement of the image-plane target built at ``map_T_base`` with a classified render."""
    target, known = builder.imageplane(map_T_base)
    track = score_mask(target, known).astype(bool)
    off = known.astype(bool) & ~track
    edge = track & (cv2.dilate(off.astype(np.uint8), K4) > 0) & near
    dist = cv2.distanceTransform((~pipe).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_in = cv2.distanceTransform((~(track & ~pipe)).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_out = cv2.distanceTransform((~(off & ~pipe)).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    centring = np.abs(d_in[edge] - d_out[edge]) / 2
    return Agreement(float((track_coloured & track).sum() / track.sum()), float((dist[edge] <= 1.0).mean()),
                     float(dist[edge].mean()), float(centring.mean()), float((centring <= 0.5).mean()))


def resolved_ground(builder: TargetBuilder, map_T_base: np.ndarray) -> np.ndarray:
    """(H, W) bool: ground pixels whose footprint (distance to the next row's and column's ground point) < PIPE_M."""
    pts, seen = builder.ground_points(map_T_base)
    d_row = np.full(seen.shape, np.inf)
    d_col = np.full(seen.shape, np.inf)
    d_row[:-1] = np.linalg.norm(pts[1:] - pts[:-1], axis=-1)
    d_col[:, :-1] = np.linalg.norm(pts[:, 1:] - pts[:, :-1], axis=-1)
    d_row[:-1][~(seen[1:] & seen[:-1])] = np.inf
    d_col[:, :-1][~(seen[:, 1:] & seen[:, :-1])] = np.inf
    return seen & (np.maximum(d_row, d_col) < PIPE_M)


def render_classified(s: Scene, map_T_base: np.ndarray, appearance: Appearance, seed: int) -> tuple[Any, Any]:
    image = s.renderer.render(map_T_base, appearance, np.random.default_rng(seed))
    return classify(s.renderer, image, appearance)


APPEARANCES = [Appearance()] + [Appearance.sample(np.random.default_rng(k)) for k in (5, 6)]


def track_poses(s: Scene) -> list[tuple[str, np.ndarray]]:
    """Poses on the centreline every 7.5 m in both directions, and perturbed ones (lateral, yaw, roll, pitch)."""
    out = []
    for i in range(0, len(s.centre), 15):
        for rev in (0, 1):
            yaw = s.heading[i] + np.pi * rev
            out.append((f"s{i / 2:.0f}m {'cw' if rev else 'ccw'}", pose_matrix([*s.centre[i], 0.0], [0, 0, yaw])))
    rng = np.random.default_rng(3)
    for i in rng.choice(len(s.centre), 6, replace=False):
        yaw = s.heading[i] + np.pi * (i % 2)
        lateral = rng.uniform(-0.5, 0.5)
        pos = [*(s.centre[i] + lateral * np.array([-np.sin(yaw), np.cos(yaw)])), rng.normal(0, 0.01)]
        rpy = [rng.normal(0, 0.02), rng.normal(0, 0.02), yaw + rng.uniform(-0.25, 0.25)]
        out.append((f"perturbed s{i / 2:.0f}m", pose_matrix(pos, rpy)))
    return out


def test_imageplane_track_pixels_are_track_coloured_in_the_render(scene: Scene) -> None:
    rows = []
    for k, (name, pose) in enumerate(track_poses(scene)):
        app = APPEARANCES[k % len(APPEARANCES)]
        tc, pipe = render_classified(scene, pose, app, k)
        a = agreement(scene.builder, pose, tc, pipe, resolved_ground(scene.builder, pose))
        rows.append((name, a))
    tcs = np.array([a.track_coloured for _, a in rows])
    on_pipe = np.array([a.edge_on_pipe for _, a in rows])
    print(f"\n[label/render] {len(rows)} poses: track pixels track-coloured mean {tcs.mean():.4f} "
          f"min {tcs.min():.4f}; resolved track edge on the rendered pipe (<= 1 px) mean {on_pipe.mean():.3f} "
          f"min {on_pipe.min():.3f}")
    for name, a in rows:
        print(f"  {name:>18}: {a.track_coloured:.4f}  edge on pipe {a.edge_on_pipe:.3f}  edge {a.edge_px:.2f} px"
              f"  off-centre {a.centring_px:.2f} px")
    # measured: track-coloured 0.985 mean, 0.962 min (a pose 0.4 m off the centreline, near the pipe); every
    # resolved edge pixel on the pipe
    assert tcs.min() >= 0.95, rows[int(tcs.argmin())]
    assert on_pipe.mean() >= 0.9, on_pipe


def test_a_wrong_pose_fails_the_agreement(scene: Scene) -> None:
    """The measure can fail: a target built 0.3 m to the side and 3 deg off leaves the rendered pipe."""
    name, pose = track_poses(scene)[0]
    tc, pipe = render_classified(scene, pose, APPEARANCES[0], 0)
    near = resolved_ground(scene.builder, pose)
    good = agreement(scene.builder, pose, tc, pipe, near)
    bad = agreement(scene.builder, pose @ pose_matrix([0.0, 0.3, 0.0], [0, 0, np.deg2rad(3.0)]), tc, pipe, near)
    print(f"\n[label/render] {name}: edge on pipe {good.edge_on_pipe:.3f} at the right pose, "
          f"{bad.edge_on_pipe:.3f} at the wrong one")
    assert bad.edge_on_pipe < good.edge_on_pipe - 0.3
    assert bad.edge_px > good.edge_px + 1.0


def test_20ms_pose_time_error_on_the_driven_trajectory_is_measured(scene: Scene) -> None:
    """Render at the true capture pose, label at the pose 20 ms later / earlier on the simulated driver's run.

    The car follows the track, so in 20 ms the track bends with it: the label moves by a fraction of a pixel
    (measured here, and bounded so that a pose-interpolation bug that moved it more would fail).
    """
    traj = drive(scene.world, SynthConfig(image_size=SIZE, duration_s=6.0), 0, "ccw", 6.0)
    step = int(round(DT_S * 200))  # the trajectory is sampled at 200 Hz
    speed = np.linalg.norm(traj.velocity_map[:, :2], axis=1)
    yaw_rate = traj.angular_velocity_body[:, 2]

    def pose(k: int) -> np.ndarray:
        return pose_matrix(traj.position[k], traj.rpy[k])

    rows = []
    for j, k in enumerate(range(200, len(traj) - step, 150)):
        app = APPEARANCES[j % len(APPEARANCES)]
        true = pose(k)
        tc, pipe = render_classified(scene, true, app, j)
        res = resolved_ground(scene.builder, true)
        track0 = score_mask(*scene.builder.imageplane(true))
        a0 = agreement(scene.builder, true, tc, pipe, res)
        off = [agreement(scene.builder, pose(k + d), tc, pipe, res) for d in (step, -step)]
        flips = np.mean([(score_mask(*scene.builder.imageplane(pose(k + d))) != track0).mean() for d in (step, -step)])
        rows.append((k, speed[k], yaw_rate[k], a0, off, flips))
    print(f"\n[label/render] driven run (target 6 m/s): 20 ms pose-time error at {len(rows)} frames")
    for k, v, w, a0, off, flips in rows:
        print(f"  t={k / 200:5.2f}s v={v:4.2f} m/s r={w:+5.2f} rad/s: track-coloured {a0.track_coloured:.4f} -> "
              f"{np.mean([a.track_coloured for a in off]):.4f}; off-centre {a0.centring_px:.2f} -> "
              f"{np.mean([a.centring_px for a in off]):.2f} px; pixels relabelled {flips:.3%}")
    c0 = np.mean([r[3].centring_px for r in rows])
    c1 = np.mean([a.centring_px for r in rows for a in r[4]])
    relabelled = np.array([r[5] for r in rows])
    e0 = np.mean([r[3].centred for r in rows])
    e1 = np.mean([a.centred for r in rows for a in r[4]])
    print(f"  mean off-centre {c0:.3f} -> {c1:.3f} px, edge centred {e0:.3f} -> {e1:.3f}, relabelled "
          f"{relabelled.mean():.3%} (max {relabelled.max():.3%})")
    # measured: off-centre 0.38 -> 0.44 px, edge centred 0.77 -> 0.71, 0.15 % of pixels relabelled (max 0.27 %)
    assert speed[200:].max() > 6.0 and np.abs(yaw_rate).max() > 0.8  # a real corner at speed was driven
    assert relabelled.min() > 0  # the error is there ...
    assert c1 >= c0 - 0.02 and c1 - c0 < 0.5 and relabelled.max() < 0.01  # ... and sub-pixel at 320x256


def test_20ms_pose_time_error_at_corner_yaw_rate_degrades_the_labels(scene: Scene) -> None:
    """The issue's model: the label pose is off by v*dt along the heading and r*dt in yaw (v = 6 m/s, r = 1 rad/s,
    the driver's corner yaw rate here), on poses where the track does not turn with the car (straights; a slide or
    a yaw oscillation in a corner). The agreement with the render falls by a clear, measured margin."""
    v, r = 6.0, 1.0
    curv = np.abs(np.angle(np.exp(1j * (np.roll(scene.heading, -1) - np.roll(scene.heading, 1))))) / 1.0
    straight = np.flatnonzero(curv < 0.06)[::12]
    rows = []
    for j, i in enumerate(straight):
        rev = j % 2
        app = APPEARANCES[j % len(APPEARANCES)]
        true = pose_matrix([*scene.centre[i], 0.0], [0, 0, scene.heading[i] + np.pi * rev])
        tc, pipe = render_classified(scene, true, app, j)
        res = resolved_ground(scene.builder, true)
        a0 = agreement(scene.builder, true, tc, pipe, res)
        off = [agreement(scene.builder, true @ pose_matrix([sv * DT_S, 0, 0], [0, 0, sr * DT_S]), tc, pipe, res)
               for sv, sr in ((v, r), (v, -r), (-v, r), (-v, -r))]
        rows.append((i, a0, off))
    f0 = np.array([a0.edge_on_pipe for _, a0, _ in rows])
    f1 = np.array([np.mean([a.edge_on_pipe for a in off]) for _, _, off in rows])
    c0 = np.array([a0.centring_px for _, a0, _ in rows])
    c1 = np.array([np.mean([a.centring_px for a in off]) for _, _, off in rows])
    t0 = np.array([a0.track_coloured for _, a0, _ in rows])
    t1 = np.array([np.mean([a.track_coloured for a in off]) for _, _, off in rows])
    print(f"\n[label/render] 20 ms at {v} m/s, {r} rad/s, {len(rows)} straight poses: track-coloured {t0.mean():.4f} "
          f"-> {t1.mean():.4f}; edge on pipe {f0.mean():.3f} -> {f1.mean():.3f}; off-centre {c0.mean():.2f} -> "
          f"{c1.mean():.2f} px")
    e0 = np.array([a0.centred for _, a0, _ in rows])
    e1 = np.array([np.mean([a.centred for a in off]) for _, _, off in rows])
    print(f"  edge centred on the pipe (<= 0.5 px) {e0.mean():.3f} -> {e1.mean():.3f}")
    # measured: edge centred 0.81 -> 0.25, off-centre 0.33 -> 1.00 px; track-coloured unchanged (0.988)
    assert f0.min() >= 0.98 and t0.min() >= 0.95
    assert e1.mean() <= e0.mean() - 0.15  # the label edge moves off the rendered boundary's middle ...
    assert c1.mean() >= 2.0 * c0.mean() and c1.mean() >= c0.mean() + 0.4  # ... by a measured fraction of a pixel
