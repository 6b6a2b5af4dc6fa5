"""The typed reader of the labelled data set: the one place (with the writer, ``label/chunks.py``) that reads its
columns and root attributes (the target and mask column names are ``shards/layout.py``'s).

- :class:`LabeledAttrs`: a shard's root attributes (grid, camera, sizes) as typed values.
- :class:`LabeledShard`: one open ``costmap-data/labeled`` shard; reads targets, masks, images, poses and
  kinematics by row (``target``, ``score_mask``, ``loss_mask``, ``encoded_image``, ``pose`` ...), and whole frames
  (:meth:`LabeledShard.frame` -> :class:`LabeledFrame`). Schema 2 stores the score and known masks bit-packed and
  no loss mask (the reader unpacks, and dilates the score mask by the config's ``loss_band_px``, giving exactly the
  mask schema 1 stored), and by default no image: it is read from the run's raw shards by ``frame_index``
  (``images: reference``; the raw set's ``set_id`` must be the one labelled).
- :func:`split_frames`: "the frames of a split" of a DATA folder through the typed :class:`Manifest`.

Arrays come back as stored (targets float16) or unpacked (masks uint8 {0, 1}) unless a method says otherwise.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from costmap_data.errors import InputError
from costmap_data.shards.layout import LABELED, LABELED_TARGETS, labeled_target_columns
from costmap_data.types import F64

if TYPE_CHECKING:
    from costmap_data.geometry.camera import CameraModel
    from costmap_data.geometry.topdown import TopdownGrid
    from costmap_data.label.manifest import Manifest
    from costmap_data.label.rawframes import RawFrames
    from costmap_data.shards.reader import Shard

TARGETS = LABELED_TARGETS
"""The two targets a labelled frame carries (each with loss mask, score mask and known mask)."""
IMAGE = "image"
"""Encoded camera frame (the logged JPEG or PNG bytes): a column only with ``images: copy``."""
RAW_FRAMES_ATTR = "raw_frames"
"""Root attribute: the run's raw-frames folder, relative to the shard's folder (POSIX; ``../../raw/<run>``)."""
RAW_SET_ATTR = "raw_set_id"
"""Root attribute: ``set_id`` of the raw shard set the frames were labelled from."""


def score_mask_column(target: str) -> str:
    """Name of ``target``'s score mask (track pixels: ground truth not white), bit-packed."""
    return labeled_target_columns(_target(target))[1]


def known_column(target: str) -> str:
    """Name of ``target``'s known mask (pixels whose ground point the survey's cost map covers), bit-packed."""
    return labeled_target_columns(_target(target))[2]


def _target(target: str) -> str:
    t = str(getattr(target, "value", target))
    if t not in TARGETS:
        raise ValueError(f"unknown target {t!r}; expected one of {TARGETS}")
    return t


def _size(attrs: dict[str, Any], key: str, path: Path) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in attrs[key])
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"labelled shard root attribute {key!r} is not [width, height]: {err}", path=path,
                         hint="re-run costmap-data label") from err
    return w, h


