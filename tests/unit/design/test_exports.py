"""Exports of the desired surface: meshes, Rhino, COMPAS JSON, LandXML and GeoTIFF, each read
back by its own third-party reader and compared with the map it came from."""

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from embank.design.exports import (
    compas_mesh_from_json,
    landxml_bytes,
    read_landxml,
    surface_vertices_faces,
    write_landxml,
    write_mesh,
)
from embank.design.mesh_plan import rasterize_mesh
from embank.design.plan_spec import load_mesh
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from tests.support import export_readers
from tests.support.export_readers import ReadBack as ExportReadBack

FRAME = MapFrame(100.0, 200.0, 0.5, 6, 8)


@pytest.fixture()
def surface():
    z = ElevationMap.from_function(
        FRAME, lambda x, y: 10.0 + 0.1 * (x - 100) - 0.05 * (y - 200)
    ).z_m.copy()
    z[0, 0] = np.nan
    return ElevationMap(FRAME, z)


def test_mesh_has_a_vertex_per_known_cell_and_two_triangles_per_known_block(surface):
    vertices, faces = surface_vertices_faces(surface)
    assert len(vertices) == 47
    assert len(faces) == 2 * (5 * 7 - 1)
    a, b, c = (vertices[faces[:, k], :2] for k in range(3))
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    assert np.all(cross > 0)  # counter-clockwise from above: normals point up


def test_landxml_is_north_east_elevation_with_metric_units(surface):
    root = ET.fromstring(landxml_bytes(surface, name="embankment"))
    ns = {"l": "http://www.landxml.org/schema/LandXML-1.2"}
    assert root.get("version") == "1.2"
    assert root.find("l:Units/l:Metric", ns).get("linearUnit") == "meter"
    surf = root.find("l:Surfaces/l:Surface", ns)
    assert surf.get("name") == "embankment"
    assert surf.find("l:Definition", ns).get("surfType") == "TIN"
    first = surf.find("l:Definition/l:Pnts/l:P", ns)
    # first known cell: row 0, col 1 -> x = 100.75, y = 200.25
    assert [float(v) for v in first.text.split()] == pytest.approx(
        [200.25, 100.75, 10.075 - 0.0125], abs=1e-6
    )
    assert surf.find("l:Definition/l:Faces/l:F", ns).text.split() == [
        "1",
        "2",
        "10",
    ]  # cells (0, 1), (0, 2), (1, 2)


def test_landxml_reads_back_to_the_same_surface(surface, tmp_path: Path):
    path = write_landxml(surface, tmp_path / "design.xml")
    vertices, faces = read_landxml(path)
    z = rasterize_mesh(FRAME, vertices, faces)
    known = surface.valid_mask
    np.testing.assert_allclose(z[known], surface.z_m[known], atol=1e-5)
    assert np.isnan(z[0, 0])


@pytest.mark.parametrize("fmt", ["obj", "stl", "ply", "glb"])
def test_mesh_files_read_back_to_the_same_surface(surface, tmp_path: Path, fmt):
    path = write_mesh(surface, tmp_path / f"design.{fmt}")
    vertices, faces = load_mesh(path)
    if fmt == "glb":  # glTF is Y-up
        vertices = np.c_[vertices[:, 0], -vertices[:, 2], vertices[:, 1]]
    z = rasterize_mesh(FRAME, vertices, faces)
    known = surface.valid_mask
    np.testing.assert_allclose(z[known], surface.z_m[known], atol=1e-5)


def test_compas_mesh_json_round_trips(surface, tmp_path: Path):
    from embank.design.exports import write_compas_mesh

    text = write_compas_mesh(surface, tmp_path / "mesh.json").read_text()
    assert '"dtype": "compas.datastructures/Mesh"' in text  # each export gets a fresh guid
    vertices, faces = compas_mesh_from_json(text)
    v0, f0 = surface_vertices_faces(surface)
    np.testing.assert_allclose(vertices, v0)
    np.testing.assert_array_equal(faces, f0)


def test_cut_fill_map_and_geotiff_bytes(surface):
    from embank.design.exports import cut_fill_map, geotiff_bytes
    from embank.terrain.io import map_from_bytes

    raised = surface.with_z(surface.z_m + 0.5)
    dz = cut_fill_map(surface, raised)
    np.testing.assert_allclose(dz.z_m[surface.valid_mask], 0.5)
    assert np.isnan(dz.z_m[0, 0])
    assert map_from_bytes(geotiff_bytes(raised), "tif").equals(raised)


def test_an_unknown_export_format_is_refused_by_name(surface):
    from embank.design.exports import export_bytes

    with pytest.raises(ValueError, match="fmt must be one of .*got 'dxf'"):
        export_bytes(surface, "dxf")


