"""A site in CH1903+ / LV95 (EPSG:2056, origin 2 683 100 / 1 247 200, 0.2 m cells): every CAD
export, read by its own third-party reader (rhino3dm, trimesh, lxml against the LandXML 1.2
XSD), puts each vertex within 1 mm of where rasterio puts that cell of the GeoTIFF export.
"""

import json
from datetime import UTC, datetime

import numpy as np
import pytest

import embank
from embank.design.errors import ExportError
from embank.design.exports import export_bytes, offset_json
from embank.design.georef import checked_local_origin, local_origin_m, offset_text
from embank.design.mesh_files import read_origin_m
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.terrain.parts import Part
from tests.support import export_readers

FRAME = MapFrame(2_683_100.0, 1_247_200.0, 0.2, 30, 40, crs="EPSG:2056")
NAME = "lv95-d3-r2"
MM = 1e-3
LINE = np.array(
    [[2_683_101.1, 1_247_201.3], [2_683_104.5, 1_247_203.9], [2_683_107.0, 1_247_205.1]]
)


def _plane(frame: MapFrame, z0_m: float) -> ElevationMap:
    """A tilted plane at about z0_m with its first cell unknown."""
    x0, y0 = frame.origin_x_m, frame.origin_y_m
    z = ElevationMap.from_function(
        frame, lambda x, y: z0_m + 0.13 * (x - x0) - 0.07 * (y - y0)
    ).z_m.copy()
    z[0, 0] = np.nan
    return ElevationMap(frame, z)


DESIRED, EXISTING = _plane(FRAME, 432.1), _plane(FRAME, 431.4)


def assert_on_the_geotiff(vertices_m: np.ndarray, surface: ElevationMap) -> None:
    """Every vertex within 1 mm (x, y, z) of a known cell centre of the surface's GeoTIFF as
    rasterio reads it, and every known cell has a vertex."""
    from rasterio.io import MemoryFile

    with MemoryFile(export_bytes(surface, "tif")) as memory, memory.open() as tif:
        heights, inverse = tif.read(1), ~tif.transform
        col, row = (np.floor(v).astype(int) for v in inverse @ (vertices_m[:, 0], vertices_m[:, 1]))
        centre_x, centre_y = tif.xy(row, col)  # rasterio's cell centres
    np.testing.assert_allclose(vertices_m[:, 0], centre_x, rtol=0, atol=MM)
    np.testing.assert_allclose(vertices_m[:, 1], centre_y, rtol=0, atol=MM)
    np.testing.assert_allclose(vertices_m[:, 2], heights[row, col], rtol=0, atol=MM)
    covered = np.zeros(heights.shape, dtype=bool)
    covered[row, col] = True
    np.testing.assert_array_equal(covered, np.isfinite(heights))


def swisstopo_wgs84_deg(east_m: float, north_m: float) -> tuple[float, float]:
    """(latitude, longitude) of an LV95 point by swisstopo's published approximate formulas
    (about 0.1 arc second), independent of pyproj."""
    y, x = (east_m - 2_600_000) / 1e6, (north_m - 1_200_000) / 1e6
    lon = 2.6779094 + 4.728982 * y + 0.791484 * y * x + 0.1306 * y * x**2 - 0.0436 * y**3
    lat = 16.9023892 + 3.238272 * x - 0.270978 * y**2 - 0.002528 * x**2
    lat += -0.0447 * y**2 * x - 0.0140 * x**3
    return lat * 100 / 36, lon * 100 / 36


def test_the_local_origin_is_the_grid_corner_rounded_down_to_whole_metres():
    assert local_origin_m(FRAME) == (2_683_100.0, 1_247_200.0, 0.0)
    skewed = MapFrame(2_683_100.7, 1_247_200.2, 0.2, 3, 3, crs="EPSG:2056")
    assert local_origin_m(skewed) == (2_683_100.0, 1_247_200.0, 0.0)
    assert local_origin_m(skewed, (2_683_000, 1_247_000)) == (2_683_000.0, 1_247_000.0, 0.0)
    assert offset_text((2_683_100.0, 1_247_200.0, 0.0)) == "E2683100-N1247200"
    with pytest.raises(ExportError, match="origin_m must be 2 or 3 finite numbers"):
        local_origin_m(FRAME, (1.0, float("nan")))


def _rhino(**options):
    import rhino3dm

    part = np.full(FRAME.shape, Part.OUTSIDE, dtype=np.uint8)
    part[:, 10:20], part[:, 20:30] = Part.FRONT_FACE, Part.CREST
    data = export_bytes(DESIRED, "3dm", name=NAME, part=part, design_line_xy=LINE, **options)
    return rhino3dm.File3dm.FromByteArray(data), data


