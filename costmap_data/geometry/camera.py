"""The pinhole camera with ROS ``plumb_bob`` distortion, and ROS camera_info YAML files.

Frames and pixels (docs/ARCHITECTURE.md): points are in the camera **optical** frame (z forward, x right, y down),
metres; pixels are OpenCV ``(u, v)`` = (column, row) with the origin at the centre of the top-left pixel.
Distortion is applied exactly as OpenCV / ROS do (``k1, k2, p1, p2, k3``), and inverted exactly (Newton's method
to 1e-12 in normalised coordinates), never approximated away.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from costmap_data.geometry.errors import CameraFileError, GeometryError
from costmap_data.types import F64

PLUMB_BOB = "plumb_bob"
SUPPORTED_MODELS = (PLUMB_BOB,)
_NEWTON_TOL = 1e-12
_NEWTON_ITERS = 30


def _readonly(a: ArrayLike, shape: tuple[int, ...]) -> F64:
    arr = np.array(a, dtype=np.float64).reshape(shape)
    arr.setflags(write=False)
    return arr


@dataclass
class CameraModel:
    """A calibrated camera: image size, intrinsics ``K`` (3, 3) in pixels and plumb_bob ``D`` (5,).

    ``R`` (3, 3) and ``P`` (3, 4) are the rectification and projection matrices of the camera_info file; they
    are kept for writing the file back and are not used for projection. Arrays are read-only: per-pixel rays
    are cached on the instance, so derive a new camera (``scaled``, ``dataclasses.replace``) instead of editing.
    """

    width: int
    height: int
    K: F64
    D: F64
    distortion_model: str = PLUMB_BOB
    name: str = "camera"
    R: F64 | None = None
    P: F64 | None = None
    _rays: dict[tuple[int, int], F64] = field(default_factory=dict, repr=False, compare=False)
    _max_radius: float = field(default=float("inf"), init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.distortion_model not in SUPPORTED_MODELS:
            raise GeometryError(
                f"distortion model {self.distortion_model!r} is not supported; use one of {SUPPORTED_MODELS}"
            )
        self.width, self.height = int(self.width), int(self.height)
        if self.width <= 0 or self.height <= 0:
            raise GeometryError(f"image size must be positive, got {self.width}x{self.height}")
        self.K = _readonly(self.K, (3, 3))
        d = np.zeros(5)
        given = np.asarray(self.D, dtype=np.float64).ravel()
        if given.size > 5:
            raise GeometryError(f"plumb_bob takes at most 5 coefficients (k1 k2 p1 p2 k3), got {given.size}")
        d[: given.size] = given
        self.D = _readonly(d, (5,))
        self.R = _readonly(np.eye(3) if self.R is None else self.R, (3, 3))
        if self.P is None:
            self.P = np.hstack([self.K, np.zeros((3, 1))])
        self.P = _readonly(self.P, (3, 4))
        if not (self.K[0, 0] > 0 and self.K[1, 1] > 0):
            raise GeometryError(f"focal lengths must be positive, got fx={self.K[0, 0]}, fy={self.K[1, 1]}")
        self._max_radius = self._monotonic_radius()

    # -- intrinsics -------------------------------------------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self.width, self.height

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera for an image resized to ``width`` x ``height`` (docs/ARCHITECTURE.md convention).

        ``fx *= sx``, ``cx = (cx + 0.5) * sx - 0.5`` (and likewise in y), so a pixel centre of the resized
        image sees the same ray as the matching point of the full image. Distortion is unchanged (it acts on
        normalised coordinates).
        """
        sx, sy = width / self.width, height / self.height
        S = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
        assert self.P is not None and self.R is not None  # set in __post_init__
        return CameraModel(
            width=width, height=height, K=S @ self.K, D=self.D.copy(), distortion_model=self.distortion_model,
            name=self.name, R=self.R.copy(), P=S @ self.P,
        )

    # -- distortion ---------------------------------------------------------------------------------------------
    def distort(self, xy: ArrayLike) -> F64:
        """Distorted normalised coordinates ``(..., 2)`` of ideal normalised coordinates ``(..., 2)``."""
        xy = np.asarray(xy, dtype=np.float64)
        k1, k2, p1, p2, k3 = self.D
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def max_radius(self) -> float:
        """Largest ideal radius ``r`` (normalised) up to which ``project`` is valid (see ``_monotonic_radius``)."""
        return self._max_radius

    def _monotonic_radius(self) -> float:
        """Largest ideal radius ``r`` (normalised) up to which radial distortion ``r * radial(r)`` increases.

        Beyond it plumb_bob folds back and far-off-axis points would land inside the image, so ``project``
        marks them invalid. ``inf`` when the polynomial is monotonic for all ``r`` (e.g. the Flea3 calibration).
        """
        k1, k2, k3 = float(self.D[0]), float(self.D[1]), float(self.D[4])
        # d/dr [r (1 + k1 r^2 + k2 r^4 + k3 r^6)] = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 with s = r^2
        roots = np.roots([7 * k3, 5 * k2, 3 * k1, 1.0]) if (k1 or k2 or k3) else np.array([])
        pos = [r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0]
        return float(np.sqrt(min(pos))) if pos else float("inf")

    def undistort(self, xy_d: ArrayLike) -> tuple[F64, NDArray[np.bool_]]:
        """Ideal normalised coordinates ``(..., 2)`` of distorted ones, by Newton's method; and a converged mask."""
        xy_d = np.asarray(xy_d, dtype=np.float64)
        k1, k2, p1, p2, k3 = self.D
        x, y = xy_d[..., 0].copy(), xy_d[..., 1].copy()
        xd, yd = xy_d[..., 0], xy_d[..., 1]
        for _ in range(_NEWTON_ITERS):
            r2 = x * x + y * y
            radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
            drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
            fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
            fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
            # Jacobian of the distortion map
            j11 = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
            j12 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
            j21 = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
            j22 = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
            det = j11 * j22 - j12 * j21
            det = np.where(np.abs(det) < 1e-15, 1e-15, det)
            dx = (j22 * fx - j12 * fy) / det
            dy = (j11 * fy - j21 * fx) / det
            x -= dx
            y -= dy
            if max(float(np.max(np.abs(dx), initial=0.0)), float(np.max(np.abs(dy), initial=0.0))) < _NEWTON_TOL:
                break
        out = np.stack([x, y], axis=-1)
        resid = np.abs(self.distort(out) - xy_d).max(axis=-1)
        ok = (resid < 1e-9) & (np.hypot(x, y) <= self.max_radius())
        return out, ok

    # -- projection ---------------------------------------------------------------------------------------------
    def project(self, points_cam: ArrayLike) -> tuple[F64, NDArray[np.bool_]]:
        """Pixels of points in the optical frame.

        ``points_cam``: ``(N, 3)`` metres (any leading shape ``(..., 3)`` works). Returns ``uv`` ``(N, 2)`` px and
        ``valid`` ``(N,)``: in front of the camera (z > 0) and inside the monotonic range of the distortion.
        Invalid points get NaN pixels. ``valid`` does not test whether ``uv`` falls inside the image
        (use :meth:`in_image`). Equal to ``cv2.projectPoints`` for valid points.
        """
        p = np.asarray(points_cam, dtype=np.float64)
        if p.ndim == 0 or p.shape[-1] != 3:
            raise GeometryError(f"points_cam must have shape (N, 3), got {p.shape}")
        z = p[..., 2]
        valid = z > 1e-9
        zs = np.where(valid, z, 1.0)
        xy = p[..., :2] / zs[..., None]
        valid &= np.hypot(xy[..., 0], xy[..., 1]) <= self.max_radius()
        d = self.distort(xy)
        K = self.K
        u = K[0, 0] * d[..., 0] + K[0, 1] * d[..., 1] + K[0, 2]
        v = K[1, 1] * d[..., 1] + K[1, 2]
        uv = np.stack([u, v], axis=-1)
        uv[~valid] = np.nan
        return uv, valid

    def in_image(self, uv: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether pixels ``(..., 2)`` lie within the image (pixel centres span [-0.5, size - 0.5])."""
        uv = np.asarray(uv, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return (
                (uv[..., 0] >= -0.5 - margin) & (uv[..., 0] <= self.width - 0.5 + margin)
                & (uv[..., 1] >= -0.5 - margin) & (uv[..., 1] <= self.height - 0.5 + margin)
            )

    def unproject(self, uv: ArrayLike) -> tuple[F64, NDArray[np.bool_]]:
        """Unit ray directions ``(..., 3)`` in the optical frame through pixels ``(..., 2)``; and a valid mask."""
        uv = np.asarray(uv, dtype=np.float64)
        K = self.K
        yd = (uv[..., 1] - K[1, 2]) / K[1, 1]
        xd = (uv[..., 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
        xy, ok = self.undistort(np.stack([xd, yd], axis=-1))
        rays = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
        rays[~ok] = np.nan
        return rays, ok

    def pixel_rays(self, width: int | None = None, height: int | None = None) -> F64:
        """Unit rays ``(H, W, 3)`` (optical frame) through every pixel centre; NaN where undistortion fails.

        With ``width``/``height`` the rays are those of the camera scaled to that image size (same convention as
        :meth:`scaled`). Computed once per size and cached on this instance (read-only array).
        """
        w = self.width if width is None else int(width)
        h = self.height if height is None else int(height)
        key = (w, h)
        if key not in self._rays:
            cam = self if key == self.size else self.scaled(w, h)
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            rays, _ok = cam.unproject(np.stack([u, v], axis=-1))
            rays.setflags(write=False)
            self._rays[key] = rays
        return self._rays[key]


# -- ROS camera_info YAML -----------------------------------------------------------------------------------------
def _field(data: dict[str, Any], key: str, path: Path) -> Any:
    if key not in data:
        raise CameraFileError(
            f"camera_info field {key!r} is missing", path=path,
            hint="write the calibration as ROS camera_calibration does (image_width, image_height, camera_matrix, "
            "distortion_model, distortion_coefficients)",
        )
    return data[key]


def _matrix(data: dict[str, Any], key: str, rows: int, cols: int, path: Path, required: bool = True) -> F64 | None:
    if key not in data and not required:
        return None
    block = _field(data, key, path)
    if not isinstance(block, dict) or "data" not in block:
        raise CameraFileError(f"{key} must be a mapping with rows, cols and data", path=path)
    values = block["data"]
    try:
        arr = np.asarray(values, dtype=np.float64).ravel()
    except (TypeError, ValueError) as err:
        raise CameraFileError(f"{key}.data must be a list of numbers: {err}", path=path) from err
    r, c = block.get("rows", rows), block.get("cols", cols)
    if (r, c) != (rows, cols) or arr.size != rows * cols:
        raise CameraFileError(
            f"{key} must be {rows}x{cols} ({rows * cols} values); found rows={r}, cols={c} "
            f"with {arr.size} values", path=path,
        )
    if not np.all(np.isfinite(arr)):
        raise CameraFileError(f"{key} holds non-finite values", path=path)
    return arr.reshape(rows, cols)


def load_camera_info_yaml(path: Path | str) -> CameraModel:
    """Read a ROS camera_info YAML (as ``camera_calibration_parsers`` writes it) into a :class:`CameraModel`.

    Raises :class:`CameraFileError` naming the file and field for a missing field, a wrong matrix size, an
    unsupported distortion model, non-positive focal lengths or a principal point outside the image.
    """
    path = Path(path)
    if not path.is_file():
        raise CameraFileError("camera calibration file not found", path=path,
                              hint="pass a ROS camera_info YAML, e.g. OUT/rig/camera.yaml from synth")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise CameraFileError(f"cannot parse camera YAML: {err}", path=path) from err
    if not isinstance(data, dict):
        raise CameraFileError("camera YAML must be a mapping (ROS camera_info format)", path=path)
    width, height = _field(data, "image_width", path), _field(data, "image_height", path)
    if not (isinstance(width, int) and isinstance(height, int) and width > 0 and height > 0):
        raise CameraFileError(f"image_width/image_height must be positive integers, got {width!r}x{height!r}",
                              path=path)
    K = _matrix(data, "camera_matrix", 3, 3, path)
    assert K is not None
    model = str(data.get("distortion_model", PLUMB_BOB))
    if model not in SUPPORTED_MODELS:
        raise CameraFileError(f"distortion_model {model!r} is not supported", path=path,
                              hint=f"supported: {', '.join(SUPPORTED_MODELS)}")
    dblock = _field(data, "distortion_coefficients", path)
    if not isinstance(dblock, dict) or "data" not in dblock:
        raise CameraFileError("distortion_coefficients must be a mapping with rows, cols and data", path=path)
    try:
        D = np.asarray(dblock["data"] or [], dtype=np.float64).ravel()
    except (TypeError, ValueError) as err:
        raise CameraFileError(f"distortion_coefficients.data must be numbers: {err}", path=path) from err
    if D.size not in (0, 4, 5):
        raise CameraFileError(f"plumb_bob needs 5 distortion coefficients (k1 k2 p1 p2 k3), found {D.size}",
                              path=path)
    if not np.all(np.isfinite(D)):
        raise CameraFileError("distortion_coefficients hold non-finite values", path=path)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise CameraFileError(f"focal lengths must be positive, found fx={K[0, 0]}, fy={K[1, 1]}", path=path)
    if K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1 or K[1, 0] != 0:
        raise CameraFileError(f"camera_matrix is not an upper-triangular intrinsics matrix: {K.tolist()}",
                              path=path)
    if not (0 <= K[0, 2] < width and 0 <= K[1, 2] < height):
        raise CameraFileError(
            f"principal point ({K[0, 2]:.1f}, {K[1, 2]:.1f}) lies outside the {width}x{height} image",
            path=path, hint="check image_width/image_height against the calibration",
        )
    R = _matrix(data, "rectification_matrix", 3, 3, path, required=False)
    P = _matrix(data, "projection_matrix", 3, 4, path, required=False)
    return CameraModel(width=width, height=height, K=K, D=D, distortion_model=model,
                       name=str(data.get("camera_name", "camera")), R=R, P=P)


def _yaml_matrix(name: str, arr: F64) -> str:
    rows, cols = (1, arr.size) if arr.ndim == 1 else arr.shape
    values = ", ".join(repr(float(v)) for v in arr.ravel())
    return f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{values}]\n"


def _yaml_scalar(text: str) -> str:
    """``text`` as a YAML scalar that reads back as the same string (plain when that is safe, as ROS writes it)."""
    dumped = yaml.safe_dump(str(text), default_flow_style=True, width=10_000).strip()
    return dumped[: -len("...")].strip() if dumped.endswith("...") else dumped


def camera_info_yaml_text(camera: CameraModel) -> str:
    """The ROS camera_info YAML text of ``camera`` (the layout camera_calibration_parsers writes)."""
    assert camera.R is not None and camera.P is not None
    return (
        f"image_width: {camera.width}\nimage_height: {camera.height}\ncamera_name: {_yaml_scalar(camera.name)}\n"
        + _yaml_matrix("camera_matrix", camera.K)
        + f"distortion_model: {camera.distortion_model}\n"
        + _yaml_matrix("distortion_coefficients", camera.D)
        + _yaml_matrix("rectification_matrix", camera.R)
        + _yaml_matrix("projection_matrix", camera.P)
    )


def save_camera_info_yaml(camera: CameraModel, path: Path | str) -> None:
    """Write ``camera`` as a ROS camera_info YAML, atomically (floats written exactly, so it round-trips)."""
    from costmap_data.io import atomic_write_text

    atomic_write_text(Path(path), camera_info_yaml_text(camera))


FLEA3_1280x1024 = CameraModel(
    width=1280,
    height=1024,
    K=np.array([[817.5407824512795, 0.0, 621.2921026865581], [0.0, 821.052045507326, 532.5863503315023],
                [0.0, 0.0, 1.0]]),
    D=np.array([-0.21164792680999517, 0.07450723755795918, 6.170763931583324e-06, 0.0001256454560449464, 0.0]),
    distortion_model=PLUMB_BOB,
    name="flea3_00b09d0100c6fd73",
)
"""The Point Grey Flea3 of AutoRally (``autorally_util/config/camera_calibration_GUID.yaml``), 1280x1024."""
