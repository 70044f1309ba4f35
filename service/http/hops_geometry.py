"""Geometry of the Hops components, both ways in the document's units (service.http.hops_units):
the design line from points or a curve, meshes of a map (made in a child process), the
design line as a polyline on the surface, and tree items of rhino3dm objects."""

from __future__ import annotations

from typing import Any

import numpy as np

from embank.schemas.hops import HopsInputError, item
from embank.service.http.context import Context
from embank.service.http.export_budget import Deadline, child_memory_bytes
from embank.service.http.export_child import hops_meshes, run_in_child
from embank.service.http.hops_curve import curve_vertices
from embank.service.http.hops_units import map_in_units
from embank.service.storage import store


def design_line(
    ctx: Context, site: str, inputs: dict, unit_m: float, *, component: str, required: bool
) -> list[list[float]] | None:
    """The design line's x, y vertices [m] from the points input or the curve input (one of
    the two; None for neither unless required), a curve sampled at the site's cell size
    (service.http.hops_curve)."""
    points, curve = inputs["points"], inputs["curve"]
    if points and curve is not None or (required and not points and curve is None):
        raise HopsInputError(
            f"give the design line as input 'points' or as input 'curve' of {component}, "
            f"not {'both' if points else 'neither'}"
        )
    if points:
        return [[p[0] * unit_m, p[1] * unit_m] for p in points]
    if curve is None:
        return None
    with ctx.db.read() as session:
        frame = store.site_frame(store.get_site(session, site))
    return curve_vertices("curve", curve, frame.resolution_m, metres_per_unit=unit_m).tolist()


def meshes(
    ctx: Context, who, surface, part, step: int, deadline: Deadline, unit_m: float
) -> dict[str, dict]:
    """The tree items of the rhino3dm meshes of every step-th cell in document units, made in
    a child process (service.http.export_child: rhino3dm's Encode holds the GIL) inside the
    caller's budget (service.http.export_budget: counted as format "hops")."""
    encoded = run_in_child(
        hops_meshes,
        map_in_units(surface, unit_m),
        part,
        step,
        memory_bytes=child_memory_bytes(ctx.settings, who.role, "hops"),
        timeout_s=deadline.remaining_s(),
        what="the Hops meshes",
    )
    return {name: item("Mesh", data) for name, data in encoded.items()}


def polyline_item(xyz_m: np.ndarray, unit_m: float, *, closed: bool = False) -> dict:
    """The tree item of a polyline curve through the (n, 3) points [m], in document units."""
    import rhino3dm

    points = np.asarray(xyz_m, dtype=float) / unit_m
    polyline = rhino3dm.Polyline(len(points) + closed)
    for x, y, z in [*points.tolist(), *(points[:1].tolist() if closed else [])]:
        polyline.Add(x, y, z)
    return item("Curve", polyline.ToPolylineCurve().Encode())


def line_on_surface(desired, line_xy: np.ndarray) -> np.ndarray:
    """(n, 3) the design line's vertices at the surface's height (0 outside it) [m]."""
    z = np.nan_to_num(desired.sample_bilinear(line_xy[:, 0], line_xy[:, 1]), nan=0.0)
    return np.column_stack([line_xy, np.asarray(z, float)])


def point_item(xyz_m: Any, unit_m: float) -> dict:
    return item("Point", [float(v) / unit_m for v in xyz_m])
