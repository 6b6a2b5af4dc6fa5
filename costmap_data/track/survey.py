"""Reading and writing surveys: boundary ``.npz``, GeoJSON, AutoRally cost maps; :func:`load_survey` takes any.

GeoJSON survey (RFC 7946, WGS84 lon/lat[/ellipsoidal height]) as written by :func:`write_geojson`::

    {"type": "FeatureCollection",
     "properties": {"name": ..., "datum": {"lat": .., "lon": .., "alt": ..}, "frame": "map (local ENU at datum)"},
     "features": [
       {"type": "Feature", "properties": {"role": "inner"}, "geometry": {"type": "LineString", ...}},
       {"type": "Feature", "properties": {"role": "outer"}, "geometry": {"type": "LineString", ...}},
       {"type": "Feature", "properties": {"role": "surface"}, "geometry": {"type": "Polygon", [outer, inner]}}]}

LineStrings are closed (first position repeated at the end). On reading, the boundaries come from features
with ``role`` inner/outer (LineString or Polygon exterior ring), or else from one Polygon whose exterior ring is
the outer boundary and whose single hole is the inner one. The datum is read from the collection's
``properties.datum`` (or any feature's ``properties.datum``). **A GeoJSON without a datum** is accepted: the
datum is then the mean longitude/latitude of the outer boundary's vertices at height 0 (or their mean height),
which keeps the ``map`` frame centred on the track; :attr:`Survey.notes` says so. Nothing else depends on where
the datum is, as long as GPS fixes are converted with the same datum (``Survey.datum``).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from costmap_data.geometry.geodesy import MARIETTA_DATUM, Datum, GeodesyError, LocalENU
from costmap_data.track.costmap import CostMap
from costmap_data.track.errors import BoundaryError, GeoJSONError, TrackFileError
from costmap_data.track.rasterize import rasterize_track
from costmap_data.track.track import Track

BOUNDARY_KEY_LAYOUTS = (("arr_0", "arr_1", "arr_2", "arr_3"), ("X_in", "Y_in", "X_out", "Y_out"))
"""Key layouts of AutoRally's ``track_boundaries.npz``: inner x, inner y, outer x, outer y."""

GEOJSON_SUFFIXES = (".geojson", ".json")
SURVEY_GEOJSON = "track.geojson"
SURVEY_COSTMAP = "costmap.npz"


@dataclass(eq=False)
class Survey:
    """A surveyed track ready to use: its cost map in ``map``, and the boundaries and datum when known.

    ``track`` is ``None`` when only a cost map was given; ``datum`` is ``None`` when the frame is known only in
    local metres (boundary ``.npz``, cost maps). ``source`` says what it was read from; ``notes`` lists any
    assumption made while reading (derived datum, trimmed ends).
    """

    track: Track | None
    costmap: CostMap
    datum: Datum | None
    source: str
    notes: tuple[str, ...] = field(default=())

    def enu(self) -> LocalENU:
        """The WGS84 <-> ``map`` converter of this survey (raises when the survey has no datum)."""
        if self.datum is None:
            raise TrackFileError(
                f"survey {self.source} has no WGS84 datum, so GPS fixes cannot be placed in its map frame",
                hint="use a GeoJSON survey (it carries its datum) or the builtin track",
            )
        return LocalENU(self.datum)


def _wrap_boundary(err: BoundaryError, path: Path) -> BoundaryError:
    return BoundaryError(err.message, path=path)


def _load_boundaries_npz(path: Path, arrays: dict[str, np.ndarray]) -> Track:
    for keys in BOUNDARY_KEY_LAYOUTS:
        if all(k in arrays for k in keys):
            break
    else:
        raise TrackFileError(
            f"boundary file lacks keys; found {sorted(arrays)}", path=path,
            hint="expected arr_0..arr_3 or X_in, Y_in, X_out, Y_out (inner x, inner y, outer x, outer y)",
        )
    cols = []
    for key in keys:
        arr = np.asarray(arrays[key])
        if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.number):
            raise TrackFileError(f"{key} must be a 1-D numeric array, got {arr.dtype} shape {arr.shape}", path=path)
        cols.append(arr.astype(np.float64))
    for a, b, what in ((0, 1, "inner"), (2, 3, "outer")):
        if cols[a].shape != cols[b].shape:
            raise TrackFileError(
                f"{what} x ({keys[a]}, {cols[a].size}) and y ({keys[b]}, {cols[b].size}) differ in length", path=path
            )
    try:
        return Track(np.column_stack(cols[:2]), np.column_stack(cols[2:]), name=path.stem, datum=None)
    except BoundaryError as err:
        raise _wrap_boundary(err, path) from err


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: np.asarray(data[k]) for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise TrackFileError(f"not a readable .npz file: {err}", path=path) from err


