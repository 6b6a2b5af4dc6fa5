"""WGS84 <-> the survey's local ENU frame (``map``), through pyproj.

The ``map`` frame of the project is a local East-North-Up frame whose origin is the survey's datum point
(latitude, longitude, ellipsoidal height on WGS84). The conversion is exact (no flat-earth shortcut): geodetic
coordinates go to Earth-centred Earth-fixed cartesian coordinates (PROJ ``cart``) and from there to the
topocentric frame at the datum (PROJ ``topocentric``), in one PROJ pipeline::

    +proj=pipeline +step +proj=cart +ellps=WGS84
                   +step +proj=topocentric +ellps=WGS84 +lat_0=LAT +lon_0=LON +h_0=ALT

Units: degrees for latitude/longitude, metres for heights and ENU coordinates. Heights are ellipsoidal (what a
GNSS receiver reports as ``NavSatFix.altitude``), not above mean sea level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from costmap_data.errors import CostmapDataError


class GeodesyError(CostmapDataError):
    """A datum or a coordinate given to the WGS84 <-> ENU conversion is impossible (NaN, latitude > 90 deg)."""


@dataclass(frozen=True)
class Datum:
    """The origin of a local ENU frame: WGS84 latitude and longitude in degrees, ellipsoidal height in metres."""

    lat: float
    lon: float
    alt: float = 0.0

    def __post_init__(self) -> None:
        values = (self.lat, self.lon, self.alt)
        try:
            lat, lon, alt = (float(v) for v in values)
        except (TypeError, ValueError) as err:
            raise GeodesyError(f"datum {values} must be three numbers (lat deg, lon deg, alt m)") from err
        if isinstance(self.lat, bool) or not all(math.isfinite(v) for v in (lat, lon, alt)):
            raise GeodesyError(f"datum {values} must be three finite numbers (lat deg, lon deg, alt m)")
        object.__setattr__(self, "lat", lat)
        object.__setattr__(self, "lon", lon)
        object.__setattr__(self, "alt", alt)
        if not -90.0 <= self.lat <= 90.0:
            raise GeodesyError(f"datum latitude {self.lat} is outside [-90, 90] degrees")
        if not -180.0 <= self.lon <= 360.0:
            raise GeodesyError(f"datum longitude {self.lon} is outside [-180, 360] degrees")

    def to_dict(self) -> dict[str, float]:
        """``{"lat": .., "lon": .., "alt": ..}`` as written into survey files."""
        return {"lat": float(self.lat), "lon": float(self.lon), "alt": float(self.alt)}

    @classmethod
    def from_dict(cls, data: Any) -> Datum:
        """Read ``{"lat", "lon"[, "alt"]}`` (also accepts ``latitude``/``longitude``/``altitude``)."""
        if not isinstance(data, dict):
            raise GeodesyError(f"datum must be a mapping with lat, lon[, alt]; got {type(data).__name__}")
        keys = {k.lower(): v for k, v in data.items()}
        lat = keys.get("lat", keys.get("latitude"))
        lon = keys.get("lon", keys.get("longitude"))
        alt = keys.get("alt", keys.get("altitude", keys.get("h", 0.0)))
        if lat is None or lon is None:
            raise GeodesyError(f"datum {data!r} lacks 'lat' and/or 'lon'")
        try:
            return cls(float(lat), float(lon), float(alt))
        except (TypeError, ValueError) as err:
            raise GeodesyError(f"datum {data!r} has non-numeric values") from err


MARIETTA_DATUM = Datum(33.774497, -84.405001, 0.0)
"""AutoRally's Marietta test track reference point (the simulator's origin)."""

CCRF_DATUM = Datum(33.9111190465, -84.529998023, 297.544)
"""AutoRally's CCRF track reference point."""


def _pipeline(datum: Datum) -> str:
    return (
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={datum.lat!r} +lon_0={datum.lon!r} +h_0={datum.alt!r}"
    )


class LocalENU:
    """Converter between WGS84 (lat, lon, ellipsoidal height) and the local ENU frame at ``datum``.

    Inputs may be scalars or arrays of any (broadcastable) shape; outputs are float64 arrays of the broadcast
    shape. Non-finite inputs give non-finite outputs (NaN) rather than an error, so a series with gaps converts.
    """

    def __init__(self, datum: Datum) -> None:
        from pyproj import Transformer

        self.datum = datum
        self.pipeline = _pipeline(datum)
        self._transformer = Transformer.from_pipeline(self.pipeline)

    def __repr__(self) -> str:
        return f"LocalENU({self.datum!r})"

    def to_enu(self, lat: Any, lon: Any, alt: Any = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """WGS84 ``lat``, ``lon`` (deg), ``alt`` (m, ellipsoidal) -> ``(east, north, up)`` in metres."""
        lat_a, lon_a, alt_a = np.broadcast_arrays(
            np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64), np.asarray(alt, dtype=np.float64)
        )
        finite = np.isfinite(lat_a)
        if np.any(np.abs(lat_a[finite]) > 90.0):
            raise GeodesyError(f"latitude outside [-90, 90] degrees (max |lat| {np.abs(lat_a[finite]).max()})")
        e, n, u = self._transformer.transform(
            np.ascontiguousarray(lon_a, dtype=np.float64).copy(),
            np.ascontiguousarray(lat_a, dtype=np.float64).copy(),
            np.ascontiguousarray(alt_a, dtype=np.float64).copy(),
            errcheck=False,
        )
        return _clean(e, lat_a.shape), _clean(n, lat_a.shape), _clean(u, lat_a.shape)

    def to_wgs84(self, e: Any, n: Any, u: Any = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local ``(east, north, up)`` in metres -> WGS84 ``(lat, lon, alt)`` (deg, deg, m ellipsoidal)."""
        from pyproj.enums import TransformDirection

        e_a, n_a, u_a = np.broadcast_arrays(
            np.asarray(e, dtype=np.float64), np.asarray(n, dtype=np.float64), np.asarray(u, dtype=np.float64)
        )
        lon, lat, alt = self._transformer.transform(
            np.ascontiguousarray(e_a, dtype=np.float64).copy(),
            np.ascontiguousarray(n_a, dtype=np.float64).copy(),
            np.ascontiguousarray(u_a, dtype=np.float64).copy(),
            direction=TransformDirection.INVERSE,
            errcheck=False,
        )
        return _clean(lat, e_a.shape), _clean(lon, e_a.shape), _clean(alt, e_a.shape)


def _clean(values: Any, shape: tuple[int, ...]) -> np.ndarray:
    """pyproj returns ``inf`` for failed points; the project uses NaN for 'no value'."""
    out = np.asarray(values, dtype=np.float64).reshape(shape)
    return np.where(np.isfinite(out), out, np.nan)
