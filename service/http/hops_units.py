"""Hops' model units: the document's length unit, as metres per unit.

Hops sends the Rhino document's unit system with every solve as ``modelunits``, the name of
Rhino's ``UnitSystem`` (mcneel/compute.rhino3d: src/hops/RemoteDefinition.cs,
CreateSolveInput sets ``schema.ModelUnits = GetDocumentUnits()``, which is
``RhinoDoc.ModelUnitSystem.ToString()``; src/compute.geometry/IO/Schema.cs names the field
"modelunits"), e.g. "Millimeters". Geometry (points, curves, meshes, point clouds) comes in
and goes out in those units; the service works in metres. Numbers keep the unit their name
says ([m], [m3], [deg]). A body without ``modelunits`` (or with "", which Hops sends without
a document) is in metres.
"""

from __future__ import annotations

import numpy as np

from embank.schemas.hops import HopsInputError
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame

METRES_PER_UNIT = {  # Rhino.UnitSystem names (lower case)
    "millimeters": 0.001,
    "centimeters": 0.01,
    "meters": 1.0,
    "feet": 0.3048,
    "inches": 0.0254,
}


def metres_per_unit(modelunits: object) -> float:
    """Metres per document unit of a solve's ``modelunits``; HopsInputError naming an
    unknown unit."""
    if modelunits is None or modelunits == "":
        return 1.0
    key = modelunits.strip().lower() if isinstance(modelunits, str) else None
    if key not in METRES_PER_UNIT:
        raise HopsInputError(
            f"modelunits {str(modelunits)[:40]!r} is not a unit the service converts: use a "
            "document in Millimeters, Centimeters, Meters, Feet or Inches"
        )
    return METRES_PER_UNIT[key]


def map_in_units(elevation: ElevationMap, metres_per_unit_: float) -> ElevationMap:
    """The map with its frame and heights in document units (for meshes sent out)."""
    if metres_per_unit_ == 1.0:
        return elevation
    k = 1.0 / metres_per_unit_
    f = elevation.frame
    frame = MapFrame(f.origin_x_m * k, f.origin_y_m * k, f.resolution_m * k, f.rows, f.cols, f.crs)
    return ElevationMap(frame, np.asarray(elevation.z_m) * k)
