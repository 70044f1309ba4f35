"""The desired surface as a Rhino .3dm file (rhino3dm, imported lazily).

* one mesh per part on a layer named after it (``swale``, ``front_face``, ``crest``,
  ``back_face``, ``outside``), each with its colour (terrain.part_colours) as the layer's
  colour and render material: a 2 x 2 block of cells belongs to the
  part of its lower-left cell (row, col); each object is named "<name>-<part>", name being
  "<site>-d<design>-r<revision>" from the service;
* the design line as a polyline curve on the layer ``design_line``, at the height of the
  desired surface under each vertex (the terrain's where the surface is unknown: 0);
* metres, site coordinates in double precision (Rhino keeps mesh vertices as doubles when
  asked, so millions of metres keep their millimetres);
* the EarthAnchorPoint: its model base point is the site's local origin (design.georef), its
  earth base point that origin's latitude and longitude (pyproj), its name the CRS's; every
  object carries the user strings ``embank.origin_m`` and ``embank.crs``;
* archive version 7 unless asked otherwise (Rhino 7 opens it; Rhino 8 too), written by
  "embank <version>" (ApplicationName, ApplicationDetails).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import embank
from embank.design.errors import ExportError
from embank.design.georef import crs_name, latitude_longitude_deg
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.part_colours import PART_RGB
from embank.terrain.parts import Part

# (r, g, b, a) of each part's layer: the one table every picture and file uses
PART_COLOURS = {part: (*rgb, 255) for part, rgb in PART_RGB.items()}
LINE_LAYER, LINE_COLOUR = "design_line", (220, 30, 30, 255)
ARCHIVE_VERSIONS = (2, 3, 4, 5, 6, 7, 8)  # what File3dm.Write takes


@dataclass(frozen=True)
class RhinoFile:
    """How the file is written: the name its objects start with, the local origin (x, y, z)
    [m] the earth anchor sits at, and the archive version."""

    name: str = "desired"
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    version: int = 7

    def __post_init__(self) -> None:
        if self.version not in ARCHIVE_VERSIONS:
            raise ExportError(
                f"version must be a .3dm archive version 2 to 8, got {self.version!r}"
            )


def rhino_3dm_bytes(
    surface: ElevationMap,
    vertices_m: np.ndarray,
    faces: np.ndarray,
    face_block: np.ndarray,
    how: RhinoFile = RhinoFile(),
    *,
    part: np.ndarray | None = None,
    design_line_xy: np.ndarray | None = None,
) -> bytes:
    """The .3dm file's content.

    Parameters
    ----------
    surface : the map the mesh was made of (its frame: origin and CRS).
    vertices_m : ndarray of shape (V, 3), site coordinates [m].
    faces : ndarray of shape (F, 3), vertex indices.
    face_block : ndarray of shape (F,), flat cell index (row * cols + col) of each face's block.
    how : object names, local origin and archive version.
    part : ndarray of shape (rows, cols), Part labels; None puts every face on ``outside``.
    design_line_xy : ndarray of shape (N, 2), or None for no curve.
    """
    import rhino3dm

    frame = surface.frame
    model = rhino3dm.File3dm()
    model.ApplicationName = "embank"
    model.ApplicationDetails = f"embank {embank.__version__}, robotic earthworks design"
    model.Settings.ModelUnitSystem = rhino3dm.UnitSystem.Meters
    model.Settings.ModelBasePoint = rhino3dm.Point3d(*how.origin_m)
    # Settings.EarthAnchorPoint returns a copy: it is edited, then assigned back
    anchor = _earth_anchor(rhino3dm, model.Settings.EarthAnchorPoint, frame.crs, how.origin_m)
    model.Settings.EarthAnchorPoint = anchor
    ox, oy, oz = how.origin_m
    strings = {"embank.origin_m": f"{ox!r} {oy!r} {oz!r}", "embank.crs": frame.crs or "site-local"}
    labels = (
        np.zeros(len(faces), dtype=np.uint8)
        if part is None
        else np.asarray(part, dtype=np.uint8).reshape(-1)[face_block]
    )
    for label in Part:
        chosen = faces[labels == label]
        if len(chosen) == 0:
            continue
        layer = _layer(model, label.key, PART_COLOURS[label])
        attributes = _attributes(rhino3dm, layer, f"{how.name}-{label.key}", strings)
        model.Objects.AddMesh(_mesh(rhino3dm, vertices_m, chosen), attributes)
    if design_line_xy is not None and len(design_line_xy) >= 2:
        layer = _layer(model, LINE_LAYER, LINE_COLOUR)
        line = np.asarray(design_line_xy, dtype=np.float64).reshape(-1, 2)
        z = np.nan_to_num(surface.sample_bilinear(line[:, 0], line[:, 1]), nan=0.0)
        polyline = rhino3dm.Polyline(len(line))
        for (x, y), height in zip(line.tolist(), np.asarray(z, float).tolist(), strict=True):
            polyline.Add(x, y, height)
        attributes = _attributes(rhino3dm, layer, f"{how.name}-{LINE_LAYER}", strings)
        model.Objects.AddCurve(polyline.ToPolylineCurve(), attributes)
    return _via_file(model, how.version)  # rhino3dm writes files only


def _earth_anchor(rhino3dm, anchor, crs: str | None, origin_m):
    """The EarthAnchorPoint anchor, set: the local origin in the model, its latitude and
    longitude on the earth (a site-local frame has none: the earth point stays unset)."""
    anchor.ModelBasePoint = rhino3dm.Point3d(*origin_m)
    anchor.ModelNorth = rhino3dm.Vector3d(0.0, 1.0, 0.0)  # grid north: the CRS's y axis
    anchor.ModelEast = rhino3dm.Vector3d(1.0, 0.0, 0.0)
    anchor.Name = crs_name(crs)
    if crs:
        latitude, longitude = latitude_longitude_deg(crs, origin_m[0], origin_m[1])
        anchor.EarthBasepointLatitude, anchor.EarthBasepointLongitude = latitude, longitude
        anchor.EarthBasepointElevation = float(origin_m[2])
        anchor.Description = f"{crs} ({crs_name(crs)}) at E {origin_m[0]!r} N {origin_m[1]!r}"
    return anchor


def _layer(model, name: str, colour) -> int:
    import rhino3dm

    material = rhino3dm.Material()  # rendered views show the material, not the layer colour
    material.Name, material.DiffuseColor = name, colour
    layer = rhino3dm.Layer()
    layer.Name, layer.Color = name, colour
    layer.RenderMaterialIndex = model.Materials.Add(material)
    return model.Layers.Add(layer)


def _attributes(rhino3dm, layer: int, name: str, strings: dict):
    attributes = rhino3dm.ObjectAttributes()
    attributes.LayerIndex, attributes.Name = layer, name
    for key, value in strings.items():
        attributes.SetUserString(key, value)
    return attributes


def _mesh(rhino3dm, vertices_m: np.ndarray, faces: np.ndarray):
    """A rhino3dm Mesh of the faces' vertices only, in double precision."""
    used, local = np.unique(faces, return_inverse=True)
    mesh = rhino3dm.Mesh()
    points = vertices_m[used].tolist()
    mesh.Vertices.AddPoint3d(*points[0])
    mesh.Vertices.UseDoublePrecisionVertices = True  # takes effect once a vertex exists
    for x, y, z in points[1:]:
        mesh.Vertices.AddPoint3d(x, y, z)
    for a, b, c in local.reshape(-1, 3).tolist():
        mesh.Faces.AddFace(a, b, c)
    mesh.Normals.ComputeNormals()
    return mesh


