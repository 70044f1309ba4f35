"""The desired surface out to CAD and machine control: triangle meshes, Rhino, COMPAS JSON,
LandXML 1.2 TIN.

Every writer has a ``*_bytes`` twin, because the service serves the same content as downloads.
Meshes put one vertex at each known cell centre and two triangles per 2 x 2 block of known
cells. OBJ, STL and PLY are Z-up; GLB is Y-up as glTF requires ((x, y, z) -> (x, z, -y)),
which design.mesh_plan undoes on reading a .glb plan.

Georeferenced sites: float32 (STL, GLB, PLY by default) keeps only 0.25 m at a million metres,
so those files hold vertex = site position - the site's local origin (design.georef: the
grid's lower-left corner rounded down to whole metres, z 0) and state it (design.mesh_files:
the STL header, a PLY comment, the glTF node's translation; ``offset_json`` is the STL's
sidecar). OBJ holds absolute coordinates in text to 1e-6 m by default, and PLY does in
doubles when asked (coordinates="absolute"), so CAD programs place them without an offset.
The .3dm file (design.rhino_file), LandXML and COMPAS JSON hold site coordinates in double
precision. LandXML points are written "Northing Easting Elevation" (y x z), metric units, with
the date, time and the site's CoordinateSystem.

``name`` labels a file's content: "<site>-d<design>-r<revision>" from the service, so two
revisions' surfaces and objects never share a name in a CAD program.
"""

from __future__ import annotations

import io
import os
import tempfile
import xml.etree.ElementTree as ET
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

import embank
from embank.design.errors import ExportError
from embank.design.georef import crs_name, local_origin_m
from embank.design.mesh_files import vertices_faces_blocks
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

MESH_FORMATS = ("obj", "stl", "ply", "glb")
EXPORT_FORMATS = (*MESH_FORMATS, "3dm", "landxml", "compas", "tif")
ORIGIN_FORMATS = (*MESH_FORMATS, "3dm")  # files that measure from (or anchor at) the local origin
# file name suffix and media type of each export, for downloads
EXPORT_FILES = {
    "obj": (".obj", "model/obj"),
    "stl": (".stl", "model/stl"),
    "ply": (".ply", "application/octet-stream"),
    "glb": (".glb", "model/gltf-binary"),
    "3dm": (".3dm", "model/vnd.3dm"),
    "landxml": (".xml", "application/xml"),
    "compas": (".compas.json", "application/json"),
    "tif": (".tif", "image/tiff"),
}
LANDXML_NS = "http://www.landxml.org/schema/LandXML-1.2"
# where mesh vertices are measured from: None is each format's default (OBJ absolute, the
# float32 formats local)
COORDINATES = ("local", "absolute")


def export_bytes(
    surface: ElevationMap,
    fmt: str,
    *,
    name: str = "desired",
    part: np.ndarray | None = None,
    design_line_xy: np.ndarray | None = None,
    existing: ElevationMap | None = None,
    created: datetime | None = None,
    coordinates: str | None = None,
    origin_m: tuple[float, ...] | None = None,
    rhino_version: int = 7,
) -> bytes:
    """The surface in any export format of EXPORT_FORMATS, as a file's content.

    part (rows, cols) and design_line_xy (N, 2) go into the .3dm file (layers, curve) and the
    line into LandXML (an Alignment); existing (the ground the revision was designed on) is
    LandXML's second surface; created dates LandXML (default: now, UTC); coordinates is
    "local" or "absolute" for the meshes; origin_m overrides the site's local origin.
    """
    fmt = fmt.lower().lstrip(".")
    if fmt == "landxml":
        return landxml_bytes(
            surface, name=name, created=created, existing=existing, design_line_xy=design_line_xy
        )
    if fmt == "3dm":
        return rhino_bytes(
            surface,
            part=part,
            design_line_xy=design_line_xy,
            name=name,
            origin_m=origin_m,
            version=rhino_version,
        )
    if fmt == "compas":
        return compas_mesh_json(surface).encode()
    if fmt == "tif":
        return geotiff_bytes(surface)
    if fmt not in MESH_FORMATS:
        raise ExportError(f"fmt must be one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")
    return mesh_bytes(
        surface, fmt, name=name, coordinates=coordinates, origin_m=origin_m, part=part
    )