@dataclass(frozen=True)
class LabeledAttrs:
    """Root attributes of a labelled shard (docs/ARCHITECTURE.md, "labeled"; ``labeled.schema.json``)."""

    run: str
    input_size: tuple[int, int]
    """Network input (width, height): the size ``img_H_map`` and ``camera_K`` refer to."""
    output_size: tuple[int, int]
    """Image-plane target (width, height)."""
    td_size: tuple[int, int]
    """Top-down target (width, height); shards without it use ``output_size``."""
    td_resolution: float
    """Top-down grid resolution, m per pixel."""
    camera_K: F64 | None
    """(3, 3) intrinsics at ``input_size``."""
    camera_D: F64 | None
    """Plumb-bob distortion (k1, k2, p1, p2, k3)."""
    camera_size: tuple[int, int] | None
    """Full camera resolution (width, height)."""
    base_T_camera: F64 | None
    """(4, 4) camera optical frame -> base_link."""
    survey: str
    """Path of the survey the targets were built from, or ``builtin``."""

    @classmethod
    def from_attrs(cls, attrs: dict[str, Any], path: Path) -> LabeledAttrs:
        """Typed view of a shard's plain-Python root attributes."""
        output = _size(attrs, "output_size", path)
        return cls(
            run=str(attrs.get("run", "")),
            input_size=_size(attrs, "input_size", path),
            output_size=output,
            td_size=_size(attrs, "td_size", path) if "td_size" in attrs else output,
            td_resolution=float(attrs.get("td_resolution", 0.1)),
            camera_K=np.asarray(attrs["camera_K"]) if "camera_K" in attrs else None,
            camera_D=np.asarray(attrs["camera_D"]) if "camera_D" in attrs else None,
            camera_size=_size(attrs, "camera_size", path) if "camera_size" in attrs else None,
            base_T_camera=np.asarray(attrs["base_T_camera"], np.float64) if "base_T_camera" in attrs else None,
            survey=str(attrs.get("survey", "builtin")),
        )

    def topdown_grid(self) -> TopdownGrid:
        """The top-down grid of the targets."""
        from costmap_data.geometry.topdown import TopdownGrid

        return TopdownGrid(self.td_size[0], self.td_size[1], self.td_resolution)

    def input_camera(self, path: Path | None = None) -> CameraModel:
        """The camera model at the network input size (``camera_K``, ``camera_D``)."""
        from costmap_data.geometry.camera import CameraModel

        K, D = self.camera_K, self.camera_D
        if K is None or D is None:
            raise InputError("labelled shard has no camera_K/camera_D root attributes", path=path,
                             hint="re-run costmap-data label")
        return CameraModel(width=self.input_size[0], height=self.input_size[1], K=np.asarray(K, np.float64),
                           D=np.asarray(D, np.float64))


@dataclass
class LabeledFrame:
    """Everything of one labelled frame, as stored (targets float16, masks uint8)."""

    run: str
    path: Path
    index: int
    image: np.ndarray
    """Encoded bytes as a uint8 array."""
    topdown: np.ndarray
    topdown_score_mask: np.ndarray
    imageplane: np.ndarray
    imageplane_score_mask: np.ndarray
    img_H_map: F64
    map_T_base: F64
    """(4, 4) pose of base_link in the map."""

    def target(self, target: str) -> np.ndarray:
        """The (H, W) target ``topdown`` or ``imageplane``."""
        return self.topdown if _target(target) == "topdown" else self.imageplane

    def score_mask(self, target: str) -> np.ndarray:
        """The (H, W) score mask of ``target`` (uint8)."""
        return self.topdown_score_mask if _target(target) == "topdown" else self.imageplane_score_mask


