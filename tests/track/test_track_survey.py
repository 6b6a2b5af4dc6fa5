"""Survey loaders and writers: boundary npz (both layouts), GeoJSON round trip, cost maps, folders, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from costmap_data.geometry.geodesy import CCRF_DATUM, MARIETTA_DATUM, LocalENU
from costmap_data.track import (
    BoundaryError,
    CostMap,
    GeoJSONError,
    Track,
    TrackFileError,
    load_survey,
    load_track,
    read_geojson,
    write_geojson,
    write_survey,
)
from tests.track.track_fixtures import annulus_boundaries


@pytest.fixture(scope="module")
def annulus() -> Track:
    return Track(*annulus_boundaries(), name="annulus")


@pytest.mark.parametrize("keys", [("arr_0", "arr_1", "arr_2", "arr_3"), ("X_in", "Y_in", "X_out", "Y_out")])
def test_boundaries_npz_both_key_layouts(tmp_path: Path, keys: tuple[str, ...]) -> None:
    inner, outer = annulus_boundaries()
    path = tmp_path / "track_boundaries.npz"
    np.savez(path, **dict(zip(keys, (inner[:, 0], inner[:, 1], outer[:, 0], outer[:, 1]), strict=True)))
    track = load_track(path)
    assert np.allclose(track.inner, inner) and np.allclose(track.outer, outer)
    assert track.datum is None and track.name == "track_boundaries"
    survey = load_survey(path, pixels_per_meter=5.0, margin=1.0)
    assert survey.track is not None and survey.datum is None and survey.costmap.pixels_per_meter == 5.0
    assert survey.costmap.x_bounds[0] <= outer[:, 0].min() - 1.0


def test_boundaries_npz_errors(tmp_path: Path) -> None:
    inner, outer = annulus_boundaries()
    keys = tmp_path / "keys.npz"
    np.savez(keys, a=inner[:, 0])
    with pytest.raises(TrackFileError, match=r"lacks keys; found \['a'\].*arr_0..arr_3 or X_in"):
        load_track(keys)
    lengths = tmp_path / "lengths.npz"
    np.savez(lengths, arr_0=inner[:, 0], arr_1=inner[:-1, 1], arr_2=outer[:, 0], arr_3=outer[:, 1])
    with pytest.raises(TrackFileError, match=r"inner x \(arr_0, 600\) and y \(arr_1, 599\) differ"):
        load_track(lengths)
    dims = tmp_path / "dims.npz"
    np.savez(dims, arr_0=inner, arr_1=inner[:, 1], arr_2=outer[:, 0], arr_3=outer[:, 1])
    with pytest.raises(TrackFileError, match="arr_0 must be a 1-D numeric array"):
        load_track(dims)
    swapped = tmp_path / "swapped.npz"
    np.savez(swapped, arr_0=outer[:, 0], arr_1=outer[:, 1], arr_2=inner[:, 0], arr_3=inner[:, 1])
    with pytest.raises(BoundaryError, match="swapped") as info:
        load_track(swapped)
    assert str(swapped) in str(info.value)


def test_geojson_round_trip_within_1mm(tmp_path: Path, annulus: Track) -> None:
    path = tmp_path / "track.geojson"
    write_geojson(annulus, path, CCRF_DATUM)
    doc = json.loads(path.read_text())
    assert doc["type"] == "FeatureCollection" and doc["properties"]["datum"] == CCRF_DATUM.to_dict()
    roles = {f["properties"]["role"]: f["geometry"]["type"] for f in doc["features"]}
    assert roles == {"inner": "LineString", "outer": "LineString", "surface": "Polygon"}
    lon, lat = np.array(doc["features"][0]["geometry"]["coordinates"])[:, :2].T
    assert abs(lat.mean() - CCRF_DATUM.lat) < 1e-3 and abs(lon.mean() - CCRF_DATUM.lon) < 1e-3  # really WGS84
    back = load_track(path)
    assert back.datum == CCRF_DATUM and back.name == "annulus"
    assert np.abs(back.inner - annulus.inner).max() < 1e-3 and np.abs(back.outer - annulus.outer).max() < 1e-3
    survey = load_survey(path, pixels_per_meter=5.0)
    assert survey.datum == CCRF_DATUM and survey.notes == ()
    e, n, _ = survey.enu().to_enu(lat, lon, CCRF_DATUM.alt)
    assert np.abs(np.column_stack([e, n])[:-1] - annulus.inner).max() < 1e-3


def test_geojson_polygon_with_hole_and_no_datum(tmp_path: Path, annulus: Track) -> None:
    enu = LocalENU(MARIETTA_DATUM)

    def lonlat(ring: np.ndarray) -> list[list[float]]:
        lat, lon, _ = enu.to_wgs84(ring[:, 0], ring[:, 1], 0.0)
        return np.column_stack([lon, lat]).tolist()

    doc = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "Polygon", "coordinates": [lonlat(annulus.outer), lonlat(annulus.inner)]},
            }
        ],
    }
    path = tmp_path / "plain.geojson"
    path.write_text(json.dumps(doc))
    track, datum, notes = read_geojson(path)
    assert len(notes) == 1 and "no datum" in notes[0]
    # the derived datum is the outer ring's mean position: the map frame is centred on the track
    assert np.abs(track.outer.mean(axis=0)).max() < 0.01
    shift = annulus.outer.mean(axis=0)
    assert np.abs(track.inner - (annulus.inner - shift)).max() < 2e-3
    assert datum.alt == 0.0


def test_geojson_role_polygons_accepted(tmp_path: Path, annulus: Track) -> None:
    path = tmp_path / "written.geojson"
    write_geojson(annulus, path)  # track without datum: Marietta's
    doc = json.loads(path.read_text())
    assert doc["properties"]["datum"] == MARIETTA_DATUM.to_dict()
    for feat in doc["features"][:2]:  # inner and outer as Polygons, datum on a feature instead of the collection
        feat["geometry"] = {"type": "Polygon", "coordinates": [feat["geometry"]["coordinates"]]}
        feat["properties"]["datum"] = doc["properties"].pop("datum", MARIETTA_DATUM.to_dict())
    path.write_text(json.dumps(doc))
    track, datum, notes = read_geojson(path)
    assert datum == MARIETTA_DATUM and notes == ()
    assert np.abs(track.outer - annulus.outer).max() < 1e-3


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"type": "Feature"}, "not a GeoJSON FeatureCollection"),
        ({"type": "FeatureCollection", "features": []}, "no inner and outer boundary found"),
        (
            {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"role": "inner"},
                                                        "geometry": {"type": "Point", "coordinates": [0, 0]}}]},
            "geometry type 'Point' is not a LineString or Polygon",
        ),
        (
            {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"role": "outer"},
             "geometry": {"type": "LineString", "coordinates": [[10, 100], [11, 100], [11, 101]]}}]},
            "not WGS84",
        ),
        (
            {"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:32616"}},
             "features": []},
            "'EPSG:32616' is not WGS84",
        ),
    ],
)
def test_geojson_errors(tmp_path: Path, doc: dict, message: str) -> None:
    path = tmp_path / "bad.geojson"
    path.write_text(json.dumps(doc))
    with pytest.raises(GeoJSONError, match=message):
        load_track(path)


def test_costmap_surveys_txt_npz_and_folder(tmp_path: Path, annulus: Track) -> None:
    cm = CostMap((0.0, 2.0), (0.0, 1.0), 10.0, np.full((10, 20), 0.5, np.float32))
    cm.save_npz(tmp_path / "map.npz")
    s = load_survey(tmp_path / "map.npz")
    assert s.track is None and s.datum is None and s.costmap.shape == (10, 20)
    cm.save_track_data_txt(tmp_path / "track_data.txt")
    s = load_survey(tmp_path / "track_data.txt")
    assert s.track is None and np.allclose(s.costmap.channel0, 0.5)
    with pytest.raises(TrackFileError, match="holds no boundaries"):
        load_track(tmp_path / "map.npz")
    with pytest.raises(TrackFileError, match="has no WGS84 datum"):
        s.enu()
    written = write_survey(s, tmp_path / "only_map")  # a survey without boundaries writes just its cost map
    assert list(written) == ["costmap"]
    assert np.array_equal(load_survey(tmp_path / "only_map").costmap.channel0, s.costmap.channel0)

    full = load_survey(None, pixels_per_meter=5.0)
    assert full.track is not None and full.datum == MARIETTA_DATUM and full.source.startswith("builtin:")
    paths = write_survey(full, tmp_path / "survey")
    assert sorted(p.name for p in paths.values()) == ["costmap.npz", "track.geojson"]
    again = load_survey(tmp_path / "survey")
    assert again.datum == MARIETTA_DATUM and again.track is not None
    assert np.array_equal(again.costmap.channel0, full.costmap.channel0)
    assert np.abs(again.track.outer - full.track.outer).max() < 1e-3


def test_unknown_and_missing_files(tmp_path: Path) -> None:
    odd = tmp_path / "track.csv"
    odd.write_text("1,2\n")
    with pytest.raises(TrackFileError, match="unknown survey file type '.csv'"):
        load_survey(odd)
    with pytest.raises(TrackFileError, match="unknown track file type '.csv'"):
        load_track(odd)
    with pytest.raises(TrackFileError, match="survey not found"):
        load_survey(tmp_path / "nothing.geojson")
    (tmp_path / "empty").mkdir()
    with pytest.raises(TrackFileError, match="folder holds no track.geojson"):
        load_survey(tmp_path / "empty")
