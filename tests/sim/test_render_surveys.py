"""Renderer on the project's own surveys: the builtin track and AutoRally's real Marietta boundaries."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from costmap_data.geometry.homography import camera_T_map_of, project_ground
from costmap_data.geometry.rig import default_rig
from costmap_data.geometry.rotations import pose_matrix
from costmap_data.sim.render import Appearance, Renderer, World

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"
MARIETTA = REAL / "autorally" / "marietta" / "track_boundaries.npz"


def _check_track(track, costmap, tmp_world_seed: int) -> None:  # type: ignore[no-untyped-def]
    """Centreline pixels are dirt-brown and far brighter than the pipe, from poses all around the lap."""
    world = World.generate(track, tmp_world_seed)
    r = Renderer(default_rig(), track, costmap, world, image_size=(320, 256))
    app = Appearance.sample(np.random.default_rng(tmp_world_seed))
    colors = r.material_colors(app)
    cl = track.centerline(0.05)
    fractions = []
    for k in range(0, len(cl), len(cl) // 6):
        p, q = cl[k], cl[(k + 10) % len(cl)]
        pose = pose_matrix([p[0], p[1], 0.0], [0.0, 0.0, float(np.arctan2(q[1] - p[1], q[0] - p[0]))])
        img = cv2.blur(r.render(pose, app, np.random.default_rng(k)), (3, 3)).astype(float)
        ahead = cl[np.linalg.norm(cl - p, axis=1) < 10.0]
        uv, ok = project_ground(r.camera, camera_T_map_of(pose, default_rig().base_T_camera), ahead)
        ok &= r.camera.in_image(uv, margin=-2.0)
        ij = np.rint(uv[ok]).astype(int)
        px = img[ij[:, 1], ij[:, 0]]
        brown = (px[:, 2] > 1.08 * px[:, 1]) & (px[:, 2] > 1.08 * px[:, 0])
        fractions.append(np.mean(brown & (px.mean(axis=1) > 2.0 * colors["pipe"].mean())))
        assert ok.sum() > 30
    assert min(fractions) >= 0.95, fractions


def test_builtin_track_renders_its_centreline_on_dirt() -> None:
    from costmap_data.track import builtin_track, rasterize_track

    track = builtin_track()
    _check_track(track, rasterize_track(track), 3)


def test_real_marietta_track_renders_its_centreline_on_dirt(tmp_path: Path) -> None:
    if not MARIETTA.is_file():
        pytest.skip("../shared/real not present: Marietta track_boundaries.npz unavailable")
    from costmap_data.track import load_survey

    local = tmp_path / "track_boundaries.npz"
    shutil.copy(MARIETTA, local)
    survey = load_survey(local)
    assert survey.track is not None
    _check_track(survey.track, survey.costmap, 5)
