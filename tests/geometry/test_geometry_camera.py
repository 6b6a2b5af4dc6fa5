"""Camera model: exact plumb_bob against OpenCV, ray round trips, scaling, ROS camera_info YAML."""

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from costmap_data.errors import InputFileError, LabelError
from costmap_data.geometry.camera import (
    CameraModel,
    FLEA3_1280x1024,
    load_camera_info_yaml,
    save_camera_info_yaml,
)
from costmap_data.geometry.errors import CameraFileError

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"
REAL_YAML = REAL / "autorally" / "config" / "camera_calibration_GUID.yaml"


def _points_over_image(cam: CameraModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """Random 3-D points whose pixels cover the whole image (through the exact inverse), at random depths."""
    uv = np.column_stack([rng.uniform(-0.5, cam.width - 0.5, n), rng.uniform(-0.5, cam.height - 0.5, n)])
    rays, ok = cam.unproject(uv)
    assert ok.all()
    return rays * rng.uniform(0.3, 60.0, (n, 1))


def test_project_matches_cv2_over_whole_image() -> None:
    cam = FLEA3_1280x1024
    rng = np.random.default_rng(0)
    pts = _points_over_image(cam, 5000, rng)
    # also the corners, where distortion is largest
    corners = np.array([[-0.5, -0.5], [1279.5, -0.5], [-0.5, 1023.5], [1279.5, 1023.5]])
    pts = np.vstack([pts, cam.unproject(corners)[0] * 5.0])
    uv, valid = cam.project(pts)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.asarray(cam.K), np.asarray(cam.D))
    assert valid.all()
    err = np.abs(uv - ref[:, 0, :]).max()
    assert err < 0.5
    assert err < 1e-6  # in fact exact to rounding
    assert cam.in_image(uv, margin=1e-6).all()


def test_project_rejects_points_behind_camera() -> None:
    uv, valid = FLEA3_1280x1024.project(np.array([[0.0, 0.0, -1.0], [0.1, 0.0, 0.0], [0.0, 0.0, 2.0]]))
    assert valid.tolist() == [False, False, True]
    assert np.isnan(uv[:2]).all()
    np.testing.assert_allclose(uv[2], [FLEA3_1280x1024.cx, FLEA3_1280x1024.cy])


def test_pixel_rays_round_trip_every_pixel() -> None:
    cam = FLEA3_1280x1024.scaled(640, 512)
    rays = cam.pixel_rays()
    assert rays.shape == (512, 640, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    uv, valid = cam.project(rays.reshape(-1, 3))
    u, v = np.meshgrid(np.arange(640.0), np.arange(512.0))
    assert valid.all()
    assert np.abs(uv - np.stack([u, v], -1).reshape(-1, 2)).max() < 0.05
    assert cam.pixel_rays() is rays  # cached, computed once
    assert not rays.flags.writeable


def test_full_resolution_rays_round_trip_on_a_sample() -> None:
    cam = FLEA3_1280x1024
    rays = cam.pixel_rays()
    rows = np.r_[0:1024:37, 1023]
    sub = rays[rows][:, ::41]
    uv, _ = cam.project(sub.reshape(-1, 3))
    u, v = np.meshgrid(np.arange(1280.0)[::41], rows.astype(float))
    assert np.abs(uv - np.stack([u, v], -1).reshape(-1, 2)).max() < 0.05


def test_undistort_agrees_with_cv2_iterative() -> None:
    cam = FLEA3_1280x1024
    rng = np.random.default_rng(1)
    uv = np.column_stack([rng.uniform(0, 1279, 300), rng.uniform(0, 1023, 300)])
    rays, _ = cam.unproject(uv)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    K, D = np.asarray(cam.K), np.asarray(cam.D)
    ref = cv2.undistortPoints(uv[:, None, :], K, D, R=np.eye(3), P=np.eye(3), criteria=crit)[:, 0]
    np.testing.assert_allclose(rays[:, :2] / rays[:, 2:], ref, atol=1e-6)


def test_scaled_convention_maps_pixel_centres_to_same_rays() -> None:
    cam = FLEA3_1280x1024
    small = cam.scaled(640, 512)
    s = 0.5
    assert small.fx == pytest.approx(cam.fx * s)
    assert small.cx == pytest.approx((cam.cx + 0.5) * s - 0.5)
    assert small.cy == pytest.approx((cam.cy + 0.5) * s - 0.5)
    # output pixel (u, v) <-> full pixel ((u + 0.5) * W / w - 0.5, ...)  (docs/ARCHITECTURE.md)
    uv_small = np.array([[0.0, 0.0], [319.0, 255.0], [639.0, 511.0], [100.0, 400.0]])
    uv_full = (uv_small + 0.5) / s - 0.5
    np.testing.assert_allclose(small.unproject(uv_small)[0], cam.unproject(uv_full)[0], atol=1e-12)
    out = cam.scaled(160, 128)
    np.testing.assert_allclose(cam.pixel_rays(160, 128), out.pixel_rays(), atol=1e-15)
    np.testing.assert_allclose(out.unproject([[10.0, 20.0]])[0], cam.unproject([[(10.5) * 8 - 0.5, 20.5 * 8 - 0.5]])[0],
                               atol=1e-12)


def test_real_autorally_yaml_loads_unchanged(tmp_path: Path) -> None:
    if not REAL_YAML.is_file():
        pytest.skip("../shared/real not present: real camera_info YAML unavailable")
    cam = load_camera_info_yaml(REAL_YAML)
    assert (cam.width, cam.height, cam.distortion_model) == (1280, 1024, "plumb_bob")
    assert cam.name == "00b09d0100c6fd73"
    np.testing.assert_allclose(cam.K, FLEA3_1280x1024.K, rtol=0, atol=0)
    np.testing.assert_allclose(cam.D, FLEA3_1280x1024.D, rtol=0, atol=0)
    assert cam.P is not None and cam.P[0, 0] == pytest.approx(831.5144044576164)
    # save -> load round trip keeps every number exactly
    out = tmp_path / "camera.yaml"
    save_camera_info_yaml(cam, out)
    again = load_camera_info_yaml(out)
    for attr in ("K", "D", "R", "P"):
        np.testing.assert_array_equal(getattr(again, attr), getattr(cam, attr))
    assert (again.width, again.height, again.name) == (1280, 1024, cam.name)


def _write_variant(tmp_path: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    import yaml

    from costmap_data.geometry.camera import camera_info_yaml_text

    data = yaml.safe_load(camera_info_yaml_text(FLEA3_1280x1024))
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d.pop("camera_matrix"), "camera_matrix' is missing"),
        (lambda d: d.pop("image_width"), "image_width' is missing"),
        (lambda d: d["camera_matrix"].update(data=[1.0] * 8), "must be 3x3"),
        (lambda d: d["distortion_coefficients"].update(data=[0.1, 0.2, 0.3], cols=3), "5 distortion"),
        (lambda d: d["camera_matrix"]["data"].__setitem__(0, -5.0), "focal lengths must be positive"),
        (lambda d: d.update(distortion_model="fisheye"), "not supported"),
        (lambda d: d.update(image_width=500), "outside the 500x1024 image"),
    ],
)
def test_bad_camera_files_give_clear_errors(tmp_path: Path, edit, match: str) -> None:  # type: ignore[no-untyped-def]
    path = _write_variant(tmp_path, edit)
    with pytest.raises(CameraFileError, match=match) as info:
        load_camera_info_yaml(path)
    assert isinstance(info.value, InputFileError) and not isinstance(info.value, LabelError)
    assert info.value.exit_code == 5  # unchanged by the neutral base
    assert str(path) in str(info.value)