# Every export read back by its own third-party reader (tests/support/export_readers.py),
# on a site-local frame and on a georeferenced 0.1 m one, where float32 of the site
# coordinates would lose the cells.
SITES = {
    "site-local": MapFrame(100.0, 200.0, 0.5, 6, 8),
    "EPSG:2056": MapFrame(2_600_000.0, 1_200_000.0, 0.1, 6, 8, crs="EPSG:2056"),
}
# vertex positions kept: float32 of site - origin (mesh files), float64 site coordinates
# (3dm, COMPAS) and six decimals (LandXML)
FLOAT32_LOCAL, DOUBLE, SIX_DECIMALS = "float32 local", 1e-9, 5e-7
MESH_READERS = {
    "obj": (lambda data, origin: export_readers.trimesh_file(data, "obj", 0.0), SIX_DECIMALS),
    "stl": (lambda data, origin: export_readers.trimesh_file(data, "stl", origin), FLOAT32_LOCAL),
    "ply": (lambda data, origin: export_readers.trimesh_file(data, "ply", origin), FLOAT32_LOCAL),
    "glb": (lambda data, origin: export_readers.trimesh_glb(data), FLOAT32_LOCAL),
    "3dm": (lambda data, origin: export_readers.rhino_file(data), DOUBLE),
    "compas": (lambda data, origin: export_readers.compas_json(data), DOUBLE),
    "landxml": (lambda data, origin: export_readers.landxml_tin(data), SIX_DECIMALS),
}


@pytest.fixture(params=list(SITES))
def site(request):
    """A tilted plane with the cell (row 0, col 0) unknown: 47 known cells, 68 triangles."""
    frame = SITES[request.param]
    x0, y0 = frame.origin_x_m, frame.origin_y_m
    z = ElevationMap.from_function(
        frame, lambda x, y: 400.0 + 0.1 * (x - x0) - 0.05 * (y - y0)
    ).z_m.copy()
    z[0, 0] = np.nan
    return ElevationMap(frame, z)


def cell_centres_m(frame: MapFrame) -> tuple[np.ndarray, np.ndarray]:
    """x of each column's and y of each row's cell centre [m]."""
    x = frame.origin_x_m + (np.arange(frame.cols) + 0.5) * frame.resolution_m
    y = frame.origin_y_m + (np.arange(frame.rows) + 0.5) * frame.resolution_m
    return x, y


def assert_positions(actual_m, expected_m, origin_m, kept) -> None:
    """Positions (..., 3) equal as far as the format keeps them."""
    if kept == FLOAT32_LOCAL:
        local = (np.asarray(actual_m) - origin_m).astype(np.float32)
        np.testing.assert_array_equal(local, (expected_m - origin_m).astype(np.float32))
    else:
        np.testing.assert_allclose(actual_m, expected_m, rtol=0, atol=kept)


def assert_is_the_map(read: ExportReadBack, surface: ElevationMap, kept) -> None:
    """One vertex at each known cell centre with the cell's height, every block of four known
    cells two triangles, and the reader's bounds those of the known cell centres."""
    frame = surface.frame
    origin = np.array([frame.origin_x_m, frame.origin_y_m, 0.0])
    x, y = cell_centres_m(frame)
    col_row = (read.vertices_m[:, :2] - origin[:2]) / frame.resolution_m - 0.5
    cells = np.rint(col_row).astype(np.int64)
    np.testing.assert_allclose(col_row, cells, atol=1e-3)  # on a cell centre
    known = surface.valid_mask
    flat = cells[:, 1] * frame.cols + cells[:, 0]
    assert sorted(set(flat.tolist())) == np.flatnonzero(known).tolist()
    rows, cols = cells[:, 1], cells[:, 0]
    expected = np.c_[x[cols], y[rows], surface.z_m[rows, cols].astype(np.float64)]
    assert_positions(read.vertices_m, expected, origin, kept)
    assert read.faces == 68
    z = surface.z_m[known].astype(np.float64)
    bounds = np.array([[x[0], y[0], z.min()], [x[-1], y[-1], z.max()]])
    assert_positions(read.bounds_m, bounds, origin, kept)


def test_the_read_back_covers_every_export_format():
    from embank.design.exports import EXPORT_FILES, EXPORT_FORMATS

    assert set(EXPORT_FORMATS) == {*MESH_READERS, "tif"} == set(EXPORT_FILES)


@pytest.mark.parametrize("fmt", list(MESH_READERS))
def test_every_mesh_export_reads_back_by_its_own_reader_as_the_map(site, fmt):
    from embank.design.exports import export_bytes

    read, kept = MESH_READERS[fmt]
    frame = site.frame
    origin = np.array([frame.origin_x_m, frame.origin_y_m, 0.0])
    back = read(export_bytes(site, fmt), origin)
    if fmt == "stl":  # an STL holds three corners per triangle, merged by position here
        assert len(back.vertices_m) == 3 * 68
        unique = np.unique(back.vertices_m, axis=0)
        back = ExportReadBack(unique, back.faces, back.bounds_m)
    else:
        assert len(back.vertices_m) == 47
    assert_is_the_map(back, site, kept)