class LabeledShard:
    """One open ``costmap-data/labeled`` shard; rows are frames. Holds a fork-safe :class:`Shard`."""

    def __init__(self, shard: Shard) -> None:
        self.shard = shard
        self.path = shard.path
        self.frames = int(shard.frames)
        self.attrs = LabeledAttrs.from_attrs(shard.attrs, shard.path)
        band = shard.config.get("loss_band_px")
        if not isinstance(band, int) or band < 0:
            raise InputError(f"labelled shard's config has no valid loss_band_px ({band!r})", path=shard.path,
                             hint="re-run costmap-data label")
        self.loss_band_px = band
        self._raw: RawFrames | None = None
        self._frame_index: np.ndarray | None = None
        self._widths: dict[str, int] = {}  # mask column -> unpacked width (its dataset attribute), read once

    @classmethod
    def open(cls, path: Path | str) -> LabeledShard:
        """Open and validate ``path`` (schema ``costmap-data/labeled``); close with :meth:`close`."""
        from costmap_data.shards.reader import open_shard

        return cls(open_shard(Path(path), LABELED))

    def close(self) -> None:
        self.shard.close()
        if self._raw is not None:
            self._raw.close()
            self._raw = None

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_raw": None}  # a worker opens its own raw shards

    def __enter__(self) -> LabeledShard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def require(self, target: str, shape: tuple[int, int] | None = None) -> None:
        """Raise :class:`InputError` unless the shard has ``target``, its masks and images (of ``shape`` (H, W))."""
        names = [_target(target), score_mask_column(target), known_column(target), "frame_index"]
        missing = [n for n in names if n not in self.shard]
        if not missing and IMAGE not in self.shard:
            self._raw_frames()  # the raw shards the images are read from, checked now
        if missing:
            raise InputError(f"labelled shard lacks {missing}", path=self.path, hint="re-run costmap-data label")
        found = tuple(self.shard[_target(target)].shape[1:])
        if shape is not None and found != shape:
            raise InputError(f"{target} frames are {found}, expected {shape}", path=self.path,
                             hint=f"label with output_size {shape[1]}x{shape[0]}")

    # ---------------------------------------------------------------- images
    def _raw_frames(self) -> RawFrames:
        """The run's raw frames the images are read from (``images: reference``), opened and checked once."""
        if self._raw is None:
            from costmap_data.label.rawframes import RawFrames

            rel = self.shard.attrs.get(RAW_FRAMES_ATTR)
            if not isinstance(rel, str) or not rel:
                raise InputError(f"labelled shard holds no images and no {RAW_FRAMES_ATTR!r} attribute",
                                 path=self.path, hint="re-run costmap-data label")
            raw_dir = (self.path.parent / rel).resolve()
            raw = RawFrames(raw_dir)
            want = str(self.shard.attrs.get(RAW_SET_ATTR, ""))
            if raw.frames == 0 or raw.set_id != want:
                raw.close()
                found = f"raw set {raw.set_id}" if raw.frames else "no raw frames"
                raise InputError(
                    f"the images of this labelled shard are read from {raw_dir}, which holds {found}, not the raw "
                    f"set {want} it was labelled from", path=self.path,
                    hint="keep DATA/raw beside DATA/labeled (re-run costmap-data label after a new extract), "
                         "or label with --images copy for labelled shards that travel alone")
            self._raw = raw
        return self._raw

    def _raw_index(self, rows: Sequence[int]) -> np.ndarray:
        if self._frame_index is None:
            self._frame_index = np.asarray(self.shard.read("frame_index"), np.int64)
        return self._frame_index[np.asarray(rows, np.int64)]

    def image_bytes(self, row: int) -> bytes:
        """The encoded frame ``row`` as bytes."""
        return self.images_bytes([row])[0]

    def images_bytes(self, rows: Sequence[int]) -> list[bytes]:
        """Encoded frames of ``rows`` as bytes (one read per raw shard and batch)."""
        if IMAGE in self.shard:
            return list(self.shard.read(IMAGE, list(rows)))
        try:
            return self._raw_frames().images(self._raw_index(rows))
        except IndexError as err:
            raise InputError(f"{err}: the labelled frames do not match the raw frames", path=self.path,
                             hint="re-run costmap-data label") from err

    def encoded_image(self, row: int) -> np.ndarray:
        """The encoded frame ``row`` as a uint8 array."""
        return np.frombuffer(self.image_bytes(row), np.uint8)

    # ---------------------------------------------------------------- per row
    def target_row(self, target: str, row: int) -> np.ndarray:
        """(H, W) target ``row`` as stored (float16)."""
        return np.asarray(self.shard[_target(target)][row])

    def _mask_rows(self, column: str, rows: Any) -> np.ndarray:
        """Unpacked (…, H, W) uint8 {0, 1} mask ``column`` at ``rows`` (an int or a list)."""
        from costmap_data.label.masks import unpack_masks

        width = self._widths.get(column)
        if width is None:
            found = self.shard[column].attrs.get("width")
            if found is None:
                raise InputError(f"mask {column!r} has no 'width' attribute", path=self.path,
                                 hint="re-run costmap-data label")
            width = self._widths[column] = int(found)
        return unpack_masks(self.shard.read(column, rows), width)

    def score_mask_row(self, target: str, row: int) -> np.ndarray:
        """(H, W) score mask ``row`` (uint8 {0, 1})."""
        return self._mask_rows(score_mask_column(target), int(row))

    def loss_mask_row(self, target: str, row: int) -> np.ndarray:
        """(H, W) loss mask ``row`` (uint8 {0, 1}): the score mask dilated by ``loss_band_px`` (Euclidean)."""
        return self.masks_row(target, row)[0]

    def masks_row(self, target: str, row: int) -> tuple[np.ndarray, np.ndarray]:
        """(loss mask, score mask) of ``row``, each (H, W) uint8 {0, 1}, the score mask read once."""
        from costmap_data.label.masks import loss_mask

        score = self.score_mask_row(target, row)
        return loss_mask(score, self.loss_band_px), score

    def img_H_map(self, row: int) -> F64:
        """(3, 3) homography map ground (x, y, 1) -> input-size pixels of frame ``row``."""
        return np.asarray(self.shard["img_H_map"][row])

    def img_H_base(self, row: int) -> F64:
        """(3, 3) homography base_link ground (x, y, 1) -> input-size (undistorted) pixels of frame ``row``."""
        return np.asarray(self.shard["img_H_base"][row])

    def pose(self, row: int) -> F64:
        """``map_T_base`` (4, 4) of frame ``row``."""
        from costmap_data.geometry.rotations import pose_matrix

        return pose_matrix(self.shard["position"][row], self.shard["quaternion"][row])

    # ---------------------------------------------------------------- batches of rows
    def targets(self, target: str, rows: Sequence[int]) -> np.ndarray:
        """(N, H, W) float32 targets of ``rows``."""
        ds = self.shard[_target(target)]
        return np.stack([ds[i] for i in rows]).astype(np.float32)

    def score_masks(self, target: str, rows: Sequence[int]) -> np.ndarray:
        """(N, H, W) bool score masks of ``rows``."""
        return self._mask_rows(score_mask_column(target), list(rows)).astype(bool)

    def known_masks(self, target: str, rows: Sequence[int]) -> np.ndarray:
        """(N, H, W) bool masks of the pixels whose truth is known (seen ground, inside the survey) of ``rows``."""
        return self._mask_rows(known_column(target), list(rows)).astype(bool)

    def encoded_images(self, rows: Sequence[int]) -> list[np.ndarray]:
        """Encoded frames of ``rows`` (uint8 arrays)."""
        return [np.frombuffer(b, np.uint8) for b in self.images_bytes(rows)]

    def velocity_body(self, rows: Sequence[int]) -> F64:
        """(N, 2) body-frame velocity (vx forward, vy left), m/s."""
        ds = self.shard["velocity_body"]
        return np.stack([ds[i] for i in rows])

    def yaw_rate(self, rows: Sequence[int]) -> F64:
        """(N,) yaw rate, rad/s."""
        ds = self.shard["yaw_rate"]
        return np.array([ds[i] for i in rows])

    def frame(self, row: int) -> LabeledFrame:
        """Everything of frame ``row`` the figures and ``show`` draw."""
        return LabeledFrame(
            run=self.attrs.run, path=self.path, index=row, image=self.encoded_image(row),
            topdown=self.target_row("topdown", row), topdown_score_mask=self.score_mask_row("topdown", row),
            imageplane=self.target_row("imageplane", row),
            imageplane_score_mask=self.score_mask_row("imageplane", row),
            img_H_map=self.img_H_map(row), map_T_base=self.pose(row))


