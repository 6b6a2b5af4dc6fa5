"""Geometry of the labels: image-plane targets against cv2.projectPoints, top-down pixels at their offsets."""

import cv2
import numpy as np
import pytest

from costmap_data.geometry.rig import default_rig
from costmap_data.geometry.rotations import pose_matrix
from costmap_data.geometry.topdown import TopdownGrid
from costmap_data.label.config import LabelConfig
from costmap_data.label.masks import loss_mask, score_mask
from costmap_data.label.targets import TargetBuilder, raster_affine
from costmap_data.track import CostMap


def ramp_costmap(axis: int, lo: float = -30.0, hi: float = 30.0, ppm: float = 20.0) -> CostMap:
    """A raster whose value encodes one map coordinate linearly in [0.05, 0.95] (no clipping)."""
    n = int((hi - lo) * ppm)
    centres = lo + (np.arange(n) + 0.5) / ppm
    ramp = (0.05 + 0.9 * (centres - lo) / (hi - lo)).astype(np.float32)
    grid = np.tile(ramp, (n, 1)) if axis == 0 else np.tile(ramp[:, None], (1, n))
    return CostMap(x_bounds=(lo, hi), y_bounds=(lo, hi), pixels_per_meter=ppm, channel0=grid)


def decode_ramp(v: np.ndarray, lo: float = -30.0, hi: float = 30.0) -> np.ndarray:
    return lo + (v - 0.05) / 0.9 * (hi - lo)