def mesh_origin_m(
    frame: MapFrame, fmt: str = "stl", *, coordinates: str | None = None, origin_m=None
) -> tuple[float, float, float]:
    """What a mesh file's vertices are measured from: (0, 0, 0) when it holds absolute
    coordinates, else the site's local origin (design.georef.local_origin_m)."""
    if _coordinates(fmt, coordinates) == "absolute":
        return (0.0, 0.0, 0.0)
    return local_origin_m(frame, origin_m)


def _coordinates(fmt: str, coordinates: str | None) -> str:
    """ "local" or "absolute": the one asked for, checked, or the format's default."""
    fmt = fmt.lower().lstrip(".")
    mode = coordinates or ("absolute" if fmt == "obj" else "local")
    if mode not in COORDINATES:
        raise ExportError(f"coordinates must be local or absolute, got {coordinates!r}")
    if mode == "absolute" and fmt not in ("obj", "ply"):
        raise ExportError(f"{fmt} holds float32 vertices: coordinates must be local")
    return mode


def offset_json(frame: MapFrame, fmt: str = "stl", *, name: str = "desired", **how) -> str:
    """The sidecar of a mesh file of a site of this frame (JSON): its CRS, and the offset to add
    to every vertex to get site coordinates. how: coordinates, origin_m as for mesh_origin_m."""
    import json

    origin = mesh_origin_m(frame, fmt, **how)
    doc = {
        "file": f"{name}{EXPORT_FILES[fmt.lower().lstrip('.')][0]}",
        "crs": frame.crs,
        "crs_name": crs_name(frame.crs),
        "units": "metre",
        "up_axis": "y" if fmt == "glb" else "z",
        "offset_m": list(origin),
        "site_position": "vertex + offset_m",
        "application": f"embank {embank.__version__}",
    }
    return json.dumps(doc, indent=2) + "\n"


def cut_fill_map(original: ElevationMap, desired: ElevationMap) -> ElevationMap:
    """dz = desired - original per cell (> 0 fill, < 0 cut), NaN where either is unknown."""
    return desired.with_z(desired.z_m.astype(np.float64) - original.z_m.astype(np.float64))


def geotiff_bytes(surface: ElevationMap) -> bytes:
    """The map as a GeoTIFF file's content (terrain.io, lossless float32)."""
    from embank.terrain.io import map_to_bytes

    return map_to_bytes(surface, "tif")


