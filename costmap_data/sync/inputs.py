"""Reading one raw run (``DATA/raw/<run>/``) into arrays for the sync stage, and the survey and rig it needs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.errors import InputError, SyncError
from costmap_data.types import F64, I64


@dataclass
class RawRun:
    """One run's camera stamps (sorted rows of the raw-frames shard set) and sensor series (group -> arrays)."""

    run: str
    raw_dir: Path
    frame_shards: list[Path]
    shard_rows: list[int]
    stamp_ns: I64
    header_ns: I64
    log_ns: I64
    series: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def inputs(self) -> list[Path]:
        """Files the run was read from (for the shard's provenance)."""
        return [self.raw_dir / "series.h5", *self.frame_shards]

    def images(self, start: int, stop: int) -> list[bytes]:
        """Encoded image bytes of global frame rows ``[start, stop)`` across the shards."""
        from costmap_data.shards.layout import RAW_FRAMES
        from costmap_data.shards.reader import open_shard

        out: list[bytes] = []
        offset = 0
        for path, rows in zip(self.frame_shards, self.shard_rows, strict=True):
            lo, hi = max(start - offset, 0), min(stop - offset, rows)
            if lo < hi:
                with open_shard(path, RAW_FRAMES) as shard:
                    data = shard.read("image", slice(lo, hi))
                out.extend(data if isinstance(data, list) else [data])
            offset += rows
        return out


def load_raw_run(raw_dir: Path) -> RawRun:
    """Read the camera stamps of every raw-frames shard and every group of ``series.h5`` in ``raw_dir``."""
    from costmap_data.shards.layout import FRAMES, RAW_FRAMES, RAW_SERIES, SERIES
    from costmap_data.shards.reader import list_shards, open_shard

    raw_dir = Path(raw_dir)
    series_path = raw_dir / SERIES
    if not series_path.is_file():
        raise InputError("no series.h5 in this raw run", path=raw_dir, hint="run costmap-data extract first")
    shards = list_shards(raw_dir, FRAMES)
    if not shards:
        raise InputError("no raw-frames shards (frames-00000.h5 …) in this raw run", path=raw_dir,
                         hint="the run has no camera topic, or extract did not finish: re-run extract")
    stamps, headers, logs, rows = [], [], [], []
    for p in shards:
        with open_shard(p, RAW_FRAMES) as shard:
            stamps.append(np.asarray(shard["stamp_ns"][:], dtype=np.int64))
            headers.append(np.asarray(shard["header_stamp_ns"][:], dtype=np.int64))
            logs.append(np.asarray(shard["log_time_ns"][:], dtype=np.int64))
            rows.append(len(stamps[-1]))
    series: dict[str, dict[str, Any]] = {}
    with open_shard(series_path, RAW_SERIES) as shard:
        for name in shard.keys():
            group = shard.group(name)
            import h5py

            series[name] = {k: v[()] for k, v in group.items() if isinstance(v, h5py.Dataset)}
            series[name]["_attrs"] = {k: group.attrs[k] for k in group.attrs}
    return RawRun(raw_dir.name, raw_dir, shards, rows, np.concatenate(stamps), np.concatenate(headers),
                  np.concatenate(logs), series)


@dataclass(frozen=True)
class SurveyInfo:
    """What sync needs from the survey: the datum of ``map`` and the track's boundary rings (K, 2) in ``map``."""

    datum: Any
    rings: list[F64]
    source: Path | None = None
    """The survey file or folder it was read from."""

    @property
    def bounds(self) -> F64 | None:
        """``[[xmin, ymin], [xmax, ymax]]`` of the rings, or None without rings."""
        if not self.rings:
            return None
        pts = np.concatenate(self.rings)
        return np.array([pts.min(0), pts.max(0)])


def load_survey_info(path: Path | None) -> SurveyInfo:
    """Load the survey's boundaries and datum (:func:`costmap_data.track.survey.load_survey_geometry`, no cost
    raster); refuse one without a datum."""
    from costmap_data.track.survey import load_survey_geometry

    if path is None:
        raise SyncError("sync needs a survey with a GPS datum", hint="pass --survey")
    track, datum, _source = load_survey_geometry(Path(path))  # boundaries and datum: sync needs no cost raster
    if datum is None:
        raise SyncError("the survey has no GPS datum, so GPS fixes cannot be put into its map frame", path=path,
                        hint="use a survey with a datum (lat0, lon0, h0), e.g. the GeoJSON written by synth")
    rings = [] if track is None else [np.asarray(r, dtype=np.float64)[:, :2] for r in (track.inner, track.outer)]
    return SurveyInfo(datum, rings, Path(path))


@dataclass(frozen=True)
class RigInfo:
    """Lever arm of the GPS antenna ``base_p_gps`` (3,) m, ``imu_R_base`` and ``base_R_camera`` (optical frame,
    None when unknown) (3, 3) from the extrinsics."""

    base_p_gps: F64
    imu_R_base: F64
    source: str
    base_R_camera: F64 | None = None


def load_rig_info(path: Path | None) -> RigInfo:
    """Read ``T_base_gps`` and ``T_base_imu`` from the extrinsics YAML, or identities when ``path`` is None."""
    if path is None:
        return RigInfo(np.zeros(3), np.eye(3), "none (GPS antenna assumed at base_link, IMU aligned)")
    from costmap_data.geometry.rig import load_extrinsics

    ext = load_extrinsics(Path(path))
    return RigInfo(ext["T_base_gps"][:3, 3].copy(), ext["T_base_imu"][:3, :3].T.copy(), str(path),
                   ext["T_base_camera"][:3, :3].copy())
