"""The sensor rig: the camera and where the camera, IMU and GPS antenna sit on the vehicle.

All transforms are ``base_T_<sensor>`` 4x4 float64 (maps sensor-frame points into ``base_link``: x forward,
y left, z up, z = 0 on the ground). ``base_T_camera`` is the camera **optical** frame (z forward, x right, y down).

Extrinsics YAML (``rig/extrinsics.yaml``)::

    T_base_camera: {translation: [x, y, z], rotation_rpy: [roll, pitch, yaw]}   # metres, radians
    T_base_imu:    {translation: [...], rotation_rpy: [...]}    # or rotation_quaternion: [x, y, z, w]
    T_base_gps:    [[r11, r12, r13, tx], ..., [0, 0, 0, 1]]     # or a plain 4x4 matrix
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from costmap_data.geometry.camera import CameraModel, FLEA3_1280x1024, load_camera_info_yaml
from costmap_data.geometry.errors import RigError
from costmap_data.geometry.rotations import rot_from_quat, rot_from_rpy, rpy_from_rot, se3
from costmap_data.types import F64

EXTRINSIC_KEYS = ("T_base_camera", "T_base_imu", "T_base_gps")

# base_link <- "camera looking straight ahead" optical frame: optical z = base x, x = -base y, y = -base z.
BASE_R_OPTICAL_LEVEL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

DEFAULT_CAMERA_POSITION = (0.40, 0.0, 0.40)
"""Default camera optical centre in base_link (m): 0.4 m ahead of the reference point, 0.4 m above ground."""
DEFAULT_CAMERA_PITCH = float(np.deg2rad(18.0))
"""Default downward pitch of the camera (rad): horizon at ~row 265 of 1024, track ahead in the lower image."""
DEFAULT_IMU_POSITION = (0.0, 0.0, 0.15)
DEFAULT_GPS_POSITION = (-0.10, 0.0, 0.45)


def camera_mount(position: tuple[float, float, float], pitch: float, yaw: float = 0.0, roll: float = 0.0) -> F64:
    """``base_T_camera`` (optical frame) for a camera at ``position`` (base_link, m) tilted down by ``pitch``.

    ``roll``, ``pitch``, ``yaw`` (rad) rotate the camera body (x forward) about base_link axes as intrinsic
    Z-Y-X; positive pitch looks down (REP-103).
    """
    return se3(rot_from_rpy([roll, pitch, yaw]) @ BASE_R_OPTICAL_LEVEL, np.asarray(position, dtype=np.float64))


@dataclass
class Rig:
    """Camera model plus ``base_T_camera`` (optical), ``base_T_imu`` and ``base_T_gps`` (4x4 each)."""

    camera: CameraModel
    base_T_camera: F64
    base_T_imu: F64 = field(default_factory=lambda: np.eye(4))
    base_T_gps: F64 = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        for key in ("base_T_camera", "base_T_imu", "base_T_gps"):
            setattr(self, key, _check_transform(np.asarray(getattr(self, key), dtype=np.float64), key, None))

    def validate(self, path: Path | str | None = None) -> None:
        """Raise :class:`RigError` if the camera is at or under the ground or sees no ground at all."""
        T = self.base_T_camera
        height = T[2, 3]
        if height <= 0:
            raise RigError(
                f"T_base_camera puts the camera at z = {height:.3f} m, at or under the ground "
                "(base_link z = 0 is the ground plane)", path=path,
                hint="give the camera's height above the ground as a positive z translation",
            )
        # the lowest rays of the image must reach the ground (point down in base_link)
        cam = self.camera
        bottom_px = np.column_stack([np.linspace(0, cam.width - 1, 33), np.full(33, cam.height - 1.0)])
        bottom, ok = cam.unproject(bottom_px)
        down = (T[:3, :3] @ bottom[ok].T)[2]
        if not np.any(down < -1e-6):
            axis = T[:3, 2]
            raise RigError(
                f"T_base_camera looks away from the ground: no pixel of the image's bottom row sees the "
                f"ground (optical axis in base_link = {np.round(axis, 3).tolist()})", path=path,
                hint="the optical frame is z forward, x right, y down; pitch the camera down (positive pitch)",
            )

    def camera_T_base(self) -> F64:
        """``camera_T_base`` (4, 4): base_link points into the optical frame."""
        from costmap_data.geometry.rotations import invert_se3

        return invert_se3(self.base_T_camera)

    def scaled(self, width: int, height: int) -> Rig:
        """The same rig with the camera scaled to ``width`` x ``height`` pixels."""
        return Rig(self.camera.scaled(width, height), self.base_T_camera.copy(), self.base_T_imu.copy(),
                   self.base_T_gps.copy())


def default_rig(camera: CameraModel | None = None) -> Rig:
    """The built-in rig: Flea3 1280x1024 at the front, pitched down 18 deg; IMU near base_link; GPS on top."""
    return Rig(
        camera=camera if camera is not None else FLEA3_1280x1024,
        base_T_camera=camera_mount(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_PITCH),
        base_T_imu=se3(np.eye(3), DEFAULT_IMU_POSITION),
        base_T_gps=se3(np.eye(3), DEFAULT_GPS_POSITION),
    )


def _check_transform(T: F64, key: str, path: Path | None) -> F64:
    if T.shape != (4, 4):
        raise RigError(f"{key} must be a 4x4 matrix, got shape {T.shape}", path=path)
    if not np.all(np.isfinite(T)):
        raise RigError(f"{key} holds non-finite values", path=path)
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        raise RigError(f"{key}: last row must be [0, 0, 0, 1], got {T[3].tolist()}", path=path)
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise RigError(f"{key}: the 3x3 block is not a rotation (orthonormal, det +1)", path=path)
    return T.copy()


def _parse_transform(value: Any, key: str, path: Path | None) -> F64:
    if isinstance(value, dict):
        unknown = set(value) - {"translation", "rotation_rpy", "rotation_quaternion", "matrix"}
        if unknown:
            raise RigError(f"{key}: unknown keys {sorted(unknown)}", path=path,
                           hint="use translation + rotation_rpy (or rotation_quaternion), or matrix")
        if "matrix" in value:
            return _parse_transform(value["matrix"], key, path)
        try:
            t = np.asarray(value.get("translation", [0.0, 0.0, 0.0]), dtype=np.float64)
            if "rotation_rpy" in value and "rotation_quaternion" in value:
                raise RigError(f"{key}: give rotation_rpy or rotation_quaternion, not both", path=path)
            if "rotation_quaternion" in value:
                q = np.asarray(value["rotation_quaternion"], dtype=np.float64)
                if q.shape != (4,):
                    raise RigError(f"{key}.rotation_quaternion must be [x, y, z, w], got {q.tolist()}", path=path)
                if not np.linalg.norm(q) > 0:
                    raise RigError(f"{key}.rotation_quaternion {q.tolist()} has zero length: give a unit quaternion "
                                   "[x, y, z, w], e.g. [0, 0, 0, 1] for no rotation", path=path)
                R = rot_from_quat(q)
            else:
                rpy = np.asarray(value.get("rotation_rpy", [0.0, 0.0, 0.0]), dtype=np.float64)
                if rpy.shape != (3,):
                    raise RigError(f"{key}.rotation_rpy must be [roll, pitch, yaw], got {rpy.tolist()}", path=path)
                R = rot_from_rpy(rpy)
        except (TypeError, ValueError) as err:
            raise RigError(f"{key}: values must be numbers: {err}", path=path) from err
        if t.shape != (3,):
            raise RigError(f"{key}.translation must be [x, y, z], got {t.tolist()}", path=path)
        return _check_transform(se3(R, t), key, path)
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise RigError(f"{key} must be a 4x4 matrix or a translation/rotation mapping: {err}", path=path) from err
    if T.shape == (16,):
        T = T.reshape(4, 4)
    return _check_transform(T, key, path)


def load_extrinsics(path: Path | str) -> dict[str, F64]:
    """Read an extrinsics YAML into ``{"T_base_camera": (4,4), "T_base_imu": (4,4), "T_base_gps": (4,4)}``.

    ``T_base_camera`` is required; the IMU and GPS default to identity. Raises :class:`RigError`.
    """
    path = Path(path)
    if not path.is_file():
        raise RigError("extrinsics file not found", path=path,
                       hint="pass a YAML with T_base_camera (e.g. OUT/rig/extrinsics.yaml from synth)")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise RigError(f"cannot parse extrinsics YAML: {err}", path=path) from err
    if not isinstance(data, dict):
        raise RigError("extrinsics YAML must be a mapping with T_base_camera, T_base_imu, T_base_gps", path=path)
    if "T_base_camera" not in data:
        raise RigError("extrinsics field 'T_base_camera' is missing", path=path,
                       hint="give {translation: [x, y, z], rotation_rpy: [r, p, y]} of the optical frame")
    out: dict[str, F64] = {}
    for key in EXTRINSIC_KEYS:
        out[key] = _parse_transform(data[key], key, path) if key in data else np.eye(4)
    return out


def load_rig(camera_yaml: Path | str, extrinsics_yaml: Path | str) -> Rig:
    """Load the camera_info YAML and the extrinsics YAML into a validated :class:`Rig`."""
    camera = load_camera_info_yaml(camera_yaml)
    ext = load_extrinsics(extrinsics_yaml)
    rig = Rig(camera=camera, base_T_camera=ext["T_base_camera"], base_T_imu=ext["T_base_imu"],
              base_T_gps=ext["T_base_gps"])
    rig.validate(path=extrinsics_yaml)
    return rig


def _transform_yaml(T: F64) -> dict[str, list[float]]:
    return {"translation": [float(v) for v in T[:3, 3]],
            "rotation_rpy": [float(v) for v in rpy_from_rot(T[:3, :3])]}


def extrinsics_yaml_text(rig: Rig) -> str:
    """The extrinsics YAML text of ``rig`` (translation + rotation_rpy per sensor)."""
    doc = {
        "T_base_camera": _transform_yaml(rig.base_T_camera),
        "T_base_imu": _transform_yaml(rig.base_T_imu),
        "T_base_gps": _transform_yaml(rig.base_T_gps),
    }
    header = (
        "# base_link <- sensor transforms (REP-103: x forward, y left, z up; z = 0 on the ground).\n"
        "# T_base_camera is the camera OPTICAL frame (z forward, x right, y down). Metres, radians,\n"
        "# rotation_rpy = intrinsic Z-Y-X: R = Rz(yaw) Ry(pitch) Rx(roll).\n"
    )
    return header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def save_extrinsics(rig: Rig, path: Path | str) -> None:
    """Write ``rig``'s extrinsics YAML atomically."""
    from costmap_data.io import atomic_write_text

    atomic_write_text(Path(path), extrinsics_yaml_text(rig))
