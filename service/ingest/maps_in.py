"""Survey uploads -> an ElevationMap on the site's grid, or a MapRejected naming the problem.

Accepted bodies (docs/service.md): map JSON, GeoTIFF, NPY (heights on the site frame) and
point clouds (LAS/LAZ/PLY, gridded on the site frame by the terrain code). A map in another
CRS is reprojected with pyproj: each site cell centre is transformed into the map's CRS and
sampled there (bilinear, NaN-aware); heights are kept as they are (no vertical datum shift).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from embank.service.errors import (
    MapRejected,
    PayloadTooLarge,
    ServiceError,
    UnsupportedMediaType,
)
from embank.service.http.limits import Deadline
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import FrameError, MapFrame
from embank.terrain.io.limits import ReadLimits

CHUNK_POINTS = 1_000_000  # gridding works 24 MB of points at a time, checking its deadline

MEDIA_TYPES = {
    "application/json": "json",
    "image/tiff": "tif",
    "image/geotiff": "tif",
    "application/x-npy": "npy",
    "application/vnd.las": "las",
    "application/vnd.laszip": "laz",
    "application/x-ply": "ply",
    "application/ply": "ply",
}
FORMATS = ("json", "tif", "npy", "las", "laz", "ply")
POINT_FORMATS = ("las", "laz", "ply")
RHINO_FORMAT = "rhino"  # meshes and point clouds from the Hops survey component (rhino_points)


@dataclass(frozen=True)
class DecodedSurvey:
    elevation: ElevationMap
    input_format: str
    reprojected_from: str | None


def upload_format(content_type: str | None, format_param: str | None) -> str:
    """The upload's format from ?format= (wins) or the Content-Type header."""
    if format_param:
        fmt = format_param.lower().lstrip(".")
        fmt = {"tiff": "tif", "geotiff": "tif"}.get(fmt, fmt)
        if fmt not in FORMATS:
            raise UnsupportedMediaType(
                f"format {format_param!r} is not one of {', '.join(FORMATS)}"
            )
        return fmt
    media = (content_type or "").split(";")[0].strip().lower()
    if media not in MEDIA_TYPES:
        raise UnsupportedMediaType(
            f"Content-Type {media or '(none)'!r} is not an upload format; use one of "
            f"{', '.join(MEDIA_TYPES)} or ?format={'|'.join(FORMATS)}"
        )
    return MEDIA_TYPES[media]


SUFFIX_FORMATS = {".json": "json", ".tif": "tif", ".tiff": "tif", ".npy": "npy"} | {
    f".{f}": f for f in POINT_FORMATS
}


def multipart_file(
    body: bytes, content_type: str, *, max_parts: int = 16
) -> tuple[bytes, str | None]:
    """(content, format or None) of the one file part of a multipart/form-data upload.

    The format comes from the part's Content-Type, else its file name's extension; None when
    neither says (the caller then needs ?format=). Raises MapRejected without a file part or
    for a part header over python-multipart's 4,224 bytes, PayloadTooLarge past max_parts
    parts (python-multipart is pure Python: a million empty parts cost seconds of CPU).
    """
    from python_multipart.multipart import MultipartParser, parse_options_header

    boundary = multipart_boundary(content_type)
    parts: list[dict] = []
    header: list[bytes] = [b"", b""]

    def on_part_begin() -> None:
        if len(parts) == max_parts:
            raise _too_many_parts(max_parts)
        parts.append({"headers": {}, "data": []})

    def on_header_field(data: bytes, start: int, end: int) -> None:
        header[0] += data[start:end]

    def on_header_value(data: bytes, start: int, end: int) -> None:
        header[1] += data[start:end]

    def on_header_end() -> None:
        parts[-1]["headers"][header[0].lower()] = header[1]
        header[0], header[1] = b"", b""

    def on_part_data(data: bytes, start: int, end: int) -> None:
        parts[-1]["data"].append(data[start:end])

    try:
        parser = MultipartParser(
            boundary,
            {
                "on_part_begin": on_part_begin,
                "on_header_field": on_header_field,
                "on_header_value": on_header_value,
                "on_header_end": on_header_end,
                "on_part_data": on_part_data,
            },
        )
        parser.write(body)
        parser.finalize()
    except ServiceError:
        raise
    except Exception as exc:  # python-multipart raises its own error types for bad framing
        raise MapRejected(f"the multipart body cannot be read: {exc}") from None
    for part in parts:
        _, disposition = parse_options_header(part["headers"].get(b"content-disposition", b""))
        if b"filename" not in disposition:
            continue
        media = part["headers"].get(b"content-type", b"").decode("latin-1").split(";")[0]
        fmt = MEDIA_TYPES.get(media.strip().lower())
        if fmt is None:
            name = disposition[b"filename"].decode("utf-8", "replace").lower()
            fmt = next((f for sfx, f in SUFFIX_FORMATS.items() if name.endswith(sfx)), None)
        return b"".join(part["data"]), fmt
    raise MapRejected("the multipart upload holds no file part (a field with a filename)")