def test_the_3dm_earth_anchor_is_the_local_origin_at_its_latitude_and_longitude():
    from pyproj import Transformer

    model, _ = _rhino()
    anchor = model.Settings.EarthAnchorPoint
    base = anchor.ModelBasePoint
    assert (base.X, base.Y, base.Z) == (2_683_100.0, 1_247_200.0, 0.0)
    assert anchor.EarthLocationIsSet()
    assert anchor.Name == "CH1903+ / LV95"
    latitude, longitude = anchor.EarthBasepointLatitude, anchor.EarthBasepointLongitude
    approx_lat, approx_lon = swisstopo_wgs84_deg(2_683_100.0, 1_247_200.0)
    assert abs(latitude - approx_lat) < 1e-4 and abs(longitude - approx_lon) < 1e-4
    to_wgs84 = Transformer.from_crs("EPSG:2056", "EPSG:4326", always_xy=True)
    assert (longitude, latitude) == to_wgs84.transform(2_683_100.0, 1_247_200.0)


def test_the_3dm_is_archive_version_7_by_the_application_with_named_objects():
    import rhino3dm

    model, data = _rhino()
    assert model.ArchiveVersion == 70
    assert _rhino(rhino_version=8)[0].ArchiveVersion == 80
    assert model.ApplicationName == "embank"
    assert f"embank {embank.__version__}" in model.ApplicationDetails
    names = sorted(obj.Attributes.Name for obj in model.Objects)
    assert names == [f"{NAME}-{k}" for k in ("crest", "design_line", "front_face", "outside")]
    meshes = [m for _, m in export_readers.rhino_meshes(data)]
    points = np.concatenate([export_readers.rhino_read_back(m).vertices_m for m in meshes])
    assert_on_the_geotiff(np.unique(points, axis=0), DESIRED)
    (curve,) = [o.Geometry for o in model.Objects if isinstance(o.Geometry, rhino3dm.Curve)]
    start = curve.PointAtStart
    first = LINE[0].tolist()
    assert first == [start.X, start.Y]


def test_the_3dm_version_is_checked():
    with pytest.raises(ExportError, match="version must be a .3dm archive version 2 to 8, got 9"):
        _rhino(rhino_version=9)


def test_the_obj_holds_absolute_coordinates_by_default():
    data = export_bytes(DESIRED, "obj", name=NAME)
    assert read_origin_m(data).tolist() == [0.0, 0.0, 0.0]
    back = export_readers.trimesh_file(data, "obj", 0.0)
    assert len(np.unique(back.vertices_m[:, 0])) == FRAME.cols
    assert_on_the_geotiff(back.vertices_m, DESIRED)


@pytest.mark.parametrize("coordinates", ["local", "absolute"])
def test_the_ply_holds_local_float32_or_absolute_double_coordinates(coordinates):
    data = export_bytes(DESIRED, "ply", coordinates=coordinates)
    kind = b"property double x" if coordinates == "absolute" else b"property float x"
    assert kind in data[:1024]
    back = export_readers.trimesh_file(data, "ply", read_origin_m(data))
    assert_on_the_geotiff(back.vertices_m, DESIRED)


def test_the_stl_states_its_offset_in_a_sidecar_and_in_its_header():
    data = export_bytes(DESIRED, "stl", name=NAME)
    sidecar = json.loads(offset_json(FRAME, "stl", name=NAME))
    assert sidecar["offset_m"] == [2_683_100.0, 1_247_200.0, 0.0]
    assert (sidecar["crs"], sidecar["crs_name"]) == ("EPSG:2056", "CH1903+ / LV95")
    assert sidecar["file"] == f"{NAME}.stl"
    assert read_origin_m(data).tolist() == sidecar["offset_m"]
    back = export_readers.trimesh_file(data, "stl", np.asarray(sidecar["offset_m"]))
    assert_on_the_geotiff(np.unique(back.vertices_m, axis=0), DESIRED)


def test_the_glb_reads_back_on_the_geotiff_through_its_node_translation():
    back = export_readers.trimesh_glb(export_bytes(DESIRED, "glb", name=NAME))
    assert_on_the_geotiff(back.vertices_m, DESIRED)


@pytest.mark.parametrize("fmt", ["stl", "glb"])
def test_float32_formats_refuse_absolute_coordinates(fmt):
    with pytest.raises(ExportError, match=f"{fmt} holds float32 vertices"):
        export_bytes(DESIRED, fmt, coordinates="absolute")
    with pytest.raises(ExportError, match="coordinates must be local or absolute, got 'utm'"):
        export_bytes(DESIRED, fmt, coordinates="utm")


