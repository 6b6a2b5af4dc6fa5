"""AutoRally's track cost map (``channel0``): a raster in the survey's ``map`` frame, and its two file formats.

Layout (as AutoRally's MPPI reads it): ``channel0`` has ``H = int((ymax - ymin) * ppm)`` rows along y (row 0 at
``ymin``) and ``W = int((xmax - xmin) * ppm)`` columns along x (column 0 at ``xmin``), row-major. Pixel (r, c)
covers ``[xmin + c / ppm, xmin + (c + 1) / ppm) x [ymin + r / ppm, ...)``, so its centre is at
``(xmin + (c + 0.5) / ppm, ymin + (r + 0.5) / ppm)`` (AutoRally samples the texture with normalised coordinates
``(x - xmin) / (xmax - xmin)`` and point filtering, which is exactly that).

Files:
- ``.npz`` (AutoRally's binary format): ``xBounds`` f32[2], ``yBounds`` f32[2], ``pixelsPerMeter`` f32[1],
  ``channel0``..``channel3`` flat f32[H * W]. ``channel1..3`` are unused by the track cost; written as zeros.
- ``track_data.txt`` (AutoRally's old text format): whitespace-separated ``xmin xmax ymin ymax ppm`` followed by
  the ``H * W`` values of ``channel0`` in the same row-major order.
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.track.errors import TrackFileError

COST_CAP = 2.5
"""AutoRally's maps clip channel0 at this value outside the track."""

OUTSIDE_COST = COST_CAP
"""What :meth:`CostMap.sample` returns outside the raster (and for non-finite query points): "off the track"."""

NPZ_KEYS = ("xBounds", "yBounds", "pixelsPerMeter", "channel0", "channel1", "channel2", "channel3")


def _grid_size(lo: float, hi: float, ppm: float) -> int:
    """Cells along one axis as AutoRally computes it (``int((hi - lo) * ppm)`` in float32), tolerant of files
    whose product is a hair below an integer."""
    exact = (float(hi) - float(lo)) * float(ppm)
    near = round(exact)
    if abs(exact - near) < 1e-3:
        return int(near)
    return int(np.float32(np.float32(hi) - np.float32(lo)) * np.float32(ppm))


def _float32_upper(lo: float, size: int, ppm: float) -> np.float32:
    """Upper bound whose float32 ``int((hi - lo) * ppm)`` is exactly ``size`` (as AutoRally's C++ computes it)."""
    lo32 = np.float32(lo)
    hi32 = np.float32(lo + size / ppm)
    ppm32 = np.float32(ppm)
    for _ in range(64):
        cells = int(np.float32(hi32 - lo32) * ppm32)
        if cells == size:
            return hi32
        hi32 = np.nextafter(hi32, np.float32(np.inf) if cells < size else np.float32(-np.inf))
    raise TrackFileError(f"cannot represent bounds [{lo}, {lo + size / ppm}] at {ppm} px/m in float32")