def surface_vertices_faces(
    surface: ElevationMap, *, mask: np.ndarray | None = None, origin_m=(0.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64) of the known cells (and mask) of a map,
    vertices as site coordinates - origin_m."""
    vertices, faces, _ = vertices_faces_blocks(surface, mask, origin_m)
    return vertices, faces


def surface_mesh(surface: ElevationMap, *, mask: np.ndarray | None = None):
    """The surface as a trimesh.Trimesh (site coordinates, Z up)."""
    import trimesh

    vertices, faces = surface_vertices_faces(surface, mask=mask)
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)


def mesh_bytes(
    surface: ElevationMap,
    fmt: str,
    *,
    mask: np.ndarray | None = None,
    name: str = "desired",
    coordinates: str | None = None,
    origin_m=None,
    part: np.ndarray | None = None,
) -> bytes:
    """The surface as an OBJ, STL (binary), PLY (binary) or GLB file's content, its vertices
    measured from mesh_origin_m (stated in the file); part (rows, cols) gives the GLB one
    primitive and material per part (a face on the part of its block's lower-left cell)."""
    from embank.design import mesh_files

    fmt = fmt.lower().lstrip(".")
    if fmt not in MESH_FORMATS:
        raise ExportError(f"fmt must be one of {', '.join(MESH_FORMATS)}, got {fmt!r}")
    origin = mesh_origin_m(surface.frame, fmt, coordinates=coordinates, origin_m=origin_m)
    local, faces, blocks = vertices_faces_blocks(surface, mask, origin)
    crs, double = surface.frame.crs, _coordinates(fmt, coordinates) == "absolute"
    if fmt == "obj":
        return mesh_files.obj_bytes(local, faces, origin, crs=crs, double=double)
    if fmt == "stl":
        return mesh_files.stl_bytes(local, faces, origin)
    if fmt == "ply":
        return mesh_files.ply_bytes(local, faces, origin, crs=crs, double=double)
    face_part = None if part is None else np.asarray(part, dtype=np.uint8).reshape(-1)[blocks]
    return mesh_files.glb_bytes(local, faces, origin, crs=crs, name=name, face_part=face_part)


def rhino_bytes(
    surface: ElevationMap,
    *,
    part: np.ndarray | None = None,
    design_line_xy: np.ndarray | None = None,
    name: str = "desired",
    origin_m=None,
    version: int = 7,
) -> bytes:
    """The surface as a Rhino .3dm file (archive version 7 by default): part layers, the
    design line, site coordinates, the earth anchor at the site's local origin."""
    from embank.design.rhino_file import RhinoFile, rhino_3dm_bytes

    vertices, faces, blocks = vertices_faces_blocks(surface, None, (0.0, 0.0, 0.0))
    how = RhinoFile(name=name, origin_m=local_origin_m(surface.frame, origin_m), version=version)
    return rhino_3dm_bytes(
        surface, vertices, faces, blocks, how, part=part, design_line_xy=design_line_xy
    )


def write_mesh(
    surface: ElevationMap, path: str | os.PathLike, *, mask: np.ndarray | None = None
) -> Path:
    """Write the surface mesh; the format follows the extension (.obj, .stl, .ply, .glb)."""
    path = Path(path)
    return _write_atomic(path, mesh_bytes(surface, path.suffix, mask=mask))


def compas_mesh_json(surface: ElevationMap, *, mask: np.ndarray | None = None) -> str:
    """The surface as a COMPAS Mesh JSON string (compas.datastructures.Mesh.to_jsonstring)."""
    from compas.datastructures import Mesh

    vertices, faces = surface_vertices_faces(surface, mask=mask)
    return Mesh.from_vertices_and_faces(vertices.tolist(), faces.tolist()).to_jsonstring()


def write_compas_mesh(surface: ElevationMap, path: str | os.PathLike) -> Path:
    """Write the COMPAS Mesh JSON of the surface."""
    return _write_atomic(Path(path), compas_mesh_json(surface).encode())


def compas_mesh_from_json(text: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a COMPAS Mesh JSON string."""
    from compas.datastructures import Mesh

    vertices, faces = Mesh.from_jsonstring(text).to_vertices_and_faces()
    return np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)


def landxml_bytes(
    surface: ElevationMap,
    *,
    name: str = "desired",
    mask: np.ndarray | None = None,
    created: datetime | None = None,
    existing: ElevationMap | None = None,
    design_line_xy: np.ndarray | None = None,
) -> bytes:
    """A LandXML 1.2 document: the surface as a TIN named name (points "N E Z", faces 1-based),
    the existing ground as a second TIN "<name>-existing", the design line as an Alignment
    "<name>-design-line"; dated (created, default now UTC), with the site's CoordinateSystem
    when it has a CRS and embank's version as the Application."""
    from xml.sax.saxutils import quoteattr

    moment = (created or datetime.now(UTC)).astimezone(UTC)
    stamp = f"{moment:%Y-%m-%dT%H:%M:%SZ}"
    surfaces = [_landxml_tin(surface, name, f"desired surface, {stamp}", mask)]
    if existing is not None:
        surfaces.append(_landxml_tin(existing, f"{name}-existing", f"existing ground, {stamp}"))
    head = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<LandXML xmlns="{LANDXML_NS}" version="1.2" '
        f'date="{moment:%Y-%m-%d}" time="{moment:%H:%M:%S}">\n'
        '<Units><Metric linearUnit="meter" areaUnit="squareMeter" volumeUnit="cubicMeter" '
        'temperatureUnit="celsius" pressureUnit="milliBars"/></Units>\n'
        f"{landxml_coordinate_system(surface.frame.crs)}"
        '<Application name="embank" manufacturer="embank" '
        f"version={quoteattr(embank.__version__)}/>\n"
    )
    line = _landxml_alignment(design_line_xy, f"{name}-design-line", stamp)
    body = "<Surfaces>\n" + "".join(surfaces) + "</Surfaces>\n" + line
    return (head + body + "</LandXML>\n").encode("utf-8")


def _landxml_tin(
    surface: ElevationMap, name: str, desc: str, mask: np.ndarray | None = None
) -> str:
    """One <Surface> with its TIN Definition."""
    from xml.sax.saxutils import quoteattr

    vertices, faces = surface_vertices_faces(surface, mask=mask)
    points = io.StringIO()
    ids = np.arange(1, len(vertices) + 1)
    np.savetxt(
        points,
        np.c_[ids, vertices[:, 1], vertices[:, 0], vertices[:, 2]],
        fmt='<P id="%d">%.6f %.6f %.6f</P>',
    )
    tris = io.StringIO()
    np.savetxt(tris, faces + 1, fmt="<F>%d %d %d</F>")
    return (
        f'<Surface name={quoteattr(name)} desc={quoteattr(desc)}><Definition surfType="TIN">\n'
        f"<Pnts>\n{points.getvalue()}</Pnts>\n<Faces>\n{tris.getvalue()}</Faces>\n"
        "</Definition></Surface>\n"
    )


def _landxml_alignment(line_xy: np.ndarray | None, name: str, stamp: str) -> str:
    """The design line as <Alignments> of one Alignment of straight Lines ("N E"), stationed
    from 0 along its length; "" without a line of two points or more."""
    from xml.sax.saxutils import quoteattr

    if line_xy is None or len(line_xy) < 2:
        return ""
    xy = np.asarray(line_xy, dtype=np.float64).reshape(-1, 2)
    lengths = np.hypot(*np.diff(xy, axis=0).T)
    stations = np.r_[0.0, np.cumsum(lengths)]
    lines = "".join(
        f'<Line staStart="{station:.6f}" length="{length:.6f}">'
        f"<Start>{a[1]:.6f} {a[0]:.6f}</Start><End>{b[1]:.6f} {b[0]:.6f}</End></Line>\n"
        for a, b, station, length in zip(xy[:-1], xy[1:], stations[:-1], lengths, strict=True)
    )
    return (
        f'<Alignments><Alignment name={quoteattr(name)} length="{stations[-1]:.6f}" '
        f'staStart="0" desc={quoteattr(f"design line, {stamp}")}>\n'
        f"<CoordGeom>\n{lines}</CoordGeom></Alignment></Alignments>\n"
    )


def landxml_coordinate_system(crs: str | None) -> str:
    """The <CoordinateSystem> element of a CRS ("EPSG:2056", WKT, ...), "" for a site-local frame.

    The EPSG code and name come from pyproj when it is installed (lazily), else from an
    "EPSG:n" string alone; a CRS without an EPSG code is given as its OGC WKT.
    """
    from xml.sax.saxutils import quoteattr

    if not crs:
        return ""
    attributes = {}
    try:
        from pyproj import CRS

        parsed = CRS.from_user_input(crs)
        code = parsed.to_epsg()
        attributes["name"] = parsed.name
        if code is None:
            attributes["ogcWktCode"] = parsed.to_wkt()
    except ImportError:
        head, _, tail = crs.partition(":")
        code = int(tail) if head.upper() == "EPSG" and tail.isdigit() else None
        attributes["name" if code is not None else "ogcWktCode"] = crs
    except Exception:  # pyproj refuses it: still say what the site names
        code, attributes["name"] = None, crs
    if code is not None:
        attributes["epsgCode"] = str(code)
    text = " ".join(f"{key}={quoteattr(value)}" for key, value in attributes.items())
    return f"<CoordinateSystem {text}/>\n"


def write_landxml(surface: ElevationMap, path: str | os.PathLike, *, name: str = "desired") -> Path:
    return _write_atomic(Path(path), landxml_bytes(surface, name=name))


def read_landxml(source: str | os.PathLike | bytes) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) x y z, faces (F, 3) 0-based) of the first TIN surface of a LandXML file."""
    data = source if isinstance(source, bytes) else Path(source).read_bytes()
    root = ET.fromstring(data)
    ns = root.tag[: root.tag.index("}") + 1] if root.tag.startswith("{") else ""
    definition = root.find(f".//{ns}Surface/{ns}Definition")
    if definition is None:
        raise ExportError("the LandXML document holds no Surface Definition")
    ids, coords = [], []
    for p in definition.iterfind(f"{ns}Pnts/{ns}P"):
        ids.append(int(p.get("id", "")))
        coords.append([float(v) for v in (p.text or "").split()])
    nez = np.asarray(coords, dtype=np.float64)
    lookup = {pid: i for i, pid in enumerate(ids)}
    triangles = definition.iterfind(f"{ns}Faces/{ns}F")
    faces = [[lookup[int(v)] for v in (f.text or "").split()] for f in triangles]
    return np.c_[nez[:, 1], nez[:, 0], nez[:, 2]], np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def _write_atomic(path: Path, data: bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
