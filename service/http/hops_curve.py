"""A design line from a Hops Curve input: a rhino3dm curve's Encode() JSON as vertices.

A polyline (a PolylineCurve, or a degree-1 NURBS curve through its points) gives its own
vertices. Any other curve is sampled every ``spacing_m`` of its length (the site's cell
size: the line is rasterised on those cells anyway), its length measured on a dense
sampling in its parameter. Raises HopsInputError naming the input.
"""

from __future__ import annotations

import math

import numpy as np

from embank.design.line import MAX_LINE_VERTICES
from embank.schemas.hops import HopsInputError

DENSE_PER_SPAN = 256  # parameter samples per span to measure a curve's length
MAX_DENSE = 200_000


def curve_vertices(
    name: str, data: object, spacing_m: float, *, metres_per_unit: float = 1.0
) -> np.ndarray:
    """(n, 2) x, y [m] of the curve in data (Encode() JSON, in document units of
    metres_per_unit) sampled at spacing_m."""
    import rhino3dm

    try:
        curve = rhino3dm.CommonObject.Decode(data) if isinstance(data, dict) else None
    except (KeyError, TypeError, ValueError, RuntimeError):
        curve = None
    if not isinstance(curve, rhino3dm.Curve) or not curve.IsValid:
        raise HopsInputError(f"input {name!r} holds no valid Rhino curve")
    if metres_per_unit != 1.0:
        curve.Scale(metres_per_unit)  # about the origin: site coordinates in metres
    polyline = curve.TryGetPolyline()
    if isinstance(polyline, rhino3dm.Polyline) and polyline.Count >= 2:
        xy = np.array([(polyline[i].X, polyline[i].Y) for i in range(polyline.Count)])
    else:
        xy = _sampled(name, curve, spacing_m)
    if len(xy) > MAX_LINE_VERTICES:
        raise HopsInputError(
            f"input {name!r}: the curve gives {len(xy):,} vertices at {spacing_m:g} m, over "
            f"the design line's limit of {MAX_LINE_VERTICES:,}"
        )
    return xy


def _sampled(name: str, curve, spacing_m: float) -> np.ndarray:
    domain = curve.Domain
    dense = min(MAX_DENSE, max(2, DENSE_PER_SPAN * max(curve.SpanCount, 1) + 1))
    ts = np.linspace(domain.T0, domain.T1, dense)
    xy = np.array([(p.X, p.Y) for p in (curve.PointAt(float(t)) for t in ts)])
    along = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    length_m = float(along[-1])
    if not math.isfinite(length_m) or length_m <= 0.0:
        raise HopsInputError(f"input {name!r}: the curve has no length in plan")
    count = math.ceil(length_m / spacing_m) + 1
    if count > MAX_LINE_VERTICES:
        raise HopsInputError(
            f"input {name!r}: the curve of {length_m:,.1f} m gives {count:,} vertices at "
            f"{spacing_m:g} m, over the design line's limit of {MAX_LINE_VERTICES:,}"
        )
    at = np.linspace(0.0, length_m, count)
    return np.column_stack((np.interp(at, along, xy[:, 0]), np.interp(at, along, xy[:, 1])))