@contextmanager
def open_labeled(path: Path | str) -> Iterator[LabeledShard]:
    """``with open_labeled(path) as shard:`` a :class:`LabeledShard` closed on exit."""
    shard = LabeledShard.open(path)
    try:
        yield shard
    finally:
        shard.close()


@dataclass(frozen=True)
class FrameRef:
    """Where one labelled frame lives: its run, shard and row."""

    run: str
    path: Path
    index: int


def split_frames(manifest: Manifest, split: str) -> list[FrameRef]:
    """Every frame of the runs of ``split``, in manifest order; raises :class:`InputError` for a missing shard."""
    refs: list[FrameRef] = []
    for run in manifest.splits.get(str(getattr(split, "value", split)), []):
        entry = manifest.runs.get(run)
        if entry is None:
            raise InputError(f"split lists run {run!r} that is not in 'runs'", path=manifest.path,
                             hint="re-run costmap-data label")
        for rel in entry.get("shards", []):
            path = manifest.path.parent / rel
            if not path.is_file():
                raise InputError("shard listed in the manifest is missing", path=path,
                                 hint="re-run `costmap-data label`")
            with open_labeled(path) as shard:
                refs.extend(FrameRef(run, path, i) for i in range(shard.frames))
    return refs


def read_frame(ref: FrameRef) -> LabeledFrame:
    """Open the shard of ``ref`` and read its frame."""
    with open_labeled(ref.path) as shard:
        frame = shard.frame(ref.index)
    return LabeledFrame(**{**frame.__dict__, "run": ref.run})
