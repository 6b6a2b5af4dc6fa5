"""The surveyed track: boundaries (:class:`Track`), AutoRally cost maps (:class:`CostMap`), their files, the
builtin Marietta-like track, and :func:`load_survey`, which turns any accepted survey into a cost map in ``map``.

Heavy libraries (scipy, cv2, contourpy, pyproj) are imported inside the functions that need them.
"""

from costmap_data.track.builtin import builtin_track
from costmap_data.track.costmap import COST_CAP, OUTSIDE_COST, CostMap
from costmap_data.track.errors import BoundaryError, GeoJSONError, TrackError, TrackFileError
from costmap_data.track.rasterize import rasterize, rasterize_track, snap_bounds
from costmap_data.track.survey import (
    Survey,
    builtin_survey,
    load_survey,
    load_track,
    read_geojson,
    write_geojson,
    write_survey,
)
from costmap_data.track.track import Track, TrackPosition, WidthStats

__all__ = [
    "COST_CAP",
    "OUTSIDE_COST",
    "BoundaryError",
    "CostMap",
    "GeoJSONError",
    "Survey",
    "Track",
    "TrackError",
    "TrackFileError",
    "TrackPosition",
    "WidthStats",
    "builtin_survey",
    "builtin_track",
    "load_survey",
    "load_track",
    "rasterize",
    "rasterize_track",
    "read_geojson",
    "snap_bounds",
    "write_geojson",
    "write_survey",
]