def random_poses(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        pos = np.array([rng.uniform(-8, 8), rng.uniform(-8, 8), rng.normal(0, 0.01)])
        rpy = np.array([rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(-np.pi, np.pi)])
        out.append(pose_matrix(pos, rpy))
    return out


def test_raster_affine_matches_costmap_sample() -> None:
    cm = ramp_costmap(0)
    a = raster_affine(cm)
    x, y = np.array([-12.34, 0.0, 7.77]), np.array([3.3, -4.1, 9.9])
    col = a[0, 0] * x + a[0, 2]
    row = a[1, 1] * y + a[1, 2]
    sampled = cv2.remap(cm.channel0, col.astype(np.float32)[None], row.astype(np.float32)[None],
                        cv2.INTER_LINEAR)[0]
    np.testing.assert_allclose(sampled, cm.sample(x, y), atol=1e-5)


def test_topdown_pixel_is_the_map_point_at_its_offset() -> None:
    rng = np.random.default_rng(0)
    cfg = LabelConfig()
    grid = TopdownGrid(160, 128, 0.1)
    base = grid.base_points()  # (H, W, 2) x fwd, y left
    rig = default_rig()
    bx, by = TargetBuilder(rig, ramp_costmap(0), cfg), TargetBuilder(rig, ramp_costmap(1), cfg)
    for pose in random_poses(rng, 5):
        yaw = np.arctan2(pose[1, 0], pose[0, 0])
        c, s = np.cos(yaw), np.sin(yaw)
        ex = pose[0, 3] + c * base[..., 0] - s * base[..., 1]
        ey = pose[1, 3] + s * base[..., 0] + c * base[..., 1]
        tx, kx = bx.topdown(pose)
        ty, _ = by.topdown(pose)
        assert kx.all()
        err = np.hypot(decode_ramp(tx) - ex, decode_ramp(ty) - ey)
        assert err.max() < 0.1  # within one top-down pixel (0.1 m)
        # The bottom-row centre is the vehicle.
        assert np.hypot(decode_ramp(tx[127, 79:81]).mean() - pose[0, 3],
                        decode_ramp(ty[127, 79:81]).mean() - pose[1, 3]) < 0.02


def test_imageplane_ground_points_reproject_with_cv2_projectPoints() -> None:
    rng = np.random.default_rng(1)
    rig = default_rig()
    cfg = LabelConfig()
    b = TargetBuilder(rig, ramp_costmap(0), cfg)
    cam = rig.camera
    ow, oh = cfg.output_size
    u, v = np.meshgrid(np.arange(ow), np.arange(oh))
    # Output pixel centres in full-resolution pixel coordinates (docs/ARCHITECTURE.md convention).
    uf = (u + 0.5) * cam.width / ow - 0.5
    vf = (v + 0.5) * cam.height / oh - 0.5
    for pose in random_poses(rng, 3):
        pts, seen = b.ground_points(pose)
        assert 0.2 < seen.mean() < 0.95  # sky on top, ground below
        cam_T_map = np.linalg.inv(pose @ rig.base_T_camera)
        rvec, _ = cv2.Rodrigues(cam_T_map[:3, :3])
        obj = np.concatenate([pts[seen], np.zeros((seen.sum(), 1))], axis=1)
        img, _ = cv2.projectPoints(obj, rvec, cam_T_map[:3, 3], cam.K, cam.D)
        err = np.hypot(img[:, 0, 0] - uf[seen], img[:, 0, 1] - vf[seen])
        assert err.max() < 0.5


def test_homography_maps_ground_to_undistorted_input_pixels() -> None:
    rng = np.random.default_rng(2)
    rig = default_rig()
    cfg = LabelConfig()
    b = TargetBuilder(rig, ramp_costmap(0), cfg)
    k_in = b.input_camera.K
    for pose in random_poses(rng, 3):
        h_map, h_base = b.homographies(pose)
        cam_T_map = np.linalg.inv(pose @ rig.base_T_camera)
        rvec, _ = cv2.Rodrigues(cam_T_map[:3, :3])
        ground = np.array([[2.0, 0.5], [5.0, -1.0], [9.0, 2.0]])  # base_link ground points ahead
        world = (pose[:2, :2] @ ground.T).T + pose[:2, 3]
        obj = np.concatenate([world, np.zeros((3, 1))], axis=1)
        ref, _ = cv2.projectPoints(obj, rvec, cam_T_map[:3, 3], k_in, np.zeros(5))
        hp = h_map @ np.vstack([world.T, np.ones(3)])
        assert np.all(hp[2] > 0)  # in front of the camera: positive w
        np.testing.assert_allclose((hp[:2] / hp[2]).T, ref[:, 0], atol=1e-6)
        # img_H_base is the same projection for base_link points when the vehicle is level.
    level = pose_matrix(np.zeros(3), np.zeros(3))
    h_map, h_base = b.homographies(level)
    np.testing.assert_allclose(h_map / h_map[2, 2], h_base / h_base[2, 2], atol=1e-9)


def test_imageplane_sky_is_white_and_unknown() -> None:
    rig = default_rig()
    b = TargetBuilder(rig, ramp_costmap(0), LabelConfig())
    target, known = b.imageplane(pose_matrix(np.zeros(3), np.zeros(3)))
    assert target.shape == (128, 160) and known.dtype == np.uint8
    assert np.all(target[0] == 1.0) and not known[0].any()  # top row looks at the sky
    assert known[-1].all()                                   # bottom row sees the ground


def test_masks_are_the_track_and_a_ten_pixel_band() -> None:
    target = np.ones((128, 160), np.float32)
    target[64, 80] = 0.3
    s = score_mask(target)
    assert s.sum() == 1
    m = loss_mask(s, 10)
    yy, xx = np.mgrid[:128, :160]
    expected = np.hypot(yy - 64, xx - 80) <= 10
    assert np.array_equal(m.astype(bool), expected)
    # Known mask restricts the score mask; the boundary value 1.0 is not track.
    target[0, 0] = 1.0
    assert score_mask(target, np.zeros_like(target, np.uint8)).sum() == 0


@pytest.mark.parametrize("band", [0, 3])
def test_loss_mask_band_sizes(band: int) -> None:
    s = np.zeros((20, 20), np.uint8)
    s[10, 10] = 1
    assert loss_mask(s, band).sum() == (1 if band == 0 else 29)


def test_topdown_known_mask_equals_the_per_pixel_test_at_the_raster_edge() -> None:
    """Grids that leave the survey's raster: the batch builder's known mask (corner shortcut, else per pixel) is
    the per-pixel test's mask exactly, for grids wholly outside, partly outside and just inside."""
    import cv2

    from costmap_data.track import load_survey

    builder = TargetBuilder(default_rig(), load_survey(None).costmap, LabelConfig())
    xb, yb = builder.costmap.x_bounds, builder.costmap.y_bounds
    rng = np.random.default_rng(3)
    poses, partial = [], 0
    for _ in range(120):
        p = np.eye(4)
        yaw = rng.uniform(-np.pi, np.pi)
        p[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        p[0, 3] = rng.choice([xb[0], xb[1]]) + rng.normal(0, 8)
        p[1, 3] = rng.uniform(yb[0] - 5, yb[1] + 5)
        poses.append(p)
    td, known = builder.topdown_batch(np.stack(poses))
    for p, k in zip(poses, known, strict=True):
        yaw = np.arctan2(p[1, 0], p[0, 0])
        mb = np.array([[np.cos(yaw), -np.sin(yaw), p[0, 3]], [np.sin(yaw), np.cos(yaw), p[1, 3]], [0, 0, 1.0]])
        m = (builder._map_to_raster3 @ (mb @ builder._base_from_td3))[:2]
        src = cv2.transform(builder._td_pixels, m.astype(np.float32))
        cmax, rmax = builder._raster_max
        want = ((src[..., 0] >= 0) & (src[..., 0] <= cmax) & (src[..., 1] >= 0) & (src[..., 1] <= rmax))
        assert np.array_equal(k.astype(bool), want)
        partial += bool(0 < want.sum() < want.size)
    assert partial > 20  # the edge cases were exercised