def _landxml():
    created = datetime(2026, 12, 25, 8, 15, 0, tzinfo=UTC)
    data = export_bytes(
        DESIRED, "landxml", name=NAME, existing=EXISTING, design_line_xy=LINE, created=created
    )
    return export_readers.landxml_valid(data)


def _tin_xyz(surface) -> np.ndarray:
    points = surface.findall("l:Definition/l:Pnts/l:P", export_readers.LANDXML_NS)
    return np.array([[float(v) for v in p.text.split()] for p in points])[:, [1, 0, 2]]


def test_the_landxml_holds_the_design_and_the_existing_ground_named_and_dated():
    doc = _landxml()
    ns = export_readers.LANDXML_NS
    desired, existing = doc.findall("l:Surfaces/l:Surface", ns)
    assert (desired.get("name"), existing.get("name")) == (NAME, f"{NAME}-existing")
    assert desired.get("desc") == "desired surface, 2026-12-25T08:15:00Z"
    assert existing.get("desc") == "existing ground, 2026-12-25T08:15:00Z"
    assert doc.find("l:Application", ns).get("version") == embank.__version__
    assert doc.find("l:CoordinateSystem", ns).get("epsgCode") == "2056"
    assert_on_the_geotiff(_tin_xyz(desired), DESIRED)
    assert_on_the_geotiff(_tin_xyz(existing), EXISTING)


def test_the_landxml_alignment_is_the_design_line():
    doc = _landxml()
    ns = export_readers.LANDXML_NS
    (alignment,) = doc.findall("l:Alignments/l:Alignment", ns)
    assert alignment.get("name") == f"{NAME}-design-line"
    lengths = np.hypot(*np.diff(LINE, axis=0).T)
    assert float(alignment.get("length")) == pytest.approx(lengths.sum(), abs=1e-6)
    lines = alignment.findall("l:CoordGeom/l:Line", ns)
    starts = [[float(v) for v in line.find("l:Start", ns).text.split()] for line in lines]
    ends = [[float(v) for v in line.find("l:End", ns).text.split()] for line in lines]
    np.testing.assert_allclose(np.array(starts)[:, ::-1], LINE[:-1], rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.array(ends)[:, ::-1], LINE[1:], rtol=0, atol=1e-6)
    stations = [float(line.get("staStart")) for line in lines]
    assert stations == pytest.approx([0.0, lengths[0]], abs=1e-6)


SITE_ORIGIN = (2_683_050.0, 1_247_150.0, 400.0)  # a site's setting, not its grid's corner


@pytest.mark.parametrize("fmt", ["stl", "ply", "glb", "obj"])
def test_the_local_meshes_measure_from_the_sites_own_origin(fmt):
    data = export_bytes(DESIRED, fmt, name=NAME, coordinates="local", origin_m=SITE_ORIGIN)
    if fmt == "glb":
        back = export_readers.trimesh_glb(data)
    else:
        assert read_origin_m(data).tolist() == list(SITE_ORIGIN)
        back = export_readers.trimesh_file(data, fmt, np.asarray(SITE_ORIGIN))
    assert_on_the_geotiff(back.vertices_m, DESIRED)
    how = {"coordinates": "local", "origin_m": SITE_ORIGIN}
    assert json.loads(offset_json(FRAME, fmt, name=NAME, **how))["offset_m"] == list(SITE_ORIGIN)


def test_the_3dm_anchors_at_the_sites_own_origin():
    model, _ = _rhino(origin_m=SITE_ORIGIN)
    base = model.Settings.EarthAnchorPoint.ModelBasePoint
    assert (base.X, base.Y, base.Z) == SITE_ORIGIN
    assert model.Settings.EarthAnchorPoint.EarthBasepointElevation == 400.0


def test_a_local_origin_to_store_is_checked_against_the_crs():
    assert checked_local_origin((2_683_050, 1_247_150), "EPSG:2056") == (2683050.0, 1247150.0, 0.0)
    assert checked_local_origin((5.0, 5.0, 1.0), None) == (5.0, 5.0, 1.0)
    with pytest.raises(ValueError, match=r"beyond ±1e\+07 m"):
        checked_local_origin((2e7, 0.0), None)
    with pytest.raises(ValueError, match="outside the area of use of EPSG:2056"):
        checked_local_origin((2_683_050, 0.0), "EPSG:2056")
    with pytest.raises(ExportError, match="2 or 3 finite numbers"):
        checked_local_origin((float("inf"), 0.0), None)
