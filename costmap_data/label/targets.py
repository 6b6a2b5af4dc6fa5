"""Per-frame training targets from a pose, the rig and the survey's cost raster.

Top-down target: the cost map cut out in front of the vehicle on the :class:`~costmap_data.geometry.topdown.
TopdownGrid` (heading-aligned, bottom-row centre = vehicle), one ``cv2.warpAffine`` of the raster per frame.

Image-plane target: the cost of the ground point that each output pixel sees. The output pixels' viewing rays
are fixed in the camera frame (undistorted once, exactly, through the camera model); per frame they are rotated
into ``map`` and intersected with the ground plane z = 0, i.e. the paper's flat-ground homography
``img_H_map = K [r1 r2 t]`` inverted with the lens distortion handled exactly. One ``cv2.remap`` per frame.
Pixels whose ray does not meet the ground ahead (sky, horizon) are white (1.0) and not *known*.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from costmap_data.geometry.camera import CameraModel
from costmap_data.geometry.homography import img_H_map as homography_img_H_map
from costmap_data.geometry.rig import Rig
from costmap_data.geometry.rotations import invert_se3
from costmap_data.geometry.topdown import TopdownGrid
from costmap_data.label.config import LabelConfig
from costmap_data.track import CostMap

WHITE = 1.0
"""Target value of 'no track' (the paper's white), and of pixels that see no ground."""


@dataclass
class FrameTargets:
    """Targets of one frame. All (H, W) arrays are float32 in [0, 1] or uint8 {0, 1}."""

    topdown: np.ndarray
    topdown_known: np.ndarray
    imageplane: np.ndarray
    imageplane_known: np.ndarray
    img_H_map: np.ndarray
    """(3, 3) map ground (X, Y, 1) -> network-input pixels (u, v, 1), undistorted pinhole."""
    img_H_base: np.ndarray
    """(3, 3) base_link ground (x, y, 1) -> network-input pixels (u, v, 1), undistorted pinhole."""


def raster_affine(costmap: CostMap) -> np.ndarray:
    """(2, 3) affine taking map (x, y) metres to raster (col, row) pixel coordinates, cell centres at integers.

    Cell (row i, col j) of ``channel0`` covers x in [xmin + j/ppm, xmin + (j+1)/ppm), likewise y with rows.
    """
    ppm = float(costmap.pixels_per_meter)
    xmin, ymin = float(costmap.x_bounds[0]), float(costmap.y_bounds[0])
    return np.array([[ppm, 0.0, -xmin * ppm - 0.5], [0.0, ppm, -ymin * ppm - 0.5]])


_RAYS: dict[tuple[object, ...], np.ndarray] = {}
"""Pixel rays of output cameras already computed in this process (the same calibration for every chunk a worker
labels; a few entries at most)."""


def _output_rays(camera: CameraModel) -> np.ndarray:
    """``camera.pixel_rays()`` (H, W, 3), computed once per calibration and process (``undistort`` is iterative:
    ~8 ms at 160x128, as much as labelling 15 frames)."""
    key = (camera.width, camera.height, camera.distortion_model, np.asarray(camera.K, np.float64).tobytes(),
           np.asarray(camera.D, np.float64).tobytes())
    rays = _RAYS.get(key)
    if rays is None:
        if len(_RAYS) >= 8:
            _RAYS.clear()
        rays = _RAYS[key] = camera.pixel_rays()
    return rays


class TargetBuilder:
    """Builds :class:`FrameTargets` for poses ``map_T_base``; precomputes everything that is pose-independent."""

    def __init__(self, rig: Rig, costmap: CostMap, config: LabelConfig) -> None:
        self.rig = rig
        self.config = config
        self.costmap = costmap
        # The cost raster, clipped at white. Every warp uses BORDER_CONSTANT WHITE, so everything outside the
        # survey's raster is white; a pixel is *known* when its sample point lies inside the raster (all four
        # bilinear neighbours are raster cells), computed from the sample coordinates themselves.
        self._cost = np.ascontiguousarray(np.clip(costmap.channel0, 0.0, WHITE).astype(np.float32))
        self._raster_max = (float(self._cost.shape[1] - 1), float(self._cost.shape[0] - 1))  # (col, row)
        self._map_to_raster = raster_affine(costmap)
        self.grid = TopdownGrid(config.td_size[0], config.td_size[1], config.td_resolution)
        # Top-down: output pixel (c, r) -> base (x fwd, y left), affine.
        gw, gh, res = self.grid.width, self.grid.height, self.grid.resolution
        # x_fwd = (H - 1 - r) * res, y_left = ((W - 1) / 2 - c) * res
        self._base_from_td = np.array([[0.0, -res, (gh - 1) * res], [-res, 0.0, (gw - 1) / 2 * res]])
        self._base_from_td3 = np.vstack([self._base_from_td, [0.0, 0.0, 1.0]])
        self._map_to_raster3 = np.vstack([self._map_to_raster, [0.0, 0.0, 1.0]])
        cols, rows = np.meshgrid(np.arange(gw, dtype=np.float32), np.arange(gh, dtype=np.float32))
        self._td_pixels = np.ascontiguousarray(np.dstack([cols, rows]))  # (H, W, 2) output (col, row)
        self._td_corners = np.array([[0.0, 0.0], [gw - 1, 0.0], [0.0, gh - 1], [gw - 1, gh - 1]])
        # Image plane: rays of the output pixels in the camera optical frame, (Ho, Wo, 3).
        ow, oh = config.output_size
        self.output_camera: CameraModel = rig.camera.scaled(ow, oh)
        self.input_camera: CameraModel = rig.camera.scaled(*config.input_size)
        self._rays_cam = _output_rays(self.output_camera).reshape(-1, 3).astype(np.float64)
        self._rays32 = np.ascontiguousarray(self._rays_cam.reshape(oh, ow, 3).astype(np.float32))
        self._far = np.full((oh, ow, 2), -1e6, np.float32)  # sample point of unseen pixels (outside the raster)
        self._white = np.full((oh, ow), WHITE, np.float32)
        self._img_H_base: np.ndarray | None = None

    def _known(self, coords: np.ndarray) -> np.ndarray:
        """(H, W) uint8 {0, 1}: raster sample points ``coords`` (H, W, 2) (col, row) float32 whose bilinear
        neighbours all lie in the raster."""
        cmax, rmax = self._raster_max
        return cv2.inRange(coords, (0.0, 0.0), (cmax, rmax)) // 255

    # ------------------------------------------------------------------ top-down
    def topdown(self, map_T_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Top-down target and known mask for one pose: ((H, W) float32, (H, W) uint8)."""
        td, known = self.topdown_batch(np.asarray(map_T_base)[None])
        return td[0], known[0]

    def topdown_batch(self, map_T_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Top-down targets and known masks of (N, 4, 4) poses: ((N, H, W) float32, (N, H, W) uint8)."""
        poses = np.asarray(map_T_base, np.float64).reshape(-1, 4, 4)
        n, size = len(poses), (self.grid.width, self.grid.height)
        out = np.empty((n, self.grid.height, self.grid.width), np.float32)
        known = np.ones(out.shape, np.uint8)
        # output px -> base -> map -> raster px, one (2, 3) affine per pose, composed as raster @ (map @ base)
        yaw = np.arctan2(poses[:, 1, 0], poses[:, 0, 0])
        c, s = np.cos(yaw), np.sin(yaw)
        map_from_base = np.zeros((n, 3, 3))
        map_from_base[:, 0, 0], map_from_base[:, 0, 1], map_from_base[:, 0, 2] = c, -s, poses[:, 0, 3]
        map_from_base[:, 1, 0], map_from_base[:, 1, 1], map_from_base[:, 1, 2] = s, c, poses[:, 1, 3]
        map_from_base[:, 2, 2] = 1.0
        m = (self._map_to_raster3 @ (map_from_base @ self._base_from_td3))[:, :2]
        # The grid maps to a parallelogram: inside the (convex) raster when its corners are, with a margin that
        # covers float32 rounding; otherwise decided per pixel.
        corners = np.einsum("kj,nij->nki", self._td_corners, m[:, :, :2]) + m[:, None, :, 2]  # (N, 4, 2)
        cmax, rmax = self._raster_max
        inside = ((corners.min(axis=(1, 2)) >= 0.01) & (corners[..., 0].max(axis=1) <= cmax - 0.01)
                  & (corners[..., 1].max(axis=1) <= rmax - 0.01))
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        for j in range(n):
            cv2.warpAffine(self._cost, m[j], size, dst=out[j], flags=flags, borderMode=cv2.BORDER_CONSTANT,
                           borderValue=WHITE)
            if not inside[j]:
                src = cv2.transform(self._td_pixels, m[j].astype(np.float32))  # (H, W, 2) raster (col, row)
                known[j] = self._known(src)
        return out, known

    # --------------------------------------------------------------- image plane
    def ground_points(self, map_T_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map ground points seen by the output pixels: ((Ho, Wo, 2) metres, (Ho, Wo) bool seen)."""
        map_T_cam = map_T_base @ self.rig.base_T_camera
        rot, origin = map_T_cam[:3, :3], map_T_cam[:3, 3]
        d = self._rays_cam @ rot.T  # (P, 3) ray directions in map
        dz = d[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -origin[2] / dz
        seen = (dz < -1e-9) & (t > 0) & (t * np.hypot(d[:, 0], d[:, 1]) < self.config.max_ground_range)
        t = np.where(seen, t, 0.0)
        pts = origin[:2] + t[:, None] * d[:, :2]
        ow, oh = self.config.output_size
        return pts.reshape(oh, ow, 2), seen.reshape(oh, ow)

    def imageplane(self, map_T_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image-plane target and known mask for one pose: ((Ho, Wo) float32, (Ho, Wo) uint8)."""
        ip, known = self.imageplane_batch(np.asarray(map_T_base)[None])
        return ip[0], known[0]

    def imageplane_batch(self, map_T_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image-plane targets and known masks of (N, 4, 4) poses: ((N, Ho, Wo) float32, (N, Ho, Wo) uint8).

        Same ground points as :meth:`ground_points`, computed in one ``cv2.transform`` of the fixed rays: for a
        map-frame ray d from the camera centre o, ``(col w, row w, w) = M d`` with w = -d_z > 0 on the ground
        and ``M`` holding o and the raster affine, so the raster coordinates are one division away.
        """
        poses = np.asarray(map_T_base, np.float64).reshape(-1, 4, 4)
        n, (ow, oh) = len(poses), self.config.output_size
        out = np.empty((n, oh, ow), np.float32)
        known = np.empty((n, oh, ow), np.uint8)
        map_T_cam = poses @ self.rig.base_T_camera
        rot, o = map_T_cam[:, :3, :3], map_T_cam[:, :3, 3]
        a = self._map_to_raster
        ppm = a[0, 0]
        scale = np.zeros((n, 3, 3))
        scale[:, 0, 0] = scale[:, 1, 1] = ppm * o[:, 2]
        scale[:, 0, 2], scale[:, 1, 2] = -(ppm * o[:, 0] + a[0, 2]), -(ppm * o[:, 1] + a[1, 2])  # raster under o
        scale[:, 2, 2] = -1.0
        m = (scale @ rot).astype(np.float32)
        # Unit rays: the ground point's horizontal range is o_z sqrt(1 - w^2) / w, below max_ground_range R
        # exactly when w > o_z / sqrt(R^2 + o_z^2) (and nothing is seen from at or below the ground plane).
        r = self.config.max_ground_range
        with np.errstate(divide="ignore", invalid="ignore"):
            w_min = np.where(o[:, 2] > 0, np.maximum(o[:, 2] / np.hypot(r, o[:, 2]), 1e-9), 1e30)
        for j in range(n):
            hom = cv2.transform(self._rays32, m[j])  # (Ho, Wo, 3)
            unseen = cv2.compare(cv2.extractChannel(hom, 2), float(w_min[j]), cv2.CMP_LE)  # type: ignore[call-overload]
            coords = cv2.convertPointsFromHomogeneous(hom.reshape(-1, 1, 3)).reshape(oh, ow, 2)
            cv2.copyTo(self._far, unseen, coords)  # in place: unseen pixels sample nothing
            cv2.remap(self._cost, coords, None, cv2.INTER_LINEAR, dst=out[j], borderMode=cv2.BORDER_CONSTANT,
                      borderValue=WHITE)
            cv2.copyTo(self._white, unseen, out[j])
            known[j] = self._known(coords)  # unseen pixels sit at -1e6: not known
        return out, known

    # ----------------------------------------------------------------- homography
    def homographies(self, map_T_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``img_H_map`` and ``img_H_base`` at the network input size, each (3, 3).

        Kept unnormalised (``K [r1 r2 t]`` with metric t), so the projective w of a ground point is its depth
        along the optical axis: w <= 0 means behind the camera. (Dividing by H[2,2] could flip that sign.)
        """
        h_map, h_base = self.homographies_batch(np.asarray(map_T_base)[None])
        return h_map[0], h_base[0]

    def homographies_batch(self, map_T_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`homographies` of (N, 4, 4) poses at once: ((N, 3, 3) ``img_H_map``, (N, 3, 3) ``img_H_base``)."""
        poses = np.asarray(map_T_base, np.float64).reshape(-1, 4, 4)
        k = np.asarray(self.input_camera.K, np.float64)
        camera_T_map = invert_se3(poses @ self.rig.base_T_camera)
        h_map = k @ camera_T_map[:, :3][:, :, [0, 1, 3]]
        if self._img_H_base is None:
            self._img_H_base = homography_img_H_map(k, invert_se3(self.rig.base_T_camera))
        return h_map, np.broadcast_to(self._img_H_base, (len(poses), 3, 3)).copy()

    def build(self, map_T_base: np.ndarray) -> FrameTargets:
        """All targets of one frame for the pose ``map_T_base`` (4, 4)."""
        td, td_known = self.topdown(map_T_base)
        ip, ip_known = self.imageplane(map_T_base)
        h_map, h_base = self.homographies(map_T_base)
        return FrameTargets(td, td_known, ip, ip_known, h_map, h_base)
