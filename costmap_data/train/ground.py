"""The ground warp of the geometric top-down network: where each top-down cell lies in the camera image.

The paper's top-down network learns the camera-to-ground mapping inside its convolutions, so what it learns is
tied to the track shapes it was trained on. The geometric variant (``TrainConfig.ground_warp``, not in the paper)
computes it instead: the stem's image features are resampled onto the vehicle-centric top-down grid
(:class:`~costmap_data.geometry.topdown.TopdownGrid`) through the labels' own calibration, the flat-ground model
the targets are built with, and the dilated convolutions then work in top-down space, where a track edge looks the
same wherever the track bends.

For native top-down cell ``(R, C)`` (the grid over 4, the network's own output resolution) the cell centre is the
centre of fine pixels ``4R .. 4R+3`` x ``4C .. 4C+3``, i.e. fine ``(4R + 1.5, 4C + 1.5)``, the point that bilinear
upsampling with ``align_corners=False`` puts there. Its base_link ground point ``(x, y, 0)`` goes through
``camera_T_base`` and the plumb-bob model (``CameraModel.project``, equal to OpenCV's) to image pixels ``(u, v)``
at the size ``K`` refers to, then to ``grid_sample``'s normalised coordinates with ``align_corners=False``:
``((u + 0.5) / W) * 2 - 1``, independent of the feature map's size. A cell is *seen* when its point lies in front
of the camera (depth > 0.05 m) and inside the image; unseen cells sample zeros and are flagged in a channel.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from costmap_data.errors import ConfigError
from costmap_data.geometry.rotations import invert_se3

if TYPE_CHECKING:
    from costmap_data.geometry.camera import CameraModel
    from costmap_data.label.dataset import LabeledAttrs

MIN_DEPTH_M = 0.05
"""Ground points closer to the camera plane than this (m) count as unseen."""


class GroundWarp(BaseModel):
    """The calibration and top-down grid a geometric top-down network resamples its features with."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    image_size: tuple[int, int] = Field(description="(width, height) in pixels that camera_K refers to")
    camera_K: tuple[tuple[float, ...], ...] = Field(description="(3, 3) intrinsics at image_size")
    camera_D: tuple[float, ...] = Field(default=(), description="plumb-bob distortion (k1, k2, p1, p2, k3); "
                                        "empty: none")
    base_T_camera: tuple[tuple[float, ...], ...] = Field(
        description="(4, 4) camera optical frame -> base_link")
    td_size: tuple[int, int] = Field(description="top-down target (width, height) in pixels")
    td_resolution: float = Field(gt=0, description="top-down grid resolution, m per pixel")

    @classmethod
    def from_attrs(cls, attrs: LabeledAttrs) -> GroundWarp:
        """The warp of a labelled shard's calibration (raises :class:`ConfigError` when the shard has none)."""
        if attrs.camera_K is None or attrs.base_T_camera is None:
            raise ConfigError(f"labelled run {attrs.run!r} records no camera calibration (camera_K, "
                              "base_T_camera), which ground_warp needs",
                              hint="label with --camera and --extrinsics, or train without ground_warp")
        d = () if attrs.camera_D is None else tuple(float(v) for v in np.ravel(attrs.camera_D))
        return cls(image_size=attrs.input_size,
                   camera_K=tuple(tuple(float(v) for v in row) for row in np.asarray(attrs.camera_K)),
                   camera_D=d,
                   base_T_camera=tuple(tuple(float(v) for v in row) for row in np.asarray(attrs.base_T_camera)),
                   td_size=attrs.td_size, td_resolution=attrs.td_resolution)

    def native_points(self, factor: int = 4) -> np.ndarray:
        """base_link ground points ``(H/f, W/f, 2)`` (x forward, y left; m) of the native cell centres: the means
        of the :class:`~costmap_data.geometry.topdown.TopdownGrid` pixel centres of each ``f x f`` block."""
        from costmap_data.geometry.topdown import TopdownGrid

        w, h = self.td_size
        if w % factor or h % factor:
            raise ConfigError(f"top-down size {self.td_size} is not divisible by the network's factor {factor}")
        fine = TopdownGrid(w, h, self.td_resolution).base_points()
        return fine.reshape(h // factor, factor, w // factor, factor, 2).mean(axis=(1, 3))

    def camera(self) -> CameraModel:
        """The camera model at ``image_size`` (no distortion when ``camera_D`` is empty)."""
        from costmap_data.geometry.camera import CameraModel

        d = np.asarray(self.camera_D, np.float64) if self.camera_D else np.zeros(5)
        return CameraModel(self.image_size[0], self.image_size[1], np.asarray(self.camera_K, np.float64), d)

    def sample_grid(self, factor: int = 4) -> tuple[np.ndarray, np.ndarray]:
        """(grid ``(H/f, W/f, 2)`` float32 in grid_sample's normalised (x, y), seen ``(H/f, W/f)`` bool).

        Unseen cells get grid coordinates (-2, -2), outside the image, so grid_sample reads zeros there.
        """
        pts = self.native_points(factor)
        hn, wn = pts.shape[:2]
        ground = np.concatenate([pts.reshape(-1, 2), np.zeros((hn * wn, 1))], axis=1)
        camera_T_base = invert_se3(np.asarray(self.base_T_camera, np.float64))
        cam = ground @ camera_T_base[:3, :3].T + camera_T_base[:3, 3]
        model = self.camera()
        uv, valid = model.project(cam)
        seen = valid & (cam[:, 2] > MIN_DEPTH_M) & model.in_image(uv)
        w, h = self.image_size
        grid = np.where(seen[:, None], (np.nan_to_num(uv) + 0.5) / np.array([w, h]) * 2.0 - 1.0, -2.0)
        return grid.reshape(hn, wn, 2).astype(np.float32), seen.reshape(hn, wn)
