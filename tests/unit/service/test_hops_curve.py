"""service.http.hops_curve: a Hops Curve input as design line vertices."""

import math

import numpy as np
import pytest
import rhino3dm

from embank.schemas.hops import HopsInputError
from embank.service.http.hops_curve import curve_vertices


def test_a_polyline_gives_its_own_vertices():
    polyline = rhino3dm.Polyline(3)
    for x, y in [(1.0, 2.0), (4.0, 2.0), (4.0, 6.5)]:
        polyline.Add(x, y, 7.0)
    xy = curve_vertices("curve", polyline.ToPolylineCurve().Encode(), 0.2)
    assert xy.tolist() == [[1.0, 2.0], [4.0, 2.0], [4.0, 6.5]]


def test_an_arc_is_sampled_every_cell_along_its_length():
    arc = rhino3dm.Arc(rhino3dm.Point3d(0, 0, 0), 10.0, math.pi / 2).ToNurbsCurve()
    xy = curve_vertices("curve", arc.Encode(), 0.2)
    length_m = 10.0 * math.pi / 2
    steps = math.ceil(length_m / 0.2)  # 79 steps of 0.19883 m
    assert len(xy) == steps + 1
    assert xy[0] == pytest.approx([10.0, 0.0]) and xy[-1] == pytest.approx([0.0, 10.0], abs=1e-9)
    assert np.abs(np.hypot(xy[:, 0], xy[:, 1]) - 10.0).max() < 1e-4  # on the circle
    assert np.abs(np.hypot(*np.diff(xy, axis=0).T) - length_m / steps).max() < 1e-4


def test_what_is_no_curve_or_too_long_is_refused_naming_the_input():
    with pytest.raises(HopsInputError, match="^input 'curve' holds no valid Rhino curve$"):
        curve_vertices("curve", {"X": 1.0}, 0.2)
    line = rhino3dm.NurbsCurve.Create(
        False, 3, [rhino3dm.Point3d(0, 0, 0), rhino3dm.Point3d(1000, 900, 0),
                   rhino3dm.Point3d(2000, 0, 0), rhino3dm.Point3d(3000, 900, 0)]
    )  # fmt: skip
    with pytest.raises(HopsInputError, match="over the design line's limit of 10,000"):
        curve_vertices("curve", line.Encode(), 0.2)
