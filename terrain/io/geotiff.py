"""GeoTIFF rasters via rasterio: north-up, float32, nodata NaN, CRS kept.

A GeoTIFF stores the upper-left corner and rows top (north) to bottom, our arrays store row 0
in the south, so rows are flipped on the way in and out. The frame's origin, resolution and
CRS string are also written as tags (EMBANK_*), because origin_y = top - rows * res is not
always bit-exact in floating point: with the tags write-then-read returns the same frame.
"""

from __future__ import annotations

import math

import numpy as np

from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.io.errors import CorruptFileError
from embank.terrain.io.limits import DEFAULT_LIMITS, ReadLimits

_TAG_ORIGIN_X = "EMBANK_ORIGIN_X_M"
_TAG_ORIGIN_Y = "EMBANK_ORIGIN_Y_M"
_TAG_RESOLUTION = "EMBANK_RESOLUTION_M"
_TAG_CRS = "EMBANK_CRS"


def geotiff_bytes(elevation: ElevationMap) -> bytes:
    """The map as the bytes of a deflate-compressed (lossless) GeoTIFF."""
    from rasterio.io import MemoryFile

    with MemoryFile() as memory:
        _write(elevation, memory.open)
        return bytes(memory.getbuffer())


def write_geotiff(elevation: ElevationMap, path: str) -> None:
    import rasterio

    _write(elevation, lambda **kw: rasterio.open(path, "w", **kw))


def _write(elevation: ElevationMap, opener) -> None:
    with opener(**geotiff_profile(elevation.frame)) as dst:
        dst.write(np.ascontiguousarray(elevation.z_m[::-1]), 1)
        dst.update_tags(**frame_tags(elevation.frame))


def geotiff_profile(frame: MapFrame) -> dict:
    """rasterio's profile of a map on frame: one float32 band, NaN nodata, lossless deflate."""
    from affine import Affine

    res = frame.resolution_m
    return {
        "driver": "GTiff",
        "width": frame.cols,
        "height": frame.rows,
        "count": 1,
        "dtype": "float32",
        "nodata": float("nan"),
        "crs": frame.crs,
        "transform": Affine(res, 0.0, frame.origin_x_m, 0.0, -res, frame.max_y_m),
        "compress": "deflate",
        "predictor": 3,  # floating-point predictor: still lossless
    }


def frame_tags(frame: MapFrame) -> dict[str, str]:
    """The EMBANK_* tags that give the frame back exactly on reading."""
    tags = {
        _TAG_ORIGIN_X: repr(frame.origin_x_m),
        _TAG_ORIGIN_Y: repr(frame.origin_y_m),
        _TAG_RESOLUTION: repr(frame.resolution_m),
    }
    if frame.crs is not None:
        tags[_TAG_CRS] = frame.crs
    return tags


def read_geotiff(path: str, *, name: str, limits: ReadLimits = DEFAULT_LIMITS) -> ElevationMap:
    import rasterio
    from rasterio.errors import RasterioIOError

    try:
        with rasterio.open(path) as src:
            return _read(src, name, limits)
    except RasterioIOError as exc:
        raise CorruptFileError(f"{name} is not a readable GeoTIFF ({_first_line(exc)})") from exc


def geotiff_from_bytes(
    data: bytes, *, name: str = "the GeoTIFF data", limits: ReadLimits = DEFAULT_LIMITS
) -> ElevationMap:
    from rasterio.errors import RasterioIOError
    from rasterio.io import MemoryFile

    if not data:
        raise CorruptFileError(f"{name} is empty")
    try:
        with MemoryFile(data) as memory, memory.open() as src:
            return _read(src, name, limits)
    except RasterioIOError as exc:
        raise CorruptFileError(f"{name} is not a readable GeoTIFF ({_first_line(exc)})") from exc


def _read(src, name: str, limits: ReadLimits) -> ElevationMap:
    from rasterio.errors import RasterioIOError

    _check_claims(src, name, limits)
    t = src.transform
    if t.b != 0 or t.d != 0 or t.a <= 0 or t.e >= 0 or not math.isclose(t.a, -t.e, rel_tol=1e-9):
        raise CorruptFileError(
            f"{name} is not a north-up raster with square cells (transform {tuple(t)[:6]})"
        )
    try:
        band = src.read(1, masked=True)
    except RasterioIOError as exc:
        raise CorruptFileError(f"{name} is truncated or damaged ({_first_line(exc)})") from exc
    z = np.ma.filled(band.astype(np.float32), np.nan)
    z[~np.isfinite(z)] = np.nan
    tags = src.tags()
    res = _tagged(tags, _TAG_RESOLUTION, float(t.a), tol=1e-9 * t.a)
    origin_x = _tagged(tags, _TAG_ORIGIN_X, float(t.c), tol=1e-6 * res)
    origin_y = _tagged(tags, _TAG_ORIGIN_Y, float(t.f) - src.height * res, tol=1e-6 * res)
    frame = MapFrame(origin_x, origin_y, res, src.height, src.width, _crs_string(src.crs, tags))
    return ElevationMap(frame, z[::-1])


def _check_claims(src, name: str, limits: ReadLimits) -> None:
    """Size, bands and type from the header, before any pixel is decoded (a 112 KB sparse
    GeoTIFF may claim 30000 x 30000 cells)."""
    limits.check_cells(name, src.height, src.width)
    if src.count != 1:
        raise CorruptFileError(
            f"{name} has {src.count} bands; an elevation GeoTIFF has exactly one (heights)"
        )
    dtype = np.dtype(src.dtypes[0]) if src.dtypes[0] != "complex_int16" else None
    if dtype is None or dtype.kind == "c":
        raise CorruptFileError(
            f"{name} holds complex values ({src.dtypes[0]}); heights must be real numbers"
        )


def _tagged(tags: dict, key: str, computed: float, *, tol: float) -> float:
    """The exact value written in our tag when it agrees with the geotransform."""
    try:
        value = float(tags[key])
    except (KeyError, ValueError):
        return computed
    return value if abs(value - computed) <= tol else computed


def _crs_string(crs, tags: dict) -> str | None:
    if crs is None:
        return None
    from rasterio.crs import CRS

    written = tags.get(_TAG_CRS)
    if written:
        try:
            if CRS.from_user_input(written) == crs:
                return written
        except Exception:  # noqa: BLE001 - a foreign tag: fall back to the file's CRS
            pass
    epsg = crs.to_epsg()
    return f"EPSG:{epsg}" if epsg is not None else crs.to_wkt()


def _first_line(exc: Exception) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
