"""The ground-plane homography of the paper and exact (distorted) projection of ground points.

The ground is the plane z = 0 of ``map`` (or of ``base_link``, whose z = 0 is the ground). With the extrinsic
matrix ``camera_T_map = [R | t]`` and intrinsics ``K``, ``img_H_map = K [r1 r2 t]`` maps ``(X, Y, 1)`` to
homogeneous pixels of the **undistorted** image; the sign of the third coordinate is the point's depth, so a
ground point behind the camera has ``w <= 0`` and is not visible. Lens distortion is not a homography: use
:func:`project_ground` / :func:`pixel_ground_points` for exact pixels of the real (distorted) image.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from costmap_data.geometry.camera import CameraModel
from costmap_data.geometry.errors import GeometryError
from costmap_data.geometry.rotations import invert_se3
from costmap_data.types import F64


def _T(a: ArrayLike, name: str) -> F64:
    T = np.asarray(a, dtype=np.float64)
    if T.shape != (4, 4):
        raise GeometryError(f"{name} must be a 4x4 transform, got shape {T.shape}")
    return T


def img_H_map(K: ArrayLike, camera_T_map: ArrayLike) -> F64:
    """``img_H_map`` (3, 3) = ``K @ [r1 r2 t]`` of ``camera_T_map`` (4, 4): map ground (X, Y, 1) -> pixels."""
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise GeometryError(f"K must be 3x3, got shape {K.shape}")
    T = _T(camera_T_map, "camera_T_map")
    return K @ T[:3][:, [0, 1, 3]]


def img_H_base(K: ArrayLike, camera_T_base: ArrayLike) -> F64:
    """``img_H_base`` (3, 3) = ``K @ [r1 r2 t]`` of ``camera_T_base``: base_link ground (x, y, 1) -> pixels."""
    return img_H_map(K, camera_T_base)


def apply_homography(H: ArrayLike, points: ArrayLike) -> tuple[F64, NDArray[np.bool_]]:
    """Pixels ``(N, 2)`` of plane points ``(N, 2)`` through ``H`` (3, 3); valid where ``w > 0`` (NaN otherwise)."""
    H = np.asarray(H, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    hom = p[..., :2] @ H[:, :2].T + H[:, 2]
    valid = hom[..., 2] > 1e-12
    w = np.where(valid, hom[..., 2], 1.0)
    uv = hom[..., :2] / w[..., None]
    uv[~valid] = np.nan
    return uv, valid


def camera_T_map_of(map_T_base: ArrayLike, base_T_camera: ArrayLike) -> F64:
    """``camera_T_map`` (4, 4) of a vehicle pose ``map_T_base`` and the rig's ``base_T_camera``."""
    return invert_se3(_T(map_T_base, "map_T_base") @ _T(base_T_camera, "base_T_camera"))


def project_ground(
    camera: CameraModel, camera_T_map: ArrayLike, points_map: ArrayLike
) -> tuple[F64, NDArray[np.bool_]]:
    """Exact pixels (distortion included) of map points ``(N, 2)`` (z = 0) or ``(N, 3)``.

    Returns ``uv`` ``(N, 2)`` and ``valid`` ``(N,)`` (in front of the camera; NaN pixels otherwise).
    """
    T = _T(camera_T_map, "camera_T_map")
    p = np.asarray(points_map, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise GeometryError(f"points_map must have shape (N, 2) or (N, 3), got {p.shape}")
    if p.shape[1] == 2:
        p = np.hstack([p, np.zeros((len(p), 1))])
    pc = p @ T[:3, :3].T + T[:3, 3]
    return camera.project(pc)


def pixel_ground_points(
    camera: CameraModel, camera_T_map: ArrayLike, width: int | None = None, height: int | None = None,
    max_range: float | None = None,
) -> F64:
    """Map ground points ``(H, W, 2)`` seen by each pixel centre of an image of ``width`` x ``height``.

    Rays go through the exact camera model (scaled to the image size, see ``CameraModel.scaled``) and meet the
    plane z = 0 of ``map``. Pixels whose ray does not reach the ground in front of the camera (sky, above the
    horizon) or, with ``max_range`` (m), reaches it farther than that from the camera, are NaN.
    """
    T = _T(camera_T_map, "camera_T_map")
    rays = camera.pixel_rays(width, height)  # (H, W, 3) optical frame
    map_T_camera = invert_se3(T)
    d = rays @ map_T_camera[:3, :3].T  # (H, W, 3) in map
    c = map_T_camera[:3, 3]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = -c[2] / d[..., 2]
        ok = np.isfinite(s) & (s > 0)
        if max_range is not None:
            ok &= s <= max_range
    s = np.where(ok, s, np.nan)
    return c[:2] + s[..., None] * d[..., :2]
