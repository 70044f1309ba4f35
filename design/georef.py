"""Where a site's files sit on the earth: the local origin, the CRS's name, the latitude and
longitude of a site point (pyproj, imported lazily).

The local origin is the point every local coordinate is measured from: mesh files that hold
float32 store site position - origin, and the .3dm's EarthAnchorPoint ties the origin to its
latitude and longitude. It is a setting of the site (``local_origin``, checked here by
``checked_local_origin``); by default it is the lower-left corner of the site's grid rounded
down to whole metres (z 0), so local coordinates are small, non-negative and the offset is a
round number a person can type into a CAD program.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from embank.design.errors import ExportError, GeoreferenceError
from embank.terrain.frame import MapFrame

WGS84 = "EPSG:4326"


def local_origin_m(
    frame: MapFrame, origin_m: Sequence[float] | None = None
) -> tuple[float, float, float]:
    """(x, y, z) of the site's local origin [m]: origin_m when given (x, y or x, y, z), else
    the grid's lower-left corner rounded down to whole metres at z 0."""
    if origin_m is None:
        return (float(math.floor(frame.origin_x_m)), float(math.floor(frame.origin_y_m)), 0.0)
    return _xyz(origin_m)


def _xyz(origin_m: Sequence[float]) -> tuple[float, float, float]:
    """(x, y, z) of 2 or 3 finite numbers (z 0 when left out); ExportError otherwise."""
    values = [float(v) for v in origin_m]
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise ExportError(f"origin_m must be 2 or 3 finite numbers, got {list(origin_m)!r}")
    return (values[0], values[1], values[2] if len(values) == 3 else 0.0)


MAX_COORDINATE_M = 1e7  # |x|, |y|, |z| of a local origin: no national grid reaches further
AREA_MARGIN_DEG = 0.1  # the area of use's bounds are rounded to hundredths of a degree


def checked_local_origin(origin_m: Sequence[float], crs: str | None) -> tuple[float, float, float]:
    """A local origin to store: 2 or 3 finite numbers within MAX_COORDINATE_M, in the CRS's
    area of use (pyproj's bounds) when the CRS has one; GeoreferenceError naming the limit."""
    origin = _xyz(origin_m)
    if not all(abs(v) <= MAX_COORDINATE_M for v in origin):
        raise GeoreferenceError(
            f"local_origin {list(origin)} lies beyond ±{MAX_COORDINATE_M:.0e} m"
        )
    if crs:
        _check_in_area_of_use(origin, crs)
    return origin


def _check_in_area_of_use(origin: tuple[float, float, float], crs: str) -> None:
    """GeoreferenceError when pyproj places the origin outside the CRS's area of use; a CRS with no
    area of use, or one pyproj cannot take to WGS 84, is not checked."""
    from pyproj import CRS
    from pyproj.exceptions import ProjError

    try:
        area = CRS.from_user_input(crs).area_of_use
        if area is None:
            return
        latitude, longitude = latitude_longitude_deg(crs, origin[0], origin[1])
    except ProjError:
        return
    except ExportError as exc:
        raise GeoreferenceError(f"local_origin: {exc}") from None
    west, south, east, north = area.west, area.south, area.east, area.north
    m = AREA_MARGIN_DEG
    inside_lon = (
        west - m <= longitude <= east + m
        if west <= east  # else the area crosses the antimeridian
        else longitude >= west - m or longitude <= east + m
    )
    if not (inside_lon and south - m <= latitude <= north + m):
        raise GeoreferenceError(
            f"local_origin (E {origin[0]!r}, N {origin[1]!r}) lies at latitude "
            f"{latitude:.4f}, longitude {longitude:.4f}: outside the area of use of {crs} "
            f"(longitude {west}..{east}, latitude {south}..{north})"
        )


def crs_name(crs: str | None) -> str:
    """The CRS's name as pyproj gives it ("CH1903+ / LV95"), the text itself when pyproj cannot
    read it, "site-local" for none."""
    if not crs:
        return "site-local"
    try:
        from pyproj import CRS

        return str(CRS.from_user_input(crs).name)
    except Exception:  # pyproj missing or refusing it: the site's own words
        return crs


def latitude_longitude_deg(crs: str, x_m: float, y_m: float) -> tuple[float, float]:
    """(latitude, longitude) in WGS 84 [deg] of the site point (x_m, y_m) of the CRS."""
    from pyproj import CRS, Transformer

    try:
        source = CRS.from_user_input(crs)
    except Exception as exc:
        raise ExportError(f"crs {crs!r} is not a coordinate reference system pyproj reads") from exc
    to_wgs84 = Transformer.from_crs(source, CRS.from_user_input(WGS84), always_xy=True)
    longitude, latitude = to_wgs84.transform(float(x_m), float(y_m))
    if not (math.isfinite(latitude) and math.isfinite(longitude)):
        raise ExportError(f"({x_m}, {y_m}) of {crs!r} has no latitude and longitude")
    return float(latitude), float(longitude)


def offset_text(origin_m: Sequence[float]) -> str:
    """The offset for a file name: "E2683100-N1247200" (whole metres as integers), with "-Z.."
    only when the origin's z is not 0."""

    def number(v: float) -> str:
        return str(int(v)) if float(v).is_integer() else repr(float(v))

    x, y, z = (float(v) for v in origin_m)
    return f"E{number(x)}-N{number(y)}" + ("" if z == 0 else f"-Z{number(z)}")
