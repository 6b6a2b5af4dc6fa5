"""Image-plane cost maps projected onto the ground into the top-down grid, through each frame's homography.

For every top-down pixel (a ground point in the heading-aligned vehicle frame) the frame's ``img_H_map`` gives
its undistorted pixel at the network input size; the lens distortion is then applied exactly (plumb_bob) and the
point scaled to the image-plane output size, where the prediction is sampled bilinearly. Pixels that fall outside
the image or behind the camera are not covered: that is the camera's field of view, against the top-down network
which covers the whole grid, around corners included.
"""

from __future__ import annotations

import cv2
import numpy as np

from costmap_data.geometry.topdown import TopdownGrid


def distort_normalized(xn: np.ndarray, yn: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Apply plumb_bob distortion (k1, k2, p1, p2, k3) to normalised image coordinates."""
    k1, k2, p1, p2, k3 = (list(np.asarray(d, np.float64).ravel()) + [0.0] * 5)[:5]
    r2 = xn * xn + yn * yn
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    return xd, yd


class Reprojector:
    """Projects image-plane maps (output size) into the top-down grid for frames given by pose + homography."""

    def __init__(self, grid: TopdownGrid, input_K: np.ndarray, distortion: np.ndarray,
                 input_size: tuple[int, int], output_size: tuple[int, int]) -> None:
        self.grid = grid
        self.K = np.asarray(input_K, np.float64)
        self.K_inv = np.linalg.inv(self.K)
        self.D = np.asarray(distortion, np.float64)
        self.sx = output_size[0] / input_size[0]
        self.sy = output_size[1] / input_size[1]
        self.output_size = output_size
        self._base = grid.base_points().reshape(-1, 2)

    def pixel_map(self, img_H_map: np.ndarray, map_T_base: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Output-image pixel (u, v) of every top-down pixel, float32 (H, W) each; NaN where not covered."""
        yaw = np.arctan2(map_T_base[1, 0], map_T_base[0, 0])
        c, s = np.cos(yaw), np.sin(yaw)
        bx, by = self._base[:, 0], self._base[:, 1]
        mx = map_T_base[0, 3] + c * bx - s * by
        my = map_T_base[1, 3] + s * bx + c * by
        h = np.asarray(img_H_map, np.float64) @ np.vstack([mx, my, np.ones_like(mx)])
        # Points behind the camera have w <= 0 when H is normalised with a positive w for points in front.
        w = h[2]
        front = w > 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = h[0] / w, h[1] / w
        norm = self.K_inv @ np.vstack([u, v, np.ones_like(u)])
        xd, yd = distort_normalized(norm[0], norm[1], self.D)
        ud = self.K[0, 0] * xd + self.K[0, 1] * yd + self.K[0, 2]
        vd = self.K[1, 1] * yd + self.K[1, 2]
        # Input pixel centre p maps to output coordinate (p + 0.5) * s - 0.5.
        uo = (ud + 0.5) * self.sx - 0.5
        vo = (vd + 0.5) * self.sy - 0.5
        ow, oh = self.output_size
        # Ignore points far outside the undistorted image: plumb_bob folds back there.
        in_w, in_h = ow / self.sx, oh / self.sy
        sane = (u > -0.5 * in_w) & (u < 1.5 * in_w) & (v > -0.5 * in_h) & (v < 1.5 * in_h)
        ok = front & sane & (uo >= -0.5) & (uo <= ow - 0.5) & (vo >= -0.5) & (vo <= oh - 0.5)
        uo = np.where(ok, uo, np.nan)
        vo = np.where(ok, vo, np.nan)
        shape = (self.grid.height, self.grid.width)
        return uo.reshape(shape).astype(np.float32), vo.reshape(shape).astype(np.float32)

    def project(self, imageplane: np.ndarray, img_H_map: np.ndarray, map_T_base: np.ndarray,
                fill: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Top-down view (H, W) float32 of an image-plane map (output size), and its covered mask (H, W) bool."""
        uo, vo = self.pixel_map(img_H_map, map_T_base)
        covered = np.isfinite(uo)
        mapx = np.where(covered, uo, -1e6).astype(np.float32)
        mapy = np.where(covered, vo, -1e6).astype(np.float32)
        src = np.ascontiguousarray(imageplane, np.float32)
        out = cv2.remap(src, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        out[~covered] = fill
        return out, covered
