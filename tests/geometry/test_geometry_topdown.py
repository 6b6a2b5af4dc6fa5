"""The top-down grid is exactly the one documented in docs/ARCHITECTURE.md."""

import cv2
import numpy as np

from costmap_data.geometry.rotations import pose_matrix
from costmap_data.geometry.topdown import TopdownGrid


def test_documented_offsets() -> None:
    g = TopdownGrid()
    p = g.base_points()
    assert p.shape == (128, 160, 2)
    np.testing.assert_allclose(p[127, :, 0], 0.0)  # bottom row is the vehicle
    np.testing.assert_allclose(p[0, :, 0], 12.7)
    np.testing.assert_allclose(p[:, 0, 1], 7.95)  # left column is +y (left)
    np.testing.assert_allclose(p[:, 159, 1], -7.95)
    r, c = 37, 101
    np.testing.assert_allclose(p[r, c], [(128 - 1 - r) * 0.1, ((160 - 1) / 2 - c) * 0.1])


def test_to_pixel_inverts_base_points() -> None:
    g = TopdownGrid(width=100, height=80, resolution=0.2)
    p = g.base_points()
    row, col = g.to_pixel(p[..., 0], p[..., 1])
    rr, cc = np.meshgrid(np.arange(80), np.arange(100), indexing="ij")
    np.testing.assert_allclose(row, rr, atol=1e-12)
    np.testing.assert_allclose(col, cc, atol=1e-12)


def test_map_points_for_random_poses_within_one_pixel() -> None:
    g = TopdownGrid()
    rng = np.random.default_rng(5)
    for _ in range(20):
        yaw = rng.uniform(-np.pi, np.pi)
        T = pose_matrix([rng.uniform(-30, 30), rng.uniform(-30, 30), 0.0], [0.0, 0.0, yaw])
        mp = g.map_points(T)
        r, c = rng.integers(0, 128), rng.integers(0, 160)
        fwd, left = (127 - r) * 0.1, (79.5 - c) * 0.1
        expected = T[:2, 3] + fwd * np.array([np.cos(yaw), np.sin(yaw)]) + left * np.array([-np.sin(yaw), np.cos(yaw)])
        assert np.linalg.norm(mp[r, c] - expected) < 1e-9
        # the affine form agrees
        A = g.map_A_pixel(T)
        np.testing.assert_allclose(A @ [c, r, 1.0], expected, atol=1e-9)


def test_warp_with_map_affine_cuts_the_right_pixels() -> None:
    """A map raster sampled through map_A_pixel puts a marked map point at the documented grid pixel."""
    g = TopdownGrid()
    rng = np.random.default_rng(9)
    ppm, xmin, ymin = 20.0, -40.0, -40.0
    raster = np.zeros((1600, 1600), np.float32)
    for _ in range(10):
        yaw = rng.uniform(-np.pi, np.pi)
        T = pose_matrix([rng.uniform(-20, 20), rng.uniform(-20, 20), 0.0], [0.0, 0.0, yaw])
        r, c = int(rng.integers(5, 123)), int(rng.integers(5, 155))
        target = g.map_A_pixel(T) @ [c, r, 1.0]
        raster[:] = 0
        col_m, row_m = (target[0] - xmin) * ppm - 0.5, (target[1] - ymin) * ppm - 0.5
        cv2.circle(raster, (round(col_m), round(row_m)), 1, 1.0, -1)
        # raster pixel (col, row) centre is at map x = xmin + (col + 0.5) / ppm, y = ymin + (row + 0.5) / ppm
        A = g.map_A_pixel(T)
        R = np.array([[ppm, 0, -xmin * ppm - 0.5], [0, ppm, -ymin * ppm - 0.5]])
        M = R @ np.vstack([A, [0, 0, 1]])
        td = cv2.warpAffine(raster, M, (160, 128), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        rr, cc = np.unravel_index(np.argmax(td), td.shape)
        assert abs(rr - r) <= 1 and abs(cc - c) <= 1