def _is_costmap(arrays: dict[str, np.ndarray]) -> bool:
    return "channel0" in arrays and "xBounds" in arrays


# -- GeoJSON -------------------------------------------------------------------------------------------------
def write_geojson(track: Track, path: Path, datum: Datum | None = None) -> None:
    """Write ``track`` as a GeoJSON survey in WGS84 lon/lat/height around ``datum``, atomically.

    ``datum`` defaults to ``track.datum``, or :data:`MARIETTA_DATUM` when the track has none.
    Coordinates are written at full double precision (well below 1 mm).
    """
    from costmap_data.io import atomic_write_text

    if datum is None:
        datum = track.datum or MARIETTA_DATUM
    enu = LocalENU(datum)

    def ring(points: np.ndarray) -> list[list[float]]:
        pts = np.vstack([points, points[:1]])
        lat, lon, alt = enu.to_wgs84(pts[:, 0], pts[:, 1], np.zeros(len(pts)))
        return [[float(a), float(b), float(c)] for a, b, c in zip(lon, lat, alt, strict=True)]

    inner, outer = ring(track.inner), ring(track.outer)
    doc = {
        "type": "FeatureCollection",
        "properties": {
            "name": track.name,
            "datum": datum.to_dict(),
            "frame": "map: local ENU (east, north, up) at the datum, WGS84 ellipsoidal heights",
            "generator": "costmap-data",
        },
        "features": [
            {"type": "Feature", "properties": {"role": role}, "geometry": {"type": "LineString", "coordinates": c}}
            for role, c in (("inner", inner), ("outer", outer))
        ]
        + [
            {
                "type": "Feature",
                "properties": {"role": "surface"},
                "geometry": {"type": "Polygon", "coordinates": [outer, inner[::-1]]},
            },
        ],
    }
    atomic_write_text(Path(path), json.dumps(doc, indent=1) + "\n")


