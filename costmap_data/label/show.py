"""``costmap-data show``: PNG sheets to check labels at a glance (the paper's labelling figure).

Each sheet: the camera image at the network input size with the surveyed boundaries (red) and centreline
(green) projected onto it through the frame's pose and the exact camera model; the image-plane target; the
top-down target with the camera's field of view drawn in (orange outline), a legend and a metre scale.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from costmap_data.errors import InputError

if TYPE_CHECKING:
    from costmap_data.label.dataset import LabeledShard


@dataclass
class ShowResult:
    """Sheets written per run."""

    sheets: dict[str, list[Path]]


def _colour(target: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    grey = (np.clip(target.astype(np.float32), 0, 1) * 255).astype(np.uint8)
    return cv2.cvtColor(cv2.resize(grey, size, interpolation=cv2.INTER_NEAREST), cv2.COLOR_GRAY2BGR)


def _polylines(img: np.ndarray, uv: np.ndarray, valid: np.ndarray, colour: tuple[int, int, int]) -> None:
    h, w = img.shape[:2]
    ok = valid & (uv[:, 0] > -w) & (uv[:, 0] < 2 * w) & (uv[:, 1] > -h) & (uv[:, 1] < 2 * h)
    # Split the closed polyline into runs of consecutive visible points.
    idx = np.flatnonzero(ok)
    if idx.size < 2:
        return
    breaks = np.flatnonzero(np.diff(idx) > 1) + 1
    for seg in np.split(idx, breaks):
        if seg.size >= 2:
            pts = np.round(uv[seg] * 16).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA, shift=4)


def render_sheet(shard: LabeledShard, index: int, track: object | None) -> np.ndarray:
    """One sheet (BGR uint8) for frame ``index`` of an open labelled shard."""
    from costmap_data.drawing import caption, legend, scale_bar
    from costmap_data.geometry.homography import project_ground
    from costmap_data.geometry.rotations import invert_se3
    from costmap_data.geometry.topdown import TopdownGrid
    from costmap_data.imaging import decode_image

    attrs = shard.attrs
    in_w, in_h = attrs.input_size
    camera = attrs.input_camera(shard.path)
    if attrs.base_T_camera is None:
        raise InputError("labelled shard has no base_T_camera root attribute", path=shard.path,
                         hint="re-run costmap-data label")
    base_T_camera = attrs.base_T_camera
    image = decode_image(shard.image_bytes(index), (in_w, in_h))
    map_T_base = shard.pose(index)
    camera_T_map = invert_se3(map_T_base @ base_T_camera)
    if track is not None:
        for line, colour in ((track.inner, BOUNDARY), (track.outer, BOUNDARY),  # type: ignore[attr-defined]
                             (track.centerline(0.1), CENTRE)):  # type: ignore[attr-defined]
            pts = np.vstack([line, line[:1]])
            uv, valid = project_ground(camera, camera_T_map, pts)
            _polylines(image, uv, valid, colour)
    ip = _colour(shard.target_row("imageplane", index), (in_w, in_h))
    td_arr = shard.target_row("topdown", index)
    th, tw = td_arr.shape
    scale = in_h / th
    td = _colour(td_arr, (int(round(tw * scale)), in_h))
    # Field of view: top-down pixels whose ground point the camera sees inside the image.
    grid = TopdownGrid(tw, th, attrs.td_resolution)
    base_pts = grid.base_points().reshape(-1, 2)
    camera_T_base = invert_se3(base_T_camera)
    uv, valid = project_ground(camera, camera_T_base, base_pts)
    inside = valid & (uv[:, 0] >= 0) & (uv[:, 0] <= in_w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= in_h - 1)
    fov = cv2.resize(inside.reshape(th, tw).astype(np.uint8), (td.shape[1], td.shape[0]),
                     interpolation=cv2.INTER_NEAREST)
    contours, _ = cv2.findContours(fov, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(td, contours, -1, FOV, 2)
    scale_bar(td, attrs.td_resolution / scale)
    legend(td, [(FOV, "camera field of view")])
    if track is not None:
        legend(image, [(BOUNDARY, "surveyed boundaries"), (CENTRE, "centreline")])
    else:
        legend(image, [((0, 0, 200), "survey not found: no overlay")], swatch="box")
    caption(image, f"camera + projected survey ({shard.path.parent.name} #{index})")
    caption(ip, "image-plane target (cost 0 black to 1 white)")
    caption(td, "top-down target + FOV")
    return np.hstack([image, ip, td])


BOUNDARY = (0, 0, 255)
CENTRE = (0, 255, 0)
FOV = (0, 140, 255)


def show(data_dir: Path, out_dir: Path, runs: list[str] | None = None, frames: int = 4,
         progress: Callable[[str, int, int], None] | None = None) -> ShowResult:
    """Write ``frames`` evenly spaced sheets per labelled run (all runs, or ``runs``) into ``out_dir``;
    ``progress(run, done, total)`` after each sheet."""
    from costmap_data.io import atomic_path
    from costmap_data.label.dataset import open_labeled
    from costmap_data.paths import recorded_input
    from costmap_data.shards import layout
    from costmap_data.shards.reader import list_shards
    from costmap_data.track import builtin_track, load_survey

    labeled = Path(data_dir) / "labeled"
    available = sorted(p.name for p in labeled.iterdir() if p.is_dir() and not p.name.startswith(".")) \
        if labeled.is_dir() else []
    if not available:
        raise InputError("no labelled runs", path=labeled, hint="run `costmap-data label` first")
    chosen = runs or available
    missing = [r for r in chosen if r not in available]
    if missing:
        raise InputError(f"no labelled run(s) {', '.join(missing)}; available: {', '.join(available)}",
                         path=labeled)
    result = ShowResult(sheets={})
    track_cache: dict[str, object | None] = {}
    for run in chosen:
        shards = list_shards(labeled / run, layout.SHARD)
        refs: list[tuple[Path, int]] = []
        for path in shards:
            with open_labeled(path) as shard:
                refs.extend((path, i) for i in range(shard.frames))
        if not refs:
            continue
        pick = np.unique(np.linspace(0, len(refs) - 1, min(frames, len(refs))).astype(int))
        result.sheets[run] = []
        for k in pick:
            path, i = refs[k]
            with open_labeled(path) as shard:
                survey = shard.attrs.survey
                if survey not in track_cache:
                    found = None if survey == "builtin" else recorded_input(survey, data_dir, "survey", path)
                    track_cache[survey] = builtin_track() if survey == "builtin" else \
                        load_survey(found).track if found is not None else None
                sheet = render_sheet(shard, i, track_cache[survey])
            target = Path(out_dir) / f"{run}_{k:05d}.png"
            with atomic_path(target) as tmp:
                ok, buf = cv2.imencode(".png", sheet)
                tmp.write_bytes(buf.tobytes())
            result.sheets[run].append(target)
            if progress is not None:
                progress(run, len(result.sheets[run]), len(pick))
    return result