def test_the_mesh_files_state_their_origin_as_the_frames_lower_left_corner(site):
    from embank.design.exports import MESH_FORMATS, export_bytes
    from embank.design.mesh_files import read_origin_m

    frame = site.frame
    for fmt in MESH_FORMATS:
        stated = read_origin_m(export_bytes(site, fmt))
        origin = [0.0, 0.0, 0.0] if fmt == "obj" else [frame.origin_x_m, frame.origin_y_m, 0.0]
        assert stated.tolist() == origin, fmt  # OBJ holds absolute coordinates


def test_the_geotiff_reads_back_by_rasterio_with_the_maps_heights_transform_and_crs(site):
    from affine import Affine
    from rasterio.io import MemoryFile

    from embank.design.exports import export_bytes

    frame = site.frame
    with MemoryFile(export_bytes(site, "tif")) as memory, memory.open() as src:
        heights, transform, crs = src.read(1), src.transform, src.crs
        assert (src.count, src.dtypes[0], src.width, src.height) == (1, "float32", 8, 6)
    top_m = frame.origin_y_m + 6 * frame.resolution_m
    res = frame.resolution_m
    assert transform == Affine(res, 0.0, frame.origin_x_m, 0.0, -res, top_m)
    assert (crs.to_string() if crs else None) == frame.crs
    np.testing.assert_array_equal(heights[::-1], site.z_m)  # north-up: row 0 is the top
    assert np.isnan(heights[-1, 0])


def test_the_landxml_is_valid_against_the_published_schema_with_its_coordinate_system(site):
    from embank.design.exports import export_bytes

    doc = export_readers.landxml_valid(export_bytes(site, "landxml", name="embankment"))
    system = doc.find("l:CoordinateSystem", export_readers.LANDXML_NS)
    if site.frame.crs is None:
        assert system is None
    else:
        assert system.get("epsgCode") == "2056"
        assert system.get("name") == "CH1903+ / LV95"


def test_the_3dm_has_one_mesh_per_part_on_its_layer_and_the_line_at_the_surface(site):
    import rhino3dm

    from embank.design.exports import export_bytes
    from embank.terrain.parts import Part

    frame = site.frame
    part = np.zeros(frame.shape, dtype=np.uint8)
    part[:, 0:2], part[:, 2:4], part[:, 4:6], part[:, 6:8] = (
        Part.SWALE,
        Part.FRONT_FACE,
        Part.CREST,
        Part.BACK_FACE,
    )
    x, y = cell_centres_m(frame)
    line = np.array([[x[1], y[1]], [x[6], y[4]]])
    data = export_bytes(site, "3dm", part=part, design_line_xy=line)
    # a block of four cells belongs to the part of its lower-left cell; (0, 0) is unknown
    expected = {  # layer: vertices, triangles, first and last column of its vertices
        "swale": (17, 18, 0, 2),
        "front_face": (18, 20, 2, 4),
        "crest": (18, 20, 4, 6),
        "back_face": (12, 10, 6, 7),
    }
    meshes = export_readers.rhino_meshes(data)
    assert [layer for layer, _ in meshes] == list(expected)
    for layer, mesh in meshes:
        count, triangles, first, last = expected[layer]
        back = export_readers.rhino_read_back(mesh)
        assert (len(back.vertices_m), back.faces) == (count, triangles), layer
        columns = (back.vertices_m[:, 0] - frame.origin_x_m) / frame.resolution_m - 0.5
        assert np.rint(columns).min() == first and np.rint(columns).max() == last, layer
        assert back.bounds_m[0, 0] == pytest.approx(x[first], abs=DOUBLE)
        assert back.bounds_m[1, 0] == pytest.approx(x[last], abs=DOUBLE)
        assert back.bounds_m[1, 1] == pytest.approx(y[-1], abs=DOUBLE)
    model = rhino3dm.File3dm.FromByteArray(data)
    assert model.Settings.ModelUnitSystem == rhino3dm.UnitSystem.Meters
    (curve,) = [o.Geometry for o in model.Objects if isinstance(o.Geometry, rhino3dm.Curve)]
    ends = [curve.PointAtStart, curve.PointAtEnd]
    cells = [(1, 1), (4, 6)]  # (row, col) under each end
    for end, (row, col) in zip(ends, cells, strict=True):
        at = [x[col], y[row], float(site.z_m[row, col])]
        np.testing.assert_allclose([end.X, end.Y, end.Z], at, rtol=0, atol=DOUBLE)