def _positions(coords: Any, where: str, path: Path) -> np.ndarray:
    try:
        arr = np.array(coords, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise GeoJSONError(f"{where}: coordinates are not a list of [lon, lat(, alt)] numbers", path=path) from err
    if arr.ndim != 2 or arr.shape[1] not in (2, 3) or len(arr) < 3:
        raise GeoJSONError(f"{where}: expected >= 3 positions [lon, lat(, alt)], got shape {arr.shape}", path=path)
    if not np.all(np.isfinite(arr)):
        raise GeoJSONError(f"{where}: coordinates hold non-finite values", path=path)
    if np.any(np.abs(arr[:, 1]) > 90) or np.any(np.abs(arr[:, 0]) > 360):
        raise GeoJSONError(
            f"{where}: positions are not WGS84 [lon, lat] degrees (|lat| <= 90)", path=path,
            hint="GeoJSON stores longitude first; local metres belong in a boundary .npz",
        )
    return arr


def _rings_of(geometry: Any, where: str, path: Path) -> list[np.ndarray]:
    if not isinstance(geometry, dict) or "type" not in geometry:
        raise GeoJSONError(f"{where}: missing geometry", path=path)
    kind = geometry["type"]
    coords = geometry.get("coordinates")
    if kind == "LineString":
        return [_positions(coords, where, path)]
    if kind == "Polygon":
        if not isinstance(coords, list) or not coords:
            raise GeoJSONError(f"{where}: Polygon without rings", path=path)
        return [_positions(r, f"{where} ring {i}", path) for i, r in enumerate(coords)]
    raise GeoJSONError(f"{where}: geometry type {kind!r} is not a LineString or Polygon", path=path)


def read_geojson(path: Path) -> tuple[Track, Datum, tuple[str, ...]]:
    """Read a GeoJSON survey -> ``(track in map, datum, notes)``; see the module docstring for the layout."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise GeoJSONError(f"cannot read GeoJSON: {err}", path=path) from err
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise GeoJSONError("not a GeoJSON FeatureCollection", path=path)
    crs = doc.get("crs")
    if isinstance(crs, dict):
        name = str(crs.get("properties", {}).get("name", ""))
        if name and not any(tag in name.upper() for tag in ("CRS84", "4326", "WGS84", "WGS 84")):
            raise GeoJSONError(f"coordinate reference system {name!r} is not WGS84 lon/lat", path=path)
    features = doc.get("features")
    if not isinstance(features, list):
        raise GeoJSONError("FeatureCollection has no 'features' list", path=path)

    roles: dict[str, np.ndarray] = {}
    polygons: list[list[np.ndarray]] = []
    top_props = doc.get("properties")
    datum_data = top_props.get("datum") if isinstance(top_props, dict) else None
    for i, feat in enumerate(features):
        if not isinstance(feat, dict):
            raise GeoJSONError(f"feature {i} is not an object", path=path)
        props = feat.get("properties") or {}
        if datum_data is None and isinstance(props, dict) and "datum" in props:
            datum_data = props["datum"]
        role = str(props.get("role", "")).lower() if isinstance(props, dict) else ""
        rings = _rings_of(feat.get("geometry"), f"feature {i}", path)
        if role in ("inner", "outer"):
            roles[role] = rings[0]
        elif len(rings) == 2:
            polygons.append(rings)
    if "inner" in roles and "outer" in roles:
        inner_ll, outer_ll = roles["inner"], roles["outer"]
    elif len(polygons) == 1:
        outer_ll, inner_ll = polygons[0]
    else:
        raise GeoJSONError(
            "no inner and outer boundary found", path=path,
            hint="give features with properties.role 'inner' and 'outer', or one Polygon with one hole",
        )

    notes: list[str] = []
    if datum_data is not None:
        try:
            datum = Datum.from_dict(datum_data)
        except GeodesyError as err:
            raise GeoJSONError(f"invalid datum in properties: {err}", path=path) from err
    else:
        alt = float(outer_ll[:, 2].mean()) if outer_ll.shape[1] == 3 else 0.0
        datum = Datum(float(outer_ll[:, 1].mean()), float(outer_ll[:, 0].mean()), alt)
        notes.append(
            f"{path.name} has no datum in its properties; using the outer boundary's mean position "
            f"lat {datum.lat:.9f}, lon {datum.lon:.9f}, alt {datum.alt:.3f} m as the map origin"
        )
    enu = LocalENU(datum)

    def to_map(ll: np.ndarray) -> np.ndarray:
        alt = ll[:, 2] if ll.shape[1] == 3 else np.full(len(ll), datum.alt)
        e, n, _ = enu.to_enu(ll[:, 1], ll[:, 0], alt)
        return np.column_stack([e, n])

    name = str(top_props.get("name", path.stem)) if isinstance(top_props, dict) else path.stem
    try:
        track = Track(to_map(inner_ll), to_map(outer_ll), name=name, datum=datum)
    except BoundaryError as err:
        raise _wrap_boundary(err, path) from err
    return track, datum, tuple(notes)


# -- dispatch ------------------------------------------------------------------------------------------------
def load_track(path: Path) -> Track:
    """Read track boundaries: ``track_boundaries.npz`` (either key layout) or a GeoJSON survey.

    Cost maps hold no boundaries: pass them to :func:`load_survey` instead.
    """
    path = Path(path)
    if not path.exists():
        raise TrackFileError("track file not found", path=path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        arrays = _read_npz(path)
        if _is_costmap(arrays):
            raise TrackFileError(
                "this is an AutoRally cost map, which holds no boundaries", path=path,
                hint="use load_survey() / --survey for cost maps",
            )
        return _load_boundaries_npz(path, arrays)
    if suffix in GEOJSON_SUFFIXES:
        return read_geojson(path)[0]
    raise TrackFileError(
        f"unknown track file type {suffix or '(none)'!r}", path=path,
        hint="use track_boundaries.npz or a .geojson survey",
    )


def builtin_survey(pixels_per_meter: float = 20.0, margin: float = 5.0) -> Survey:
    """The builtin track (Marietta datum) with its cost map."""
    from costmap_data.track.builtin import builtin_track

    track = builtin_track()
    costmap = rasterize_track(track, pixels_per_meter, margin)
    return Survey(track, costmap, track.datum, f"builtin:{track.name}")


def load_survey(path: Path | None, *, pixels_per_meter: float = 20.0, margin: float = 5.0) -> Survey:
    """A survey from anything the project accepts; ``None`` gives the builtin track.

    - ``*.npz`` with ``arr_0..3`` / ``X_in..`` keys: boundaries, rasterised (no datum);
    - ``*.npz`` with ``xBounds``/``channel0``: an AutoRally cost map (no boundaries, no datum);
    - ``*.geojson`` / ``*.json``: a GeoJSON survey, rasterised (datum from the file);
    - ``*.txt``: AutoRally's ``track_data.txt`` cost map;
    - a folder (e.g. ``synth``'s ``OUT/survey/``): ``track.geojson`` plus ``costmap.npz`` when present (the
      cost map is used as is; otherwise the track is rasterised).

    Rasters made here cover the track's bounds plus ``margin`` m at ``pixels_per_meter``.
    """
    if path is None:
        return builtin_survey(pixels_per_meter, margin)
    path = Path(path)
    if not path.exists():
        raise TrackFileError("survey not found", path=path, hint="pass a .geojson, .npz, track_data .txt or folder")
    if path.is_dir():
        return _load_survey_dir(path, pixels_per_meter, margin)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        arrays = _read_npz(path)
        if _is_costmap(arrays):
            return Survey(None, CostMap.from_arrays(arrays, path=path), None, str(path))
        track = _load_boundaries_npz(path, arrays)
        return Survey(track, rasterize_track(track, pixels_per_meter, margin), None, str(path))
    if suffix in GEOJSON_SUFFIXES:
        track, datum, notes = read_geojson(path)
        return Survey(track, rasterize_track(track, pixels_per_meter, margin), datum, str(path), notes)
    if suffix == ".txt":
        return Survey(None, CostMap.from_track_data_txt(path), None, str(path))
    raise TrackFileError(
        f"unknown survey file type {suffix or '(none)'!r}", path=path,
        hint="use a .geojson survey, track_boundaries.npz, an AutoRally cost map .npz or track_data.txt",
    )


def load_survey_geometry(path: Path) -> tuple[Track | None, Datum | None, str]:
    """``(track, datum, source)`` of a survey without its cost raster (what sync needs: boundaries and datum).

    A GeoJSON file, or a folder holding one, is read as :func:`load_survey` reads it but not rasterised (the
    raster is most of a survey's loading time); anything else goes through :func:`load_survey`.
    """
    path = Path(path)
    geo: Path | None = path if path.suffix.lower() in GEOJSON_SUFFIXES and path.is_file() else None
    if path.is_dir():
        candidates = [path / SURVEY_GEOJSON] if (path / SURVEY_GEOJSON).is_file() else sorted(path.glob("*.geojson"))
        geo = candidates[0] if len(candidates) == 1 else None
    if geo is not None:
        track, datum, _notes = read_geojson(geo)
        return track, datum, str(path)
    survey = load_survey(path)
    return survey.track, survey.datum, survey.source


def _load_survey_dir(path: Path, pixels_per_meter: float, margin: float) -> Survey:
    geo = path / SURVEY_GEOJSON
    if not geo.is_file():
        candidates = sorted(path.glob("*.geojson"))
        if len(candidates) != 1:
            cm = path / SURVEY_COSTMAP
            if cm.is_file():
                return Survey(None, CostMap.from_npz(cm), None, str(cm))
            raise TrackFileError(
                f"folder holds no {SURVEY_GEOJSON} (found {len(candidates)} .geojson files)", path=path,
                hint="pass the survey file itself",
            )
        geo = candidates[0]
    track, datum, notes = read_geojson(geo)
    cm_path = path / SURVEY_COSTMAP
    costmap = CostMap.from_npz(cm_path) if cm_path.is_file() else rasterize_track(track, pixels_per_meter, margin)
    return Survey(track, costmap, datum, str(path), notes)


def write_survey(survey: Survey, folder: Path) -> dict[str, Path]:
    """Write ``folder/track.geojson`` (when the survey has a track) and ``folder/costmap.npz``; returns paths."""
    folder = Path(folder)
    out: dict[str, Path] = {}
    if survey.track is not None:
        out["geojson"] = folder / SURVEY_GEOJSON
        write_geojson(survey.track, out["geojson"], survey.datum or survey.track.datum or MARIETTA_DATUM)
    out["costmap"] = folder / SURVEY_COSTMAP
    survey.costmap.save_npz(out["costmap"])
    return out
