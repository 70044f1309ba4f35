"""Export files read back by their own third-party readers, never by embank's code.

Each reader takes a file's content and gives a ``ReadBack``: its vertices as site
coordinates, its triangle count and the bounds the reader itself reports. Mesh files hold
vertex = site - origin (design/mesh_files.py); the readers add the origin given to them.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tests.support.checkout import SHARED

# The LandXML 1.2 schema as landxml.org publishes it, in shared/ beside the repository.
LANDXML_XSD = Path(
    os.environ.get("EMBANK_LANDXML_XSD", SHARED / "reference" / "landxml" / "LandXML-1.2.xsd")
)
LANDXML_NS = {"l": "http://www.landxml.org/schema/LandXML-1.2"}


@dataclass(frozen=True)
class ReadBack:
    """vertices_m (V, 3) site x y z; faces: triangle count; bounds_m (2, 3) min and max."""

    vertices_m: np.ndarray
    faces: int
    bounds_m: np.ndarray


def trimesh_file(data: bytes, fmt: str, origin_m) -> ReadBack:
    """OBJ, STL or PLY through trimesh.load, unmerged (process=False), Z up."""
    import trimesh

    mesh = trimesh.load(io.BytesIO(data), file_type=fmt, process=False)
    return ReadBack(mesh.vertices + origin_m, len(mesh.faces), mesh.bounds + origin_m)


def trimesh_glb(data: bytes) -> ReadBack:
    """GLB through trimesh's glTF scene, the node's translation applied; Y up as glTF
    defines, so site (x, y, z) = file (x, -z, y)."""
    import trimesh

    scene = trimesh.load(io.BytesIO(data), file_type="glb")
    mesh = scene.to_mesh()
    y_up = np.asarray(mesh.vertices)
    site = np.c_[y_up[:, 0], -y_up[:, 2], y_up[:, 1]]
    lo, hi = np.asarray(scene.bounds)
    bounds = np.array([[lo[0], -hi[2], lo[1]], [hi[0], -lo[2], hi[1]]])
    return ReadBack(site, len(mesh.faces), bounds)


def rhino_meshes(data: bytes):
    """(layer name, rhino3dm Mesh) of every mesh object in a .3dm file's content."""
    import rhino3dm

    model = rhino3dm.File3dm.FromByteArray(data)
    layers = {index: model.Layers[index].Name for index in range(len(model.Layers))}
    return [
        (layers[obj.Attributes.LayerIndex], obj.Geometry)
        for obj in model.Objects
        if isinstance(obj.Geometry, rhino3dm.Mesh)
    ]


def rhino_read_back(mesh) -> ReadBack:
    """One rhino3dm Mesh: its double-precision vertices and its bounding box."""
    points = mesh.Vertices.ToPoint3dArray()
    box = mesh.GetBoundingBox()
    bounds = np.array([[box.Min.X, box.Min.Y, box.Min.Z], [box.Max.X, box.Max.Y, box.Max.Z]])
    return ReadBack(np.array([[p.X, p.Y, p.Z] for p in points]), mesh.Faces.TriangleCount, bounds)


def rhino_file(data: bytes) -> ReadBack:
    """A .3dm file that holds exactly one mesh."""
    meshes = rhino_meshes(data)
    assert len(meshes) == 1, [layer for layer, _ in meshes]
    return rhino_read_back(meshes[0][1])


def compas_json(data: bytes) -> ReadBack:
    """COMPAS Mesh JSON through compas.json_loads."""
    import compas
    from compas.datastructures import Mesh

    mesh = compas.json_loads(data.decode())
    assert isinstance(mesh, Mesh)
    xyz = np.array([mesh.vertex_coordinates(key) for key in mesh.vertices()])
    return ReadBack(xyz, mesh.number_of_faces(), np.array([xyz.min(axis=0), xyz.max(axis=0)]))


def landxml_valid(data: bytes):
    """The LandXML document through lxml, validated against the published 1.2 schema."""
    from lxml import etree

    schema = etree.XMLSchema(file=str(LANDXML_XSD))
    doc = etree.fromstring(data)
    schema.assertValid(doc)
    return doc


def landxml_tin(data: bytes) -> ReadBack:
    """The first TIN of a valid LandXML document: points "N E Z" back to x y z."""
    doc = landxml_valid(data)
    points = doc.findall(".//l:Surface/l:Definition/l:Pnts/l:P", LANDXML_NS)
    ids = [int(p.get("id")) for p in points]
    assert ids == list(range(1, len(points) + 1)), "point ids are not 1..n in order"
    nez = np.array([[float(v) for v in p.text.split()] for p in points])
    xyz = nez[:, [1, 0, 2]]
    faces = doc.findall(".//l:Surface/l:Definition/l:Faces/l:F", LANDXML_NS)
    corners = np.array([[int(v) for v in f.text.split()] for f in faces])
    assert corners.min() >= 1 and corners.max() <= len(points), "a face names no point"
    return ReadBack(xyz, len(faces), np.array([xyz.min(axis=0), xyz.max(axis=0)]))
