"""WGS84 <-> local ENU through pyproj: round trip and agreement with the textbook ECEF -> ENU formulas."""

from __future__ import annotations

import numpy as np
import pytest

from costmap_data.geometry.geodesy import CCRF_DATUM, MARIETTA_DATUM, Datum, GeodesyError, LocalENU

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563


def ecef(lat_deg: np.ndarray, lon_deg: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Geodetic -> ECEF, textbook formulas (prime vertical radius N)."""
    e2 = WGS84_F * (2.0 - WGS84_F)
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    return np.stack(
        [
            (n + h) * np.cos(lat) * np.cos(lon),
            (n + h) * np.cos(lat) * np.sin(lon),
            (n * (1.0 - e2) + h) * np.sin(lat),
        ],
        axis=-1,
    )


def enu_reference(datum: Datum, lat: np.ndarray, lon: np.ndarray, h: np.ndarray) -> np.ndarray:
    """ECEF difference rotated into the datum's ENU axes."""
    lat0, lon0 = np.radians(datum.lat), np.radians(datum.lon)
    rot = np.array(
        [
            [-np.sin(lon0), np.cos(lon0), 0.0],
            [-np.sin(lat0) * np.cos(lon0), -np.sin(lat0) * np.sin(lon0), np.cos(lat0)],
            [np.cos(lat0) * np.cos(lon0), np.cos(lat0) * np.sin(lon0), np.sin(lat0)],
        ]
    )
    d = ecef(lat, lon, h) - ecef(np.array(datum.lat), np.array(datum.lon), np.array(datum.alt))
    return d @ rot.T


def area_points(datum: Datum, half_size_m: float = 250.0, n: int = 21) -> tuple[np.ndarray, ...]:
    """A grid of WGS84 points covering ``2 * half_size_m`` square around the datum, heights -20..+30 m."""
    dlat = half_size_m / 111_000.0
    dlon = half_size_m / (111_000.0 * np.cos(np.radians(datum.lat)))
    lat, lon = np.meshgrid(
        np.linspace(datum.lat - dlat, datum.lat + dlat, n), np.linspace(datum.lon - dlon, datum.lon + dlon, n)
    )
    h = datum.alt + np.linspace(-20.0, 30.0, lat.size).reshape(lat.shape)
    return lat, lon, h


@pytest.mark.parametrize("datum", [MARIETTA_DATUM, CCRF_DATUM, Datum(-45.0, 170.0, 12.0)])
def test_matches_textbook_ecef_to_enu_within_1mm_over_500m(datum: Datum) -> None:
    lat, lon, h = area_points(datum)
    e, n, u = LocalENU(datum).to_enu(lat, lon, h)
    ref = enu_reference(datum, lat, lon, h)
    assert e.shape == lat.shape
    assert np.abs(e.max() - e.min()) > 490.0 and np.abs(n.max() - n.min()) > 490.0  # the area is really 500 m
    err = np.sqrt((e - ref[..., 0]) ** 2 + (n - ref[..., 1]) ** 2 + (u - ref[..., 2]) ** 2)
    assert err.max() <= 1e-3


@pytest.mark.parametrize("datum", [MARIETTA_DATUM, CCRF_DATUM])
def test_round_trip_wgs84_map_wgs84_within_1mm(datum: Datum) -> None:
    lat, lon, h = area_points(datum)
    conv = LocalENU(datum)
    lat2, lon2, h2 = conv.to_wgs84(*conv.to_enu(lat, lon, h))
    # Convert angular differences to metres on the ground.
    north_m = np.radians(lat2 - lat) * 6_371_000.0
    east_m = np.radians(lon2 - lon) * 6_371_000.0 * np.cos(np.radians(lat))
    assert np.sqrt(north_m**2 + east_m**2 + (h2 - h) ** 2).max() <= 1e-3


def test_map_to_wgs84_to_map_round_trip() -> None:
    conv = LocalENU(MARIETTA_DATUM)
    e = np.linspace(-250.0, 250.0, 11)
    n = np.linspace(250.0, -250.0, 11)
    u = np.linspace(-3.0, 3.0, 11)
    e2, n2, u2 = conv.to_enu(*conv.to_wgs84(e, n, u))
    assert np.max(np.abs(np.stack([e2 - e, n2 - n, u2 - u]))) <= 1e-6


def test_origin_axes_and_scale() -> None:
    conv = LocalENU(MARIETTA_DATUM)
    e, n, u = conv.to_enu(MARIETTA_DATUM.lat, MARIETTA_DATUM.lon, MARIETTA_DATUM.alt)
    assert abs(float(e)) < 1e-9 and abs(float(n)) < 1e-9 and abs(float(u)) < 1e-9
    # 0.001 deg of latitude is ~110.9 m north at 33.8 deg; longitude gives east; both curve slightly down.
    e, n, u = conv.to_enu(MARIETTA_DATUM.lat + 0.001, MARIETTA_DATUM.lon, 0.0)
    assert abs(float(e)) < 1e-6 and 110.8 < float(n) < 111.0 and -2e-3 < float(u) < 0
    e, n, u = conv.to_enu(MARIETTA_DATUM.lat, MARIETTA_DATUM.lon + 0.001, 0.0)
    assert 92.5 < float(e) < 92.8 and abs(float(n)) < 1e-3


def test_shapes_broadcast_and_nan_propagates() -> None:
    conv = LocalENU(MARIETTA_DATUM)
    e, n, u = conv.to_enu(np.array([[33.7745, np.nan]]), -84.405, 0.0)
    assert e.shape == (1, 2) and np.isfinite(e[0, 0]) and np.isnan(e[0, 1]) and np.isnan(u[0, 1])
    lat, lon, alt = conv.to_wgs84(0.0, 0.0)
    assert lat.shape == () and abs(float(lat) - MARIETTA_DATUM.lat) < 1e-12


def test_datum_validation_and_dict_round_trip() -> None:
    with pytest.raises(GeodesyError, match="latitude"):
        Datum(91.0, 0.0)
    with pytest.raises(GeodesyError, match="finite"):
        Datum(float("nan"), 0.0)
    with pytest.raises(GeodesyError, match="lat"):
        Datum.from_dict({"lon": 1.0})
    assert Datum.from_dict(CCRF_DATUM.to_dict()) == CCRF_DATUM
    d32 = Datum(np.float32(33.5), np.int64(-84), "12.5")  # numpy scalars and numeric strings become floats
    assert type(d32.lat) is float and d32 == Datum(33.5, -84.0, 12.5)
    with pytest.raises(GeodesyError, match="three numbers"):
        Datum("north", 0.0)
    assert Datum.from_dict({"latitude": 1.5, "longitude": 2.5}) == Datum(1.5, 2.5, 0.0)
    with pytest.raises(GeodesyError, match="latitude outside"):
        LocalENU(MARIETTA_DATUM).to_enu(95.0, 0.0, 0.0)
