"""Errors of the track package: every malformed survey, boundary or cost map file raises one of these."""

from __future__ import annotations

from costmap_data.errors import InputFileError


class TrackError(InputFileError):
    """A track survey or cost map cannot be used (base class of the track package's errors)."""


class TrackFileError(TrackError):
    """A survey or cost map file is missing, of an unknown type, or lacks keys / has wrong shapes."""


class BoundaryError(TrackError):
    """A track boundary is degenerate, unclosed, self-intersecting, or the two boundaries cross."""


class GeoJSONError(TrackFileError):
    """A GeoJSON survey is not a FeatureCollection with inner and outer boundaries in WGS84 lon/lat."""