def _via_file(model, version: int) -> bytes:
    import os
    import tempfile

    fd, path = tempfile.mkstemp(suffix=".3dm")
    os.close(fd)
    try:
        if not model.Write(path, version):
            raise ExportError("rhino3dm could not write the .3dm file")
        with open(path, "rb") as fh:
            return fh.read()
    finally:
        os.unlink(path)


def thinned(surface: ElevationMap, part: np.ndarray | None, step: int):
    """Every step-th cell in both directions, on the coarser frame whose cell centres are
    those cells' centres: (map, part or None). step 1 gives the inputs back."""
    from embank.terrain.frame import MapFrame

    if int(step) != step or step < 1:
        raise ExportError(f"step must be an integer >= 1, got {step!r}")
    if step == 1:
        return surface, part
    f = surface.frame
    res = f.resolution_m * step
    shift = 0.5 * f.resolution_m - 0.5 * res
    z = surface.z_m[::step, ::step]
    rows, cols = z.shape
    frame = MapFrame(f.origin_x_m + shift, f.origin_y_m + shift, res, rows, cols, crs=f.crs)
    return ElevationMap(frame, z), None if part is None else np.asarray(part)[::step, ::step]


def rhino_meshes(
    surface: ElevationMap, part: np.ndarray | None = None, *, step: int = 1
) -> dict[str, object]:
    """rhino3dm Meshes of the surface in site coordinates: "desired" (all of it) and one per
    part present (keys Part.key), each face on the part of its block's lower-left cell."""
    import rhino3dm

    from embank.design.mesh_files import vertices_faces_blocks

    surface, part = thinned(surface, part, step)
    vertices, faces, blocks = vertices_faces_blocks(surface, None, (0.0, 0.0, 0.0))
    if len(faces) == 0:
        return {}
    meshes = {"desired": _mesh(rhino3dm, vertices, faces)}
    if part is not None:
        labels = np.asarray(part, dtype=np.uint8).reshape(-1)[blocks]
        for label in Part:
            chosen = faces[labels == label]
            if len(chosen) and label is not Part.OUTSIDE:
                meshes[label.key] = _mesh(rhino3dm, vertices, chosen)
    return meshes
