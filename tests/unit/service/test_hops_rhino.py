"""Hops' units (service.http.hops_units) and Rhino surveys (service.ingest.rhino_points):
metres per document unit, maps sent out in document units, clouds and meshes read back in
metres whichever way their points are read."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rhino3dm

from embank.schemas.hops import HopsInputError
from embank.service.errors import MapRejected, PayloadTooLarge
from embank.service.http.hops_units import map_in_units, metres_per_unit
from embank.service.ingest import rhino_points
from embank.service.ingest.rhino_points import rhino_body, rhino_survey
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

POINTS = np.array([[0.5, 1.25, 2.0], [3.0, -1.5, 0.25], [10.125, 7.0, 1.0], [2.0, 2.0, 2.0]])


@pytest.mark.parametrize(
    ("units", "metres"),
    [("Millimeters", 0.001), ("Centimeters", 0.01), ("Meters", 1.0), ("Feet", 0.3048),
     ("Inches", 0.0254), ("millimeters", 0.001), (None, 1.0), ("", 1.0)],
)  # fmt: skip
def test_metres_per_unit_of_rhinos_unit_system_names(units, metres):
    assert metres_per_unit(units) == metres


@pytest.mark.parametrize("units", ["Kilometers", "Microns", "None", 3])
def test_another_unit_is_refused_naming_it(units):
    with pytest.raises(HopsInputError, match=f"modelunits '?{units}'? is not a unit"):
        metres_per_unit(units)


def test_a_map_in_millimetres_has_its_frame_and_heights_times_1000():
    elevation = ElevationMap(MapFrame(2.0, -1.0, 0.5, 2, 3), np.arange(6.0).reshape(2, 3))
    mm = map_in_units(elevation, 0.001)
    assert (mm.frame.origin_x_m, mm.frame.origin_y_m, mm.frame.resolution_m) == (2000, -1000, 500)
    np.testing.assert_array_equal(mm.z_m, np.arange(6.0).reshape(2, 3) * 1000)
    assert map_in_units(elevation, 1.0) is elevation


def _cloud(points: np.ndarray, *, colours: bool = False) -> str:
    cloud = rhino3dm.PointCloud()
    for x, y, z in points.tolist():
        if colours:
            cloud.Add(rhino3dm.Point3d(x, y, z), (10, 20, 30, 255))
        else:
            cloud.Add(rhino3dm.Point3d(x, y, z))
    return json.dumps(cloud.Encode())


def _read(body: bytes) -> tuple[np.ndarray, bool]:
    survey = rhino_survey(body, max_points=100)
    return np.concatenate(list(survey.chunks(chunk_points=3))), survey.has_mesh


@pytest.mark.parametrize("colours", [False, True])
def test_a_cloud_in_feet_reads_back_in_metres(colours):
    feet = 0.3048
    points, has_mesh = _read(rhino_body([_cloud(POINTS / feet, colours=colours)], feet))
    np.testing.assert_allclose(points, POINTS, rtol=1e-15)
    assert not has_mesh


@pytest.mark.parametrize("colours", [False, True])
def test_a_clouds_archive_holds_its_points_as_rhino3dm_reads_them(colours):
    item = json.loads(_cloud(POINTS, colours=colours))
    cloud = rhino3dm.CommonObject.Decode(item)
    archived = rhino_points._archived_cloud_points(cloud, item, len(POINTS))
    np.testing.assert_array_equal(archived, POINTS)  # openNURBS writes m_P first


def test_the_archive_and_rhino3dm_give_a_cloud_the_same_points(monkeypatch):
    body = rhino_body([_cloud(POINTS)], 1.0)
    archived, _ = _read(body)
    monkeypatch.setattr(rhino_points, "_archived_cloud_points", lambda *args: None)
    one_by_one, _ = _read(body)
    np.testing.assert_array_equal(archived, POINTS)
    np.testing.assert_array_equal(one_by_one, POINTS)


def test_a_mesh_gives_its_vertices_and_asks_one_a_cell():
    mesh = rhino3dm.Mesh()
    for x, y, z in POINTS.tolist():
        mesh.Vertices.Add(x, y, z)
    points, has_mesh = _read(rhino_body([json.dumps(mesh.Encode()), _cloud(POINTS)], 1.0))
    np.testing.assert_allclose(points, np.concatenate([POINTS, POINTS]), rtol=1e-7)
    assert has_mesh


def test_what_is_no_mesh_or_cloud_too_many_points_or_no_body_is_refused():
    curve = json.dumps(
        rhino3dm.LineCurve(rhino3dm.Point3d(0, 0, 0), rhino3dm.Point3d(1, 0, 0)).Encode()
    )
    with pytest.raises(
        MapRejected, match="survey item 1 is LineCurve, not a Rhino Mesh or PointCloud"
    ):
        rhino_survey(rhino_body([_cloud(POINTS), curve], 1.0), max_points=100)
    with pytest.raises(MapRejected, match="survey item 0 is nothing rhino3dm decodes"):
        rhino_survey(rhino_body(['{"version": 1}'], 1.0), max_points=100)
    with pytest.raises(PayloadTooLarge, match="holds 8 points, over the limit of 7"):
        rhino_survey(rhino_body([_cloud(POINTS), _cloud(POINTS)], 1.0), max_points=7)
    with pytest.raises(MapRejected, match="not the survey component's"):
        rhino_survey(b'{"metres_per_unit": 1, "sizes": [5]}\nab', max_points=100)
