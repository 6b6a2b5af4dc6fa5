"""Rig: default mount, extrinsics YAML round trip, validation of impossible mounts."""

from pathlib import Path

import numpy as np
import pytest

from costmap_data.errors import InputFileError, LabelError
from costmap_data.geometry.camera import FLEA3_1280x1024, save_camera_info_yaml
from costmap_data.geometry.errors import RigError
from costmap_data.geometry.rig import (
    Rig,
    camera_mount,
    default_rig,
    load_extrinsics,
    load_rig,
    save_extrinsics,
)
from costmap_data.geometry.rotations import rot_from_rpy, se3


def test_default_rig_sees_track_ahead_and_horizon_in_upper_third() -> None:
    rig = default_rig()
    rig.validate()
    T = rig.base_T_camera
    assert T[2, 3] > 0.2 and T[0, 3] > 0.2  # above the ground, ahead of base_link
    # optical axis points forward and down
    axis = T[:3, 2]
    assert axis[0] > 0.9 and axis[2] < -0.1
    # optical x points to the vehicle's right (-y), optical y down-ish
    assert T[1, 0] == pytest.approx(-1.0)
    rays = rig.camera.pixel_rays()[:, 640]  # centre column
    down = (T[:3, :3] @ rays.T)[2]
    horizon_row = int(np.argmax(down < 0))
    assert 0 < horizon_row < 1024 / 3
    # the bottom row sees the ground within a couple of metres of the car
    d = T[:3, :3] @ rays[-1]
    ground = T[:3, 3] + d * (-T[2, 3] / d[2])
    assert 0.4 < ground[0] < 2.0


def test_extrinsics_round_trip(tmp_path: Path) -> None:
    rig = default_rig()
    path = tmp_path / "extrinsics.yaml"
    save_extrinsics(rig, path)
    ext = load_extrinsics(path)
    np.testing.assert_allclose(ext["T_base_camera"], rig.base_T_camera, atol=1e-14)
    np.testing.assert_allclose(ext["T_base_gps"], rig.base_T_gps, atol=1e-14)
    cam_path = tmp_path / "camera.yaml"
    save_camera_info_yaml(rig.camera, cam_path)
    again = load_rig(cam_path, path)
    np.testing.assert_allclose(again.base_T_imu, rig.base_T_imu, atol=1e-14)
    np.testing.assert_array_equal(again.camera.K, rig.camera.K)


def test_extrinsics_accept_matrix_and_quaternion(tmp_path: Path) -> None:
    T = camera_mount((0.3, 0.05, 0.5), 0.25)
    from costmap_data.geometry.rotations import quat_from_rot

    q = quat_from_rot(T[:3, :3]).tolist()
    path = tmp_path / "e.yaml"
    path.write_text(
        f"T_base_camera: {T.tolist()}\n"
        f"T_base_imu: {{translation: [0, 0, 0.1], rotation_quaternion: {q}}}\n"
    )
    ext = load_extrinsics(path)
    np.testing.assert_allclose(ext["T_base_camera"], T, atol=1e-15)
    np.testing.assert_allclose(ext["T_base_imu"][:3, :3], T[:3, :3], atol=1e-12)
    np.testing.assert_allclose(ext["T_base_gps"], np.eye(4))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("T_base_imu: {translation: [0, 0, 0]}\n", "T_base_camera' is missing"),
        ("T_base_camera: {translation: [0, 0], rotation_rpy: [0, 0, 0]}\n", r"translation must be \[x, y, z\]"),
        ("T_base_camera: [[1, 0, 0], [0, 1, 0]]\n", "4x4"),
        ("T_base_camera: {translation: [0, 0, 1], rotaton_rpy: [0, 0, 0]}\n", "unknown keys"),
        ("T_base_camera: [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n", "not a rotation"),
    ],
)
def test_bad_extrinsics(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "e.yaml"
    path.write_text(text)
    with pytest.raises(RigError, match=match) as info:
        load_extrinsics(path)
    assert isinstance(info.value, InputFileError) and not isinstance(info.value, LabelError)
    assert info.value.exit_code == 5 and str(path) in str(info.value)


def test_camera_under_ground_or_looking_up_is_rejected(tmp_path: Path) -> None:
    under = Rig(FLEA3_1280x1024, camera_mount((0.4, 0.0, -0.1), 0.3))
    with pytest.raises(RigError, match="under the ground"):
        under.validate()
    up = Rig(FLEA3_1280x1024, camera_mount((0.4, 0.0, 0.4), -1.2))  # pitched 69 deg up
    with pytest.raises(RigError, match="looks away from the ground"):
        up.validate()
    # through the files: load_rig validates
    cam_path = tmp_path / "camera.yaml"
    save_camera_info_yaml(FLEA3_1280x1024, cam_path)
    ext = tmp_path / "e.yaml"
    ext.write_text("T_base_camera: {translation: [0.4, 0, -0.2], rotation_rpy: [-1.88, 0, -1.5708]}\n")
    with pytest.raises(RigError, match="under the ground"):
        load_rig(cam_path, ext)


def test_camera_mount_pitch_is_rep103() -> None:
    # positive pitch tilts the optical axis down: R = Ry(pitch) @ level
    T = camera_mount((0, 0, 1), 0.5)
    np.testing.assert_allclose(T[:3, 2], rot_from_rpy([0, 0.5, 0])[:, 0], atol=1e-15)
    np.testing.assert_allclose(se3(np.eye(3), [0, 0, 1])[:3, 3], T[:3, 3])