def multipart_boundary(content_type: str) -> bytes:
    """The boundary of a multipart/form-data Content-Type; UnsupportedMediaType without one."""
    from python_multipart.multipart import parse_options_header

    _, options = parse_options_header(content_type)
    boundary = options.get(b"boundary")
    if not boundary:
        raise UnsupportedMediaType("a multipart/form-data upload needs a boundary parameter")
    return boundary


class PartCounter:
    """Counts the parts of a multipart body as it streams in, on the event loop at memmem
    speed (each part ends with CRLF "--" boundary), so a body of too many parts is refused
    at its first chunk instead of once read and parsed."""

    def __init__(self, content_type: str, max_parts: int):
        self._delimiter = b"\r\n--" + multipart_boundary(content_type)
        self._max_parts = max_parts
        self._tail = b""
        self._ends = 0

    def add(self, chunk: bytes) -> None:
        """Count chunk's part ends; PayloadTooLarge past max_parts parts."""
        edge = len(self._delimiter) - 1  # a delimiter across two chunks is counted once
        self._ends += (self._tail + chunk[:edge]).count(self._delimiter) + chunk.count(
            self._delimiter
        )
        self._tail = chunk[-edge:] if len(chunk) >= edge else (self._tail + chunk)[-edge:]
        if self._ends > self._max_parts:
            raise _too_many_parts(self._max_parts)


def _too_many_parts(max_parts: int) -> PayloadTooLarge:
    return PayloadTooLarge(
        f"the multipart upload has more than {max_parts:,} parts (max_multipart_parts)"
    )


def decode_survey(
    body: bytes,
    fmt: str,
    site_frame: MapFrame,
    *,
    max_cells: int | None = None,
    limits: ReadLimits | None = None,
    deadline: Deadline | None = None,
) -> DecodedSurvey:
    """Decode an upload and put it on the site's grid; raises MapRejected for unusable maps.

    limits bound what a header may claim (max_cells alone: the other limits' defaults);
    deadline is checked between chunks of point-cloud gridding.
    """
    if limits is None:
        limits = ReadLimits() if max_cells is None else ReadLimits(max_cells=max_cells)
    if not body:
        raise MapRejected("the upload body is empty")
    raw = _decode(body, fmt, site_frame, limits=limits, deadline=deadline)
    on_site, reprojected_from = place_on_site(raw, site_frame)
    if not on_site.valid_mask.any():
        if not raw.valid_mask.any():
            raise MapRejected("the map holds no known height: every cell is NaN (unknown)")
        raise MapRejected(
            f"the map's frame (origin {raw.frame.origin_x_m}, {raw.frame.origin_y_m}, "
            f"{raw.frame.rows} x {raw.frame.cols} cells) does not overlap the site"
        )
    return DecodedSurvey(on_site, fmt, reprojected_from)


def _decode(
    body: bytes, fmt: str, site_frame: MapFrame, *, limits: ReadLimits, deadline
) -> ElevationMap:
    if fmt == "json":
        return _decode_json(body, max_cells=limits.max_cells)
    if fmt in (*POINT_FORMATS, RHINO_FORMAT):
        return _grid_point_cloud(body, fmt, site_frame, limits, deadline)
    from embank.terrain.io import TerrainIOError, map_from_bytes

    try:
        elevation = map_from_bytes(
            body, fmt, frame=site_frame if fmt == "npy" else None, limits=limits
        )
    except (TerrainIOError, FrameError) as exc:
        raise MapRejected(f"the {fmt} upload is not a usable map: {exc}") from None
    _check_cells(elevation.frame, limits.max_cells)
    return elevation


def _decode_json(body: bytes, *, max_cells: int) -> ElevationMap:
    from pydantic import ValidationError

    from embank.schemas.maps import MAX_JSON_DEPTH, MapDecodeError, MapPayload

    try:
        payload = MapPayload.model_validate_json(body)
    except ValidationError as exc:
        first = exc.errors()[0]
        if "recursion limit" in first["msg"]:  # pydantic's parser stops at its own depth
            raise MapRejected(
                "the map JSON nests too deeply for the parser (documents may nest at most "
                f"{MAX_JSON_DEPTH} levels)"
            ) from None
        where = ".".join(str(p) for p in first["loc"]) or "body"
        raise MapRejected(f"the map JSON is malformed at {where}: {first['msg']}") from None
    _check_cells(payload.frame, max_cells)
    try:
        return payload.to_domain()
    except (MapDecodeError, FrameError) as exc:
        raise MapRejected(f"the map JSON is malformed: {exc}") from None


def _check_cells(frame, max_cells: int) -> None:
    cells = frame.rows * frame.cols
    if cells > max_cells:
        raise MapRejected(f"the map has {cells:,} cells, over the limit of {max_cells:,} cells")