def test_missing_file_and_garbage(tmp_path: Path) -> None:
    with pytest.raises(CameraFileError, match="not found"):
        load_camera_info_yaml(tmp_path / "nope.yaml")
    bad = tmp_path / "garbage.yaml"
    bad.write_text("[1, 2, 3]\n")
    with pytest.raises(CameraFileError, match="mapping"):
        load_camera_info_yaml(bad)


def test_zero_distortion_is_pinhole() -> None:
    cam = replace(FLEA3_1280x1024, D=np.zeros(5), _rays={})
    p = np.array([[0.3, -0.2, 2.0]])
    uv, _ = cam.project(p)
    np.testing.assert_allclose(uv[0], [cam.fx * 0.15 + cam.cx, cam.fy * -0.1 + cam.cy])


def test_fold_back_of_strong_distortion_is_invalid_not_wrong() -> None:
    """With k1 strongly negative, r (1 + k1 r^2) folds back beyond r = 1 / sqrt(3 |k1|): far-off-axis points
    would land inside the image again. project() marks them invalid; pixel rays there are NaN."""
    cam = CameraModel(64, 48, np.array([[30.0, 0, 31.5], [0, 30.0, 23.5], [0, 0, 1]]),
                      np.array([-0.4, 0.0, 0.0, 0.0, 0.0]))
    r_max = cam.max_radius()
    assert r_max == pytest.approx(1 / np.sqrt(1.2))
    inside = np.array([[0.5 * r_max, 0.0, 1.0]])
    beyond = np.array([[1.5 * r_max, 0.0, 1.0]])
    assert cam.project(inside)[1].all()
    uv, ok = cam.project(beyond)
    assert not ok.any() and np.isnan(uv).all()
    # the monotonic range's image edge: radius r_max (1 + k1 r_max^2) * f = ~18 px; corners lie beyond it
    rays = cam.pixel_rays()
    assert np.isfinite(rays[24, 32]).all()
    assert np.isnan(rays[0, 0]).all()
    assert FLEA3_1280x1024.max_radius() == np.inf


@pytest.mark.parametrize("name", ["flea3", "0012", "left: camera", "true"])
def test_camera_name_round_trips(tmp_path: Path, name: str) -> None:
    path = tmp_path / "camera.yaml"
    save_camera_info_yaml(replace(FLEA3_1280x1024, name=name, _rays={}), path)
    assert load_camera_info_yaml(path).name == name
