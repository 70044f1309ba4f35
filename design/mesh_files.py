"""Triangle meshes as OBJ, binary STL, binary PLY and GLB bytes, around a stated local origin.

A site in a projected CRS has coordinates of millions of metres (EPSG:2056: x ~ 2.6e6 m),
where float32 keeps only 0.25 m: a 0.1 m grid would collapse onto a quarter of its columns.
So every file holds vertex = site position - origin, and says where the origin is:

* OBJ: a comment line ``# origin_m <x> <y> <z>`` (and the CRS) before the vertices; OBJ
  and PLY may also hold absolute coordinates (text to 1e-6 m, PLY doubles), origin 0;
* STL: the 80-byte header ``embank origin_m <x> <y> <z>``;
* PLY: a header line ``comment origin_m <x> <y> <z>``;
* GLB: the node's ``translation`` (doubles in the JSON chunk), so any glTF reader puts the
  mesh back in site coordinates; the origin and the CRS are also in the node's ``extras``;
  one primitive per part, each with a material in the part's colour.

``read_origin_m`` finds the stated origin again (design.plan_spec uses it when one of these
files comes back as a mesh plan). GLB is Y-up as glTF requires: (x, y, z) -> (x, z, -y).
"""

from __future__ import annotations

import io
import json
import re
import struct

import numpy as np

from embank.design.errors import ExportError
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.part_colours import PART_RGB, srgb_to_linear
from embank.terrain.parts import Part

ORIGIN_RE = re.compile(rb"origin_m (\S+) (\S+) (\S+)")
GLB_MAGIC, GLB_JSON, GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942


def vertices_faces_blocks(surface: ElevationMap, mask, origin_m):
    """vertices, faces and the flat cell index of each face's block (its lower-left cell)."""
    frame = surface.frame
    known = (
        surface.valid_mask if mask is None else surface.valid_mask & np.asarray(mask, dtype=bool)
    )
    ox, oy, oz = (float(v) for v in origin_m)
    # cell centres relative to the origin, computed from the index (exact to the cell)
    x = (frame.origin_x_m - ox) + (np.arange(frame.cols) + 0.5) * frame.resolution_m
    y = (frame.origin_y_m - oy) + (np.arange(frame.rows) + 0.5) * frame.resolution_m
    rows, cols = np.nonzero(known)
    index = np.full(frame.shape, -1, dtype=np.int64)
    index[known] = np.arange(len(rows))
    vertices = np.c_[x[cols], y[rows], surface.z_m[known].astype(np.float64) - oz]
    a, b = index[:-1, :-1], index[:-1, 1:]  # (row, col), (row, col + 1)
    c, d = index[1:, :-1], index[1:, 1:]  # (row + 1, col), (row + 1, col + 1)
    quad = (a >= 0) & (b >= 0) & (c >= 0) & (d >= 0)
    lower = np.c_[a[quad], b[quad], d[quad]]  # counter-clockwise seen from above
    upper = np.c_[a[quad], d[quad], c[quad]]
    faces = np.empty((2 * len(lower), 3), dtype=np.int64)
    faces[0::2], faces[1::2] = lower, upper
    block = np.flatnonzero(np.pad(quad, ((0, 1), (0, 1))))
    return vertices, faces, np.repeat(block, 2)


def origin_text(origin_m) -> str:
    """'origin_m x y z' with every digit a float64 needs (what read_origin_m parses)."""
    return "origin_m " + " ".join(repr(float(v)) for v in origin_m)


def read_origin_m(data: bytes) -> np.ndarray | None:
    """The stated origin (3,) of an OBJ, STL, PLY or GLB file's content, None when it has none."""
    if data[:4] == struct.pack("<I", GLB_MAGIC):
        node = _glb_json(data).get("nodes", [{}])[0]
        origin = node.get("extras", {}).get("origin_m")
        return None if origin is None else np.asarray(origin, dtype=np.float64)
    text_header = data.startswith((b"ply", b"#"))  # PLY and OBJ; else the STL's 80 bytes
    head = data[:4096] if text_header else data[:80]
    match = ORIGIN_RE.search(head)
    return None if match is None else np.asarray([float(v) for v in match.groups()])


def obj_bytes(
    local_xyz: np.ndarray, faces: np.ndarray, origin_m, *, crs: str | None, double: bool = False
) -> bytes:
    """OBJ text: vertices - origin, x and y to 1e-6 m; z with the 9 digits that keep a float32,
    or to 1e-6 m too when double (absolute coordinates, origin 0)."""
    out = io.StringIO()
    out.write("# embank desired surface; vertex = site coordinates - origin [m], Z up\n")
    out.write(f"# {origin_text(origin_m)}\n# crs {crs or 'site-local'}\n")
    z = local_xyz[:, 2] if double else local_xyz[:, 2].astype(np.float32).astype(np.float64)
    np.savetxt(
        out, np.c_[local_xyz[:, :2], z], fmt=["v %.6f", "%.6f", "%.6f" if double else "%.9g"]
    )
    np.savetxt(out, np.asarray(faces).reshape(-1, 3) + 1, fmt="f %d %d %d")
    return out.getvalue().encode("ascii")


