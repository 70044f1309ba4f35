"""A survey sent from Rhino through Hops: meshes and point clouds as rhino3dm decodes them,
gridded on the site's frame like a LAS/LAZ upload (service.ingest.maps_in, format "rhino").

The body, made by the Hops survey component (``rhino_body``): one line of JSON,
``{"metres_per_unit": k, "sizes": [n, ...]}``, then the items' JSON texts (rhino3dm's
Encode(), as Hops sends geometry) of n bytes each, one after the other; each item is a
``Mesh`` (its vertices are the points; a survey with a mesh needs one point a cell, not the
gridding's default, as a vertex is a point of the surface, not a noisy return) or a
``PointCloud``. It is decoded in a decode worker (service.ingest.decode_worker), under its
memory limit.

A point cloud's points are read from its openNURBS archive at once when the archive holds
them as the count and the doubles (openNURBS ``ON_PointCloud::Write`` writes ``m_P`` first,
with ``WriteArray``: an int count, then x, y, z of each point) and rhino3dm's own points
agree at the first, the last and a spread of points between; else point by point through
rhino3dm (about 100 times slower). Mesh vertices are read through rhino3dm.
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from operator import attrgetter

import numpy as np

from embank.service.errors import MapRejected, PayloadTooLarge

CHECKED_POINTS = 64  # points of a cloud compared with rhino3dm's before its archive is trusted
XYZ = attrgetter("X", "Y", "Z")


def rhino_body(texts: list[str], metres_per_unit: float) -> bytes:
    """The decode body of the items' JSON texts in document units (see the module docstring)."""
    encoded = [t.encode() for t in texts]
    head = {"metres_per_unit": metres_per_unit, "sizes": [len(e) for e in encoded]}
    return b"\n".join([json.dumps(head).encode(), b"".join(encoded)])


@dataclass(frozen=True)
class RhinoSurvey:
    """The decoded items of a Rhino survey body: ``chunks()`` gives their points."""

    items: list[tuple[dict, object]]  # (Encode() JSON, rhino3dm geometry)
    metres_per_unit: float
    has_mesh: bool  # a mesh's vertices are surface points: a cell needs one (min_points)

    def chunks(self, chunk_points: int = 1_000_000) -> Iterator[np.ndarray]:
        """(n, 3) float64 chunks of at most chunk_points points in metres, item by item."""
        while self.items:
            item, geometry = self.items.pop(0)  # not held once its points are made
            count = _count(geometry)
            points = _points(geometry, item, count)
            del item, geometry
            for start in range(0, count, chunk_points):
                chunk = points[start : start + chunk_points]
                yield chunk if self.metres_per_unit == 1.0 else chunk * self.metres_per_unit


def rhino_survey(body: bytes, *, max_points: int) -> RhinoSurvey:
    """The items of the body (see the module docstring), decoded; MapRejected naming what is
    not a mesh or a point cloud, PayloadTooLarge past max_points points in all."""
    import rhino3dm

    line, _, rest = body.partition(b"\n")
    try:
        head = json.loads(line)
        scale, sizes = float(head["metres_per_unit"]), [int(n) for n in head["sizes"]]
    except (ValueError, KeyError, TypeError):
        raise MapRejected("the Rhino survey body is not the survey component's") from None
    if sum(sizes) != len(rest) or min(sizes, default=0) < 0:
        raise MapRejected("the Rhino survey body is not the survey component's")
    items, at = [], 0
    view = memoryview(rest)
    for index, size in enumerate(sizes):
        items.append(_decoded(index, view[at : at + size]))
        at += size
    total = sum(_count(geometry) for _, geometry in items)
    if total > max_points:
        raise PayloadTooLarge(
            f"the Rhino survey holds {total:,} points, over the limit of {max_points:,} "
            "(max_points)"
        )
    has_mesh = any(isinstance(g, rhino3dm.Mesh) for _, g in items)
    return RhinoSurvey(items, scale, has_mesh)


def _decoded(index: int, data: memoryview) -> tuple[dict, object]:
    """(the item's Encode() JSON, its rhino3dm geometry)."""
    import rhino3dm

    item: dict = {}
    try:
        item = json.loads(bytes(data))
        geometry = rhino3dm.CommonObject.Decode(item) if isinstance(item, dict) else None
    except (ValueError, KeyError, TypeError, RuntimeError):
        geometry = None
    if not isinstance(geometry, (rhino3dm.Mesh, rhino3dm.PointCloud)):
        kind = type(geometry).__name__ if geometry is not None else "nothing rhino3dm decodes"
        raise MapRejected(f"survey item {index} is {kind}, not a Rhino Mesh or PointCloud")
    return item, geometry


def _count(geometry) -> int:
    import rhino3dm

    if isinstance(geometry, rhino3dm.PointCloud):
        return int(geometry.Count)
    return int(len(geometry.Vertices))


def _points(geometry, item: dict, count: int) -> np.ndarray:
    import rhino3dm

    if count == 0:
        return np.empty((0, 3))
    if isinstance(geometry, rhino3dm.PointCloud):
        archived = _archived_cloud_points(geometry, item, count)
        if archived is not None:
            return archived
        found = geometry.GetPoints()
    else:
        found = geometry.Vertices.ToPoint3dArray()
    return np.fromiter(map(XYZ, found), dtype=np.dtype((np.float64, 3)), count=len(found))


def _archived_cloud_points(cloud, item: dict, count: int) -> np.ndarray | None:
    """The cloud's points straight from its archive (see the module docstring), or None
    when the archive does not hold them as rhino3dm reads them."""
    try:
        raw = base64.b64decode(item["data"], validate=True)
    except (ValueError, KeyError, TypeError):
        return None
    first = cloud.PointAt(0)
    start = raw.find(struct.pack("<i3d", count, *XYZ(first)))
    if start < 0 or start + 4 + 24 * count > len(raw):
        return None
    points = np.frombuffer(raw, dtype="<f8", count=3 * count, offset=start + 4).reshape(count, 3)
    checked = np.unique(np.linspace(0, count - 1, CHECKED_POINTS).astype(np.int64))
    expected = np.array([XYZ(cloud.PointAt(int(i))) for i in checked])
    if not np.array_equal(points[checked], expected):
        return None
    return points