@dataclass(eq=False)
class CostMap:
    """A channel0 cost raster in ``map`` (see the module docstring for the pixel layout).

    ``channel0`` is ``(H, W)`` float32: 0 on the centreline, 1.0 on the boundary, > 1 outside the track.
    ``extra`` optionally holds AutoRally's ``channel1..3`` as ``(3, H, W)`` float32 (zeros when absent).
    """

    x_bounds: tuple[float, float]
    y_bounds: tuple[float, float]
    pixels_per_meter: float
    channel0: np.ndarray
    extra: np.ndarray | None = field(default=None, repr=False)
    outside_value: float = OUTSIDE_COST

    def __post_init__(self) -> None:
        self.x_bounds = (float(self.x_bounds[0]), float(self.x_bounds[1]))
        self.y_bounds = (float(self.y_bounds[0]), float(self.y_bounds[1]))
        self.pixels_per_meter = float(self.pixels_per_meter)
        if not (math.isfinite(self.pixels_per_meter) and self.pixels_per_meter > 0):
            raise TrackFileError(f"pixels_per_meter must be > 0, got {self.pixels_per_meter}")
        if not (self.x_bounds[1] > self.x_bounds[0] and self.y_bounds[1] > self.y_bounds[0]):
            raise TrackFileError(f"cost map bounds x {self.x_bounds}, y {self.y_bounds} are empty or reversed")
        self.channel0 = np.ascontiguousarray(self.channel0, dtype=np.float32)
        if self.channel0.ndim != 2:
            raise TrackFileError(f"channel0 must be (H, W), got shape {self.channel0.shape}")
        height = _grid_size(*self.y_bounds, self.pixels_per_meter)
        width = _grid_size(*self.x_bounds, self.pixels_per_meter)
        if self.channel0.shape != (height, width):
            raise TrackFileError(
                f"channel0 has shape {self.channel0.shape} but bounds x {self.x_bounds}, y {self.y_bounds} at "
                f"{self.pixels_per_meter} px/m give (H, W) = ({height}, {width})"
            )
        if self.extra is not None:
            self.extra = np.ascontiguousarray(self.extra, dtype=np.float32)
            if self.extra.shape != (3,) + self.channel0.shape:
                raise TrackFileError(f"extra channels must be (3, H, W), got {self.extra.shape}")
        if not self.outside_value >= 1.0:
            raise TrackFileError(f"outside_value must be >= 1 (off the track), got {self.outside_value}")

    # -- geometry -------------------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return self.channel0.shape

    @property
    def resolution(self) -> float:
        """Metres per pixel."""
        return 1.0 / self.pixels_per_meter

    def pixel_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xs (W,), ys (H,))``: map coordinates of the column and row centres."""
        height, width = self.shape
        h = self.resolution
        return self.x_bounds[0] + (np.arange(width) + 0.5) * h, self.y_bounds[0] + (np.arange(height) + 0.5) * h

    def to_pixel(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        """Continuous ``(col, row)`` of map points; integer values are pixel centres."""
        ppm = self.pixels_per_meter
        col = (np.asarray(x, dtype=np.float64) - self.x_bounds[0]) * ppm - 0.5
        row = (np.asarray(y, dtype=np.float64) - self.y_bounds[0]) * ppm - 0.5
        return col, row

    def sample(self, x: Any, y: Any) -> np.ndarray:
        """Bilinear channel0 at map points ``x``, ``y`` (m, any broadcastable shape) -> float32 of that shape.

        Between pixel centres the value is interpolated; in the half-pixel border inside the bounds the edge
        value is used; outside ``x_bounds`` x ``y_bounds`` (and for NaN points) it is :attr:`outside_value`.
        """
        xa, ya = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        shape = xa.shape
        xf, yf = xa.ravel(), ya.ravel()
        height, width = self.shape
        ppm = self.pixels_per_meter
        (x_lo, x_hi), (y_lo, y_hi) = self.x_bounds, self.y_bounds
        inside = (xf >= x_lo) & (xf <= x_hi) & (yf >= y_lo) & (yf <= y_hi)  # NaN -> False
        col = np.where(inside, (xf - x_lo) * ppm - 0.5, 0.0)
        row = np.where(inside, (yf - y_lo) * ppm - 0.5, 0.0)
        np.clip(col, 0.0, width - 1, out=col)
        np.clip(row, 0.0, height - 1, out=row)
        c0 = col.astype(np.int64)  # floor: col >= 0
        r0 = row.astype(np.int64)
        fc = (col - c0).astype(np.float32)
        fr = (row - r0).astype(np.float32)
        dc = (c0 < width - 1).astype(np.int64)
        dr = np.where(r0 < height - 1, width, 0)
        idx = r0 * width + c0
        img = self.channel0.ravel()
        v00, v01 = img[idx], img[idx + dc]
        v10, v11 = img[idx + dr], img[idx + dr + dc]
        top = v00 + (v01 - v00) * fc
        bottom = v10 + (v11 - v10) * fc
        value = top + (bottom - top) * fr
        value[~inside] = self.outside_value
        return value.reshape(shape)

    def on_track(self) -> np.ndarray:
        """``(H, W)`` bool: pixels with channel0 < 1 (the track surface)."""
        return self.channel0 < 1.0

    # -- files ----------------------------------------------------------------------------------------------
    def npz_arrays(self) -> dict[str, np.ndarray]:
        """The arrays of AutoRally's binary format (float32, flat row-major channels)."""
        height, width = self.shape
        x_hi = _float32_upper(self.x_bounds[0], width, self.pixels_per_meter)
        y_hi = _float32_upper(self.y_bounds[0], height, self.pixels_per_meter)
        extra = self.extra if self.extra is not None else np.zeros((3, height, width), dtype=np.float32)
        return {
            "xBounds": np.array([self.x_bounds[0], x_hi], dtype=np.float32),
            "yBounds": np.array([self.y_bounds[0], y_hi], dtype=np.float32),
            "pixelsPerMeter": np.array([self.pixels_per_meter], dtype=np.float32),
            "channel0": self.channel0.reshape(-1).astype(np.float32),
            "channel1": extra[0].reshape(-1),
            "channel2": extra[1].reshape(-1),
            "channel3": extra[2].reshape(-1),
        }

    def save_npz(self, path: Path) -> None:
        """Write AutoRally's binary cost map (uncompressed ``.npz``, as ``numpy.savez``), atomically."""
        from costmap_data.io import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **self.npz_arrays())  # type: ignore[arg-type]

    @classmethod
    def from_npz(cls, path: Path) -> CostMap:
        """Read AutoRally's binary cost map; raises :class:`TrackFileError` for missing keys or wrong sizes."""
        path = Path(path)
        if not path.is_file():
            raise TrackFileError("cost map file not found", path=path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: np.asarray(data[k]) for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
            raise TrackFileError(f"not a readable .npz file: {err}", path=path) from err
        return cls.from_arrays(arrays, path=path)

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], path: Path | None = None) -> CostMap:
        """Build from the arrays of the binary format (``channel1..3`` optional)."""
        missing = [k for k in ("xBounds", "yBounds", "pixelsPerMeter", "channel0") if k not in arrays]
        if missing:
            raise TrackFileError(
                f"cost map lacks key(s) {missing}; found {sorted(arrays)}", path=path,
                hint="an AutoRally cost map has xBounds, yBounds, pixelsPerMeter, channel0..channel3",
            )
        for key, size in (("xBounds", 2), ("yBounds", 2), ("pixelsPerMeter", 1)):
            if np.asarray(arrays[key]).size != size:
                raise TrackFileError(f"{key} must hold {size} value(s), got shape {arrays[key].shape}", path=path)
        xb = [float(v) for v in np.asarray(arrays["xBounds"], dtype=np.float64).ravel()]
        yb = [float(v) for v in np.asarray(arrays["yBounds"], dtype=np.float64).ravel()]
        ppm = float(np.asarray(arrays["pixelsPerMeter"], dtype=np.float64).ravel()[0])
        height, width = _checked_size(xb, yb, ppm, path)
        channels = []
        for k in range(4):
            key = f"channel{k}"
            if key not in arrays:
                channels.append(np.zeros(height * width, dtype=np.float32))
                continue
            flat = np.asarray(arrays[key]).ravel()
            if flat.size != height * width:
                raise TrackFileError(
                    f"{key} has {flat.size} values; bounds x {xb}, y {yb} at {ppm} px/m need "
                    f"{height} x {width} = {height * width}", path=path,
                )
            channels.append(flat.astype(np.float32))
        ch0 = channels[0].reshape(height, width)
        _check_finite(ch0, path)
        extra = np.stack([c.reshape(height, width) for c in channels[1:]])
        return cls((xb[0], xb[1]), (yb[0], yb[1]), ppm, ch0, extra=extra)

    @classmethod
    def from_track_data_txt(cls, path: Path) -> CostMap:
        """Read AutoRally's old text format: ``xmin xmax ymin ymax ppm`` then H*W row-major channel0 values."""
        path = Path(path)
        if not path.is_file():
            raise TrackFileError("track_data file not found", path=path)
        try:
            values = np.array(path.read_text(encoding="ascii").split(), dtype=np.float64)
        except (UnicodeDecodeError, ValueError) as err:
            raise TrackFileError(
                f"not an AutoRally track_data text file: {err}", path=path,
                hint="expected whitespace-separated numbers: xmin xmax ymin ymax pixelsPerMeter, then the values",
            ) from err
        if values.size < 6:
            raise TrackFileError(f"holds {values.size} numbers; need a 5-number header and values", path=path)
        xb, yb, ppm = [values[0], values[1]], [values[2], values[3]], float(values[4])
        height, width = _checked_size(xb, yb, ppm, path)
        body = values[5:]
        if body.size != height * width:
            raise TrackFileError(
                f"header {values[:5].tolist()} needs {height} x {width} = {height * width} values, found {body.size}",
                path=path,
            )
        ch0 = body.reshape(height, width).astype(np.float32)
        _check_finite(ch0, path)
        return cls((xb[0], xb[1]), (yb[0], yb[1]), ppm, ch0)

    def save_track_data_txt(self, path: Path) -> None:
        """Write AutoRally's old text format (header then row-major values), atomically."""
        from costmap_data.io import atomic_write_text

        x0, x1 = self.x_bounds
        y0, y1 = self.y_bounds
        header = f"{x0:g} {x1:g} {y0:g} {y1:g} {self.pixels_per_meter:g}"
        body = " ".join(f"{v:.9g}" for v in self.channel0.ravel())
        atomic_write_text(path, header + " " + body + "\n")


def _checked_size(xb: list[float], yb: list[float], ppm: float, path: Path | None) -> tuple[int, int]:
    if not all(math.isfinite(v) for v in (*xb, *yb, ppm)) or ppm <= 0 or xb[1] <= xb[0] or yb[1] <= yb[0]:
        raise TrackFileError(f"invalid cost map bounds x {xb}, y {yb} or pixelsPerMeter {ppm}", path=path)
    height = _grid_size(yb[0], yb[1], ppm)
    width = _grid_size(xb[0], xb[1], ppm)
    if height <= 0 or width <= 0 or height * width > 400_000_000:
        raise TrackFileError(f"cost map size {height} x {width} pixels is not usable", path=path)
    return height, width


def _check_finite(ch0: np.ndarray, path: Path | None) -> None:
    if not np.all(np.isfinite(ch0)):
        r, c = np.argwhere(~np.isfinite(ch0))[0]
        raise TrackFileError(f"channel0 holds a non-finite value at row {r}, column {c}", path=path)
