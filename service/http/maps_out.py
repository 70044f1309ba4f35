"""Downloads by content negotiation: ``?format=`` wins, else the Accept header, else JSON."""

from __future__ import annotations

import io

import numpy as np

from embank.service.errors import NotAcceptable, Unprocessable
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

MEDIA = {
    "json": "application/json",
    "tif": "image/tiff",
    "npy": "application/x-npy",
    "landxml": "application/vnd.landxml+xml",
    "obj": "model/obj",
    "stl": "model/stl",
    "glb": "model/gltf-binary",
    "ply": "application/x-ply",
    "3dm": "model/vnd.3dm",
    "compas": "application/vnd.compas+json",
    "png": "image/png",
    "csv": "text/csv",
    "pdf": "application/pdf",
    "html": "text/html",
}
# file name extension of each format, for Content-Disposition
SUFFIX = {"landxml": ".xml", "compas": ".compas.json"}
ALIASES = {"tiff": "tif", "geotiff": "tif", "xml": "landxml", "gltf": "glb", "rhino": "3dm"}
# application/xml and text/xml are not LandXML's: a browser's own Accept lists them
BY_MEDIA = {media: fmt for fmt, media in MEDIA.items()} | {
    "image/geotiff": "tif",
    "application/sla": "stl",
    "model/gltf+binary": "glb",
    "application/x-3dm": "3dm",
}
MAP_FORMATS = ("json", "tif", "npy", "png")
DESIRED_FORMATS = (
    "json",
    "tif",
    "npy",
    "landxml",
    "obj",
    "stl",
    "glb",
    "ply",
    "3dm",
    "compas",
    "png",
)
PART_FORMATS = ("json", "npy")


def negotiate(format_param: str | None, accept: str | None, offered: tuple[str, ...]) -> str:
    """The format to send: one of offered, or NotAcceptable naming what is offered."""
    if format_param:
        fmt = ALIASES.get(format_param.lower(), format_param.lower())
        if fmt not in offered:
            raise NotAcceptable(
                f"format {format_param!r} is not offered here; use one of {', '.join(offered)}"
            )
        return fmt
    if not accept:
        return offered[0]
    choices = []
    for position, part in enumerate(accept.split(",")):
        media, *params = (p.strip() for p in part.split(";"))
        quality = 1.0
        for param in params:
            if param.startswith("q="):
                try:
                    quality = float(param[2:])
                except ValueError:
                    quality = 0.0
        choices.append((-quality, position, media.lower()))
    for negative_q, _, media in sorted(choices):
        if negative_q >= 0:
            continue
        if media in ("*/*", "application/*"):
            return offered[0]
        named = BY_MEDIA.get(media)
        if named in offered:
            return named
    raise NotAcceptable(
        f"none of Accept {accept!r} is offered here; offered: {', '.join(MEDIA[f] for f in offered)}"
    )


def content_of(formats: tuple[str, ...]) -> dict:
    """The OpenAPI ``content`` of a download: the map JSON schema for json, binary otherwise."""
    binary = {"schema": {"type": "string", "format": "binary"}}
    schemas = {
        "json": {"schema": {"$ref": "#/components/schemas/MapPayload"}},
        "compas": {"schema": {"type": "object", "description": "a COMPAS Mesh JSON document"}},
    }
    return {MEDIA[f]: schemas.get(f, binary) for f in formats}


def desired_content() -> dict:
    return content_of(DESIRED_FORMATS)


def content_disposition(stem: str, fmt: str) -> str:
    """attachment; filename="<stem><extension of fmt>" (stem: letters, digits, - _ . only)."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in stem)
    return f'attachment; filename="{safe}{SUFFIX.get(fmt, "." + fmt)}"'


def every_step(
    elevation: ElevationMap, part: np.ndarray | None, step: int
) -> tuple[ElevationMap, np.ndarray | None]:
    """The map (and part labels) of every step-th cell along rows and columns, on a frame
    of step times the resolution: cell (i, j) is the cell (o + i step, o + j step) of the
    whole map, o = (step - 1) // 2 (the middle of each step x step block), with its height
    as it is. A quick look for a slider; step 1 is the map itself.

    Raises Unprocessable when step leaves no cell.
    """
    if step == 1:
        return elevation, part
    frame = elevation.frame
    o = (step - 1) // 2
    rows, cols = len(range(o, frame.rows, step)), len(range(o, frame.cols, step))
    if rows == 0 or cols == 0:
        raise Unprocessable(
            f"step {step} leaves no cell of the {frame.rows} x {frame.cols}-cell map"
        )
    shift_m = (o + 0.5 - 0.5 * step) * frame.resolution_m  # centre of cell o at the new centre
    coarse = MapFrame(
        frame.origin_x_m + shift_m,
        frame.origin_y_m + shift_m,
        frame.resolution_m * step,
        rows,
        cols,
        frame.crs,
    )
    cells = (slice(o, None, step), slice(o, None, step))
    z = np.ascontiguousarray(elevation.z_m[cells])
    labels = None if part is None else np.ascontiguousarray(np.asarray(part)[cells])
    return ElevationMap(coarse, z), labels


def encode_map(elevation: ElevationMap, fmt: str) -> bytes:
    """A map as JSON, GeoTIFF or NPY bytes."""
    if fmt == "json":
        from embank.schemas.maps import MapPayload

        return MapPayload.from_domain(elevation).model_dump_json().encode()
    from embank.terrain.io import map_to_bytes

    return map_to_bytes(elevation, fmt)


def encode_parts(part: np.ndarray, frame: MapFrame, fmt: str) -> bytes:
    """A part layer (uint8 labels of design/parts.py) as NPY of uint8, or the JSON map
    payload with the labels as float32 values."""
    if fmt == "json":
        from embank.schemas.maps import MapPayload

        labels = ElevationMap(frame, np.asarray(part, dtype=np.float32))
        return MapPayload.from_domain(labels).model_dump_json().encode()
    out = io.BytesIO()
    np.save(out, np.asarray(part, dtype=np.uint8), allow_pickle=False)
    return out.getvalue()