def _grid_point_cloud(
    body: bytes, fmt: str, site_frame: MapFrame, limits: ReadLimits, deadline
) -> ElevationMap:
    """Grid a LAS/LAZ/PLY upload (or a Rhino survey: service.ingest.rhino_points) on the site
    frame in chunks (memory: the gridder's 8 bytes a point inside the site plus one chunk),
    checking the deadline between chunks.
    The bytes are read in memory: no temporary file, so no server path in any message."""
    from embank.service.ingest.rhino_points import rhino_survey
    from embank.terrain.gridding import DEFAULT_MIN_POINTS, GriddingError, PointGridder
    from embank.terrain.io import TerrainIOError, open_points_bytes

    name = f"the {fmt} upload"
    try:
        if fmt == RHINO_FORMAT:  # site coordinates; a mesh vertex is a surface point
            survey = rhino_survey(body, max_points=limits.max_points)
            least = 1 if survey.has_mesh else DEFAULT_MIN_POINTS
            gridder = PointGridder(site_frame, points_crs=site_frame.crs, min_points=least)
            chunks = survey.chunks(CHUNK_POINTS)
        else:
            source = open_points_bytes(body, fmt, name=name, limits=limits)
            gridder = PointGridder(site_frame, points_crs=source.crs)
            chunks = source.chunks(CHUNK_POINTS)
        for chunk in chunks:
            if deadline is not None:
                deadline.check(f"gridding {name}")
            gridder.add(chunk)
        return gridder.finish()
    except (TerrainIOError, FrameError, GriddingError) as exc:
        raise MapRejected(f"the {fmt} point cloud is not usable: {exc}") from None
    except ServiceError:
        raise
    except MemoryError:
        raise PayloadTooLarge(
            f"gridding {name} needs more memory than the service has free; send fewer points"
        ) from None
    except Exception as exc:  # laspy/lazrs raise their own kinds on damaged files
        text = str(exc).strip()
        raise MapRejected(
            f"the {fmt} point cloud is not readable: {text.splitlines()[0] if text else type(exc).__name__}"
        ) from None


def place_on_site(elevation: ElevationMap, site_frame: MapFrame) -> tuple[ElevationMap, str | None]:
    """The map on the site grid: reprojected when its CRS differs, resampled when its grid does."""
    map_crs = elevation.frame.crs
    if map_crs is None or site_frame.crs == map_crs:
        local = ElevationMap(_with_crs(elevation.frame, site_frame.crs), elevation.z_m)
        return local.resampled_to(site_frame), None
    if site_frame.crs is None:
        raise MapRejected(
            f"the site has no CRS, so a map in CRS {_short(map_crs)} cannot be placed on it"
        )
    if _same_crs(site_frame.crs, map_crs):
        local = ElevationMap(_with_crs(elevation.frame, site_frame.crs), elevation.z_m)
        return local.resampled_to(site_frame), None
    z = _reprojected_z(elevation, site_frame, map_crs=map_crs, site_crs=site_frame.crs)
    return ElevationMap(site_frame, z), map_crs


def _reprojected_z(
    elevation: ElevationMap, site_frame: MapFrame, *, map_crs: str, site_crs: str
) -> np.ndarray:
    """The map's heights sampled at the site's cell centres, carried from site_crs to map_crs."""
    from pyproj import Transformer
    from pyproj.exceptions import CRSError, ProjError

    try:
        transformer = Transformer.from_crs(site_crs, map_crs, always_xy=True)
        x_site, y_site = site_frame.cell_centers()
        x_map, y_map = transformer.transform(x_site, y_site, errcheck=True)
    except (CRSError, ProjError) as exc:
        raise MapRejected(
            f"the map in CRS {_short(map_crs)} cannot be reprojected to the site's "
            f"CRS {_short(site_crs)}: {str(exc).splitlines()[0]}"
        ) from None
    x_map, y_map = np.asarray(x_map), np.asarray(y_map)
    if not (np.isfinite(x_map).all() and np.isfinite(y_map).all()):
        raise MapRejected(
            f"the map in CRS {_short(map_crs)} does not reproject to finite site coordinates"
        )
    return elevation.sample_bilinear(x_map, y_map)


def _same_crs(a: str, b: str) -> bool:
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        return CRS.from_user_input(a) == CRS.from_user_input(b)
    except CRSError as exc:
        raise MapRejected(
            f"the CRS {_short(b)} is not understood: {str(exc).splitlines()[0]}"
        ) from None


def _with_crs(frame: MapFrame, crs: str | None) -> MapFrame:
    return MapFrame(
        frame.origin_x_m, frame.origin_y_m, frame.resolution_m, frame.rows, frame.cols, crs
    )


def _short(crs: str) -> str:
    return repr(crs if len(crs) <= 40 else crs[:37] + "...")