def stl_bytes(local_xyz: np.ndarray, faces: np.ndarray, origin_m) -> bytes:
    """Binary STL: the origin in the 80-byte header, float32 local vertices, unit normals."""
    header = f"embank {origin_text(origin_m)}".encode("ascii")
    if len(header) > 80:
        raise ExportError(f"origin_m {list(origin_m)} does not fit the 80-byte STL header")
    tri = local_xyz[faces]  # (F, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    record = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rows = np.zeros(len(faces), dtype=record)
    rows["n"], rows["v"] = normal, tri
    return header.ljust(80, b" ") + struct.pack("<I", len(faces)) + rows.tobytes()


def ply_bytes(
    local_xyz: np.ndarray, faces: np.ndarray, origin_m, *, crs: str | None, double: bool = False
) -> bytes:
    """Binary little-endian PLY: float32 (or, when double, float64) vertices - origin,
    triangles, the origin in a comment."""
    kind, dtype = ("double", "<f8") if double else ("float", "<f4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"comment embank desired surface; vertex = site coordinates - origin [m], Z up\n"
        f"comment {origin_text(origin_m)}\ncomment crs {crs or 'site-local'}\n"
        f"element vertex {len(local_xyz)}\n"
        f"property {kind} x\nproperty {kind} y\nproperty {kind} z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    tri = np.dtype([("n", "u1"), ("i", "<i4", 3)])
    rows = np.zeros(len(faces), dtype=tri)
    rows["n"], rows["i"] = 3, faces
    return header.encode("ascii") + local_xyz.astype(dtype).tobytes() + rows.tobytes()


def glb_bytes(
    local_xyz: np.ndarray,
    faces: np.ndarray,
    origin_m,
    *,
    crs: str | None,
    name: str,
    face_part: np.ndarray | None = None,
) -> bytes:
    """glTF 2.0 binary: float32 local positions (Y up), uint32 indices, the origin as the
    node's translation. face_part (F,) labels each face with its Part: one primitive per part
    present, each with its material in the part's colour (terrain.part_colours); None: one
    primitive on the ``outside`` material."""
    ox, oy, oz = (float(v) for v in origin_m)
    position = np.c_[local_xyz[:, 0], local_xyz[:, 2], -local_xyz[:, 1]].astype("<f4")
    labels = np.zeros(len(faces), np.uint8) if face_part is None else np.asarray(face_part)
    groups = [(p, faces[labels == p]) for p in Part]
    groups = [(p, f) for p, f in groups if len(f)] or [(Part.OUTSIDE, faces)]
    chunks: list[bytes] = []
    views: list[dict] = []
    accessors: list[dict] = []
    primitives: list[dict] = []
    for _, chosen in groups:
        if len(groups) == 1:  # every vertex, as without parts
            used, local = np.arange(len(position)), chosen
        else:  # each primitive holds only its own vertices, so readers do not repeat them all
            used, local = np.unique(chosen, return_inverse=True)
        points, idx = position[used], np.asarray(local, dtype="<u4").reshape(-1)
        lo = points.min(axis=0).tolist() if len(points) else [0.0] * 3
        hi = points.max(axis=0).tolist() if len(points) else [0.0] * 3
        for data, target in ((points, 34962), (idx, 34963)):
            offset = sum(len(c) for c in chunks)
            views.append({"buffer": 0, "byteOffset": offset, "byteLength": data.nbytes})
            views[-1]["target"] = target
            chunks.append(data.tobytes())
        accessors.append(
            {"bufferView": len(views) - 2, "componentType": 5126, "count": len(points)}
            | {"type": "VEC3", "min": lo, "max": hi}
        )
        accessors.append(
            {"bufferView": len(views) - 1, "componentType": 5125, "count": len(idx)}
            | {"type": "SCALAR"}
        )
        primitives.append(
            {"attributes": {"POSITION": len(accessors) - 2}, "indices": len(accessors) - 1}
            | {"material": len(primitives)}
        )
    blob = b"".join(chunks)
    doc = {
        "asset": {"version": "2.0", "generator": "embank design.mesh_files"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [
            {
                "name": name,
                "mesh": 0,
                "translation": [ox, oz, -oy],
                "extras": {"origin_m": [ox, oy, oz], "crs": crs, "up_axis_in_file": "y"},
            }
        ],
        "meshes": [{"name": name, "primitives": primitives}],
        "materials": [_material(p) for p, _ in groups],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob)}],
    }
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(text) + 8 + len(blob)
    return (
        struct.pack("<III", GLB_MAGIC, 2, total)
        + struct.pack("<II", len(text), GLB_JSON)
        + text
        + struct.pack("<II", len(blob), GLB_BIN)
        + blob
    )


def _material(part: Part) -> dict:
    """A matte glTF material in the part's colour: baseColorFactor is linear light, so the
    sRGB colour is converted (a viewer shows the sRGB one again); extras keep the sRGB."""
    rgb = PART_RGB[part]
    factor = [srgb_to_linear(c) for c in rgb] + [1.0]
    return {
        "name": part.key,
        "pbrMetallicRoughness": {"baseColorFactor": factor, "metallicFactor": 0.0}
        | {"roughnessFactor": 1.0},
        "extras": {"part": part.key, "srgb": list(rgb)},
    }


def _glb_json(data: bytes) -> dict:
    length, kind = struct.unpack_from("<II", data, 12)
    if kind != GLB_JSON:
        return {}
    return json.loads(data[20 : 20 + length])
