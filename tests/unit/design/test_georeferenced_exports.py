"""Exports of a site in EPSG:2056 (LV95, x ~ 2.7e6 m): every mesh keeps cell precision.

Read back with the third-party readers (trimesh for OBJ/STL/PLY/GLB, rhino3dm for .3dm):
360 columns give 360 distinct x values and every height is the desired map's float32.
"""

import xml.etree.ElementTree as ET
from datetime import UTC, datetime

import numpy as np
import pytest

from embank.design.exports import export_bytes, mesh_origin_m
from embank.design.mesh_files import read_origin_m
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.parts import Part

FRAME = MapFrame(2683512.3, 1247805.7, 0.1, 20, 360, crs="EPSG:2056")
LANDXML = {"l": "http://www.landxml.org/schema/LandXML-1.2"}


@pytest.fixture(scope="module")
def surface():
    x, y = FRAME.cell_centers()
    z = 432.1 + 0.013 * (x - FRAME.origin_x_m) + 0.007 * (y - FRAME.origin_y_m)
    return ElevationMap(FRAME, z.astype(np.float32))


def _cells_of(vertices_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    col = np.floor((vertices_xy[:, 0] - FRAME.origin_x_m) / FRAME.resolution_m).astype(int)
    row = np.floor((vertices_xy[:, 1] - FRAME.origin_y_m) / FRAME.resolution_m).astype(int)
    return row, col


def test_float32_absolute_coordinates_would_lose_the_columns():
    x, _ = FRAME.cell_centers()
    assert len(np.unique(x[0].astype(np.float32))) < 150  # why a local origin is needed


@pytest.mark.parametrize("fmt", ["obj", "stl", "ply", "glb"])
def test_mesh_files_keep_every_column_and_exact_heights(surface, tmp_path, fmt):
    import trimesh

    data = export_bytes(surface, fmt)
    path = tmp_path / f"desired.{fmt}"
    path.write_bytes(data)
    mesh = trimesh.load(str(path), force="mesh", process=False)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if fmt == "glb":  # glTF is Y-up; the node translation already moved it to the site
        vertices = np.c_[vertices[:, 0], -vertices[:, 2], vertices[:, 1]]
        assert read_origin_m(data).tolist() == list(mesh_origin_m(FRAME, fmt))
    else:
        origin = read_origin_m(data)
        assert origin.tolist() == list(mesh_origin_m(FRAME, fmt))
        vertices = vertices + origin
    if fmt == "stl":  # three corners per triangle, no shared vertices
        vertices = np.unique(vertices, axis=0)
    assert len(vertices) == FRAME.rows * FRAME.cols
    assert len(np.unique(np.round(vertices[:, 0], 4))) == FRAME.cols
    assert len(np.unique(np.round(vertices[:, 1], 4))) == FRAME.rows
    row, col = _cells_of(vertices)
    np.testing.assert_array_equal(np.bincount(col), np.full(FRAME.cols, FRAME.rows))
    x, y = FRAME.cell_centers()
    assert np.abs(vertices[:, 0] - x[row, col]).max() < 1e-4
    np.testing.assert_array_equal(vertices[:, 2].astype(np.float32), surface.z_m[row, col])
    assert len(mesh.faces) == 2 * (FRAME.rows - 1) * (FRAME.cols - 1)
    assert len(np.unique(vertices[:, :2], axis=0)) == FRAME.rows * FRAME.cols


def test_glb_states_the_origin_as_node_translation(surface):
    import json
    import struct

    data = export_bytes(surface, "glb")
    length = struct.unpack_from("<I", data, 12)[0]
    node = json.loads(data[20 : 20 + length])["nodes"][0]
    ox, oy, _ = mesh_origin_m(FRAME, "glb")  # the grid's corner in whole metres
    assert node["translation"] == [ox, 0.0, -oy]
    assert node["extras"]["crs"] == "EPSG:2056"


def test_rhino_file_has_part_layers_the_line_and_site_coordinates(surface, tmp_path):
    import rhino3dm

    part = np.full(FRAME.shape, Part.OUTSIDE, dtype=np.uint8)
    part[:, 100:150] = Part.SWALE
    part[:, 150:200] = Part.FRONT_FACE
    line = np.array(
        [
            [FRAME.origin_x_m + 15.0, FRAME.origin_y_m + 0.5],
            [FRAME.origin_x_m + 15.0, FRAME.origin_y_m + 1.5],
        ]
    )
    path = tmp_path / "desired.3dm"
    path.write_bytes(export_bytes(surface, "3dm", part=part, design_line_xy=line))
    model = rhino3dm.File3dm.Read(str(path))
    assert model.Settings.ModelUnitSystem == rhino3dm.UnitSystem.Meters
    base = model.Settings.ModelBasePoint
    stated = (base.X, base.Y, base.Z)
    assert stated == mesh_origin_m(FRAME, "3dm")
    layers = {layer.Index: layer for layer in model.Layers}
    assert sorted(layer.Name for layer in layers.values()) == [
        "design_line",
        "front_face",
        "outside",
        "swale",
    ]
    assert {layer.Name: tuple(layer.Color) for layer in layers.values()}["swale"] == (
        40,
        110,
        200,
        255,
    )
    meshes, curves = {}, []
    for obj in model.Objects:
        layer = layers[obj.Attributes.LayerIndex].Name
        assert obj.Attributes.GetUserString("embank.crs") == "EPSG:2056"
        assert obj.Attributes.GetUserString("embank.origin_m") == "{!r} {!r} {!r}".format(
            *mesh_origin_m(FRAME, "3dm")
        )
        if isinstance(obj.Geometry, rhino3dm.Mesh):
            meshes[layer] = obj.Geometry
        else:
            curves.append(obj.Geometry)
    # faces by the part of their block's lower-left cell: 50 columns of blocks for each part
    assert meshes["swale"].Faces.Count == 2 * (FRAME.rows - 1) * 50
    assert meshes["front_face"].Faces.Count == 2 * (FRAME.rows - 1) * 50
    assert meshes["outside"].Faces.Count == 2 * (FRAME.rows - 1) * (FRAME.cols - 1 - 100)
    points = np.array(
        [[p.X, p.Y, p.Z] for mesh in meshes.values() for p in mesh.Vertices.ToPoint3dArray()]
    )
    row, col = _cells_of(points)
    x, y = FRAME.cell_centers()
    assert len(np.unique(points[:, 0])) == FRAME.cols
    assert np.abs(points[:, 0] - x[row, col]).max() < 1e-6
    np.testing.assert_array_equal(points[:, 2], surface.z_m[row, col].astype(np.float64))
    (curve,) = curves
    start, end = curve.PointAtStart, curve.PointAtEnd
    ends = [[start.X, start.Y], [end.X, end.Y]]
    assert ends == line.tolist()
    height = start.Z
    assert height == pytest.approx(float(surface.sample_bilinear(line[0, 0], line[0, 1])))


def test_landxml_is_dated_and_names_the_site_crs(surface):
    created = datetime(2026, 12, 16, 7, 5, 9, tzinfo=UTC)
    root = ET.fromstring(export_bytes(surface, "landxml", created=created))
    assert (root.get("date"), root.get("time")) == ("2026-12-16", "07:05:09")
    crs = root.find("l:CoordinateSystem", LANDXML)
    assert crs.get("epsgCode") == "2056"
    assert crs.get("name") == "CH1903+ / LV95"
    first = root.find(".//l:Pnts/l:P", LANDXML).text.split()
    assert [float(v) for v in first[:2]] == [1247805.75, 2683512.35]


def test_landxml_of_a_site_local_frame_has_no_coordinate_system():
    local = ElevationMap.filled(MapFrame(0.0, 0.0, 1.0, 2, 2), 1.0)
    root = ET.fromstring(export_bytes(local, "landxml"))
    assert root.find("l:CoordinateSystem", LANDXML) is None
    assert len(root.get("date")) == 10 and len(root.get("time")) == 8
