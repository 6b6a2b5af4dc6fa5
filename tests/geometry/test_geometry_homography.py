"""Ground-plane homography and exact ground projection."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from costmap_data.geometry.homography import (
    apply_homography,
    camera_T_map_of,
    img_H_base,
    img_H_map,
    pixel_ground_points,
    project_ground,
)
from costmap_data.geometry.rig import default_rig
from costmap_data.geometry.rotations import invert_se3, pose_matrix

RNG = np.random.default_rng(11)


def _pose() -> np.ndarray:
    return pose_matrix(
        [RNG.uniform(-20, 20), RNG.uniform(-20, 20), RNG.uniform(-0.05, 0.05)],
        [RNG.uniform(-0.05, 0.05), RNG.uniform(-0.05, 0.05), RNG.uniform(-np.pi, np.pi)],
    )


def _ground_points_ahead(map_T_base: np.ndarray, n: int) -> np.ndarray:
    base = np.column_stack([RNG.uniform(1.0, 15.0, n), RNG.uniform(-6, 6, n), np.zeros(n)])
    # points on the map ground: drop onto z = 0 of map along base's xy
    p = base @ map_T_base[:3, :3].T + map_T_base[:3, 3]
    p[:, 2] = 0.0
    return p


def test_homography_equals_projection_without_distortion() -> None:
    rig = default_rig()
    cam0 = replace(rig.camera, D=np.zeros(5), _rays={})
    for _ in range(5):
        map_T_base = _pose()
        camera_T_map = camera_T_map_of(map_T_base, rig.base_T_camera)
        H = img_H_map(cam0.K, camera_T_map)
        pts = _ground_points_ahead(map_T_base, 300)
        uv_h, ok_h = apply_homography(H, pts[:, :2])
        uv_p, ok_p = project_ground(cam0, camera_T_map, pts[:, :2])
        assert ok_h.all() and ok_p.all()
        np.testing.assert_allclose(uv_h, uv_p, atol=1e-8)


def test_project_ground_matches_cv2_with_distortion() -> None:
    rig = default_rig()
    cam = rig.camera
    map_T_base = _pose()
    camera_T_map = camera_T_map_of(map_T_base, rig.base_T_camera)
    pts = _ground_points_ahead(map_T_base, 2000)
    uv, ok = project_ground(cam, camera_T_map, pts)
    rvec, _ = cv2.Rodrigues(camera_T_map[:3, :3])
    ref, _ = cv2.projectPoints(pts, rvec, camera_T_map[:3, 3], np.asarray(cam.K), np.asarray(cam.D))
    inside = ok & cam.in_image(uv)
    assert inside.sum() > 500
    assert np.abs(uv[inside] - ref[inside, 0]).max() < 0.5


def test_points_behind_camera_are_invalid_in_both() -> None:
    rig = default_rig()
    map_T_base = np.eye(4)
    camera_T_map = camera_T_map_of(map_T_base, rig.base_T_camera)
    behind = np.array([[-3.0, 0.0], [-10.0, 2.0]])
    _, ok_h = apply_homography(img_H_map(rig.camera.K, camera_T_map), behind)
    _, ok_p = project_ground(rig.camera, camera_T_map, behind)
    assert not ok_h.any() and not ok_p.any()


def test_img_H_base_equals_img_H_map_at_identity_pose() -> None:
    rig = default_rig()
    camera_T_base = invert_se3(rig.base_T_camera)
    np.testing.assert_allclose(img_H_base(rig.camera.K, camera_T_base),
                               img_H_map(rig.camera.K, camera_T_map_of(np.eye(4), rig.base_T_camera)), atol=1e-12)


@pytest.mark.parametrize("size", [(160, 128), (640, 512)])
def test_pixel_ground_points_project_back_to_pixel_centres(size: tuple[int, int]) -> None:
    rig = default_rig()
    w, h = size
    cam = rig.camera.scaled(w, h)
    map_T_base = _pose()
    camera_T_map = camera_T_map_of(map_T_base, rig.base_T_camera)
    g = pixel_ground_points(rig.camera, camera_T_map, w, h)
    assert g.shape == (h, w, 2)
    seen = np.isfinite(g[..., 0])
    assert seen[-1].all() and not seen[0].any()  # ground at the bottom, sky at the top
    uv, ok = project_ground(cam, camera_T_map, g[seen])
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    assert ok.all()
    assert np.abs(uv - np.stack([u, v], -1)[seen]).max() < 0.05
    far = pixel_ground_points(rig.camera, camera_T_map, w, h, max_range=10.0)
    assert np.isfinite(far[..., 0]).sum() < seen.sum()


def test_homography_at_network_input_size_follows_the_pixel_convention() -> None:
    """img_H_map with the scaled K maps ground points to (u_full + 0.5) * s - 0.5 (docs/ARCHITECTURE.md)."""
    rig = default_rig()
    cam0 = replace(rig.camera, D=np.zeros(5), _rays={})
    small = cam0.scaled(640, 512)
    map_T_base = _pose()
    camera_T_map = camera_T_map_of(map_T_base, rig.base_T_camera)
    pts = _ground_points_ahead(map_T_base, 200)[:, :2]
    uv_full, ok_f = apply_homography(img_H_map(cam0.K, camera_T_map), pts)
    uv_small, ok_s = apply_homography(img_H_map(small.K, camera_T_map), pts)
    assert ok_f.all() and ok_s.all()
    np.testing.assert_allclose(uv_small, (uv_full + 0.5) * 0.5 - 0.5, atol=1e-9)
    # and with distortion, the exact projection of the scaled camera obeys the same convention
    uv_d_full, _ = project_ground(rig.camera, camera_T_map, pts)
    uv_d_small, _ = project_ground(rig.camera.scaled(640, 512), camera_T_map, pts)
    np.testing.assert_allclose(uv_d_small, (uv_d_full + 0.5) * 0.5 - 0.5, atol=1e-9)
