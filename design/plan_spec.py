"""CAD plans as they come in a spec: the mesh of each plan, read and checked (paper Sect. 4.2).

``parse_plans`` turns the spec's ``plans`` list into MeshPlan values; design/mesh_plan.py
turns them into desired maps.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from embank.design.errors import SpecError
from embank.design.line import parse_line

PLAN_KEYS = ("name", "path", "vertices", "faces", "up_axis", "design_line")
UP_AXES = ("z", "y")


@dataclass(frozen=True, eq=False)
class MeshPlan:
    """One CAD plan: a triangle mesh in site coordinates (compared by identity: it holds arrays)."""

    name: str
    vertices_m: np.ndarray  # (V, 3) x, y, z in site coordinates
    faces: np.ndarray  # (F, 3) int vertex indices
    line_xy: np.ndarray | None = None  # the plan's design line (toe of its face), if given


def parse_plans(value, *, base_dir: str | Path | None = None) -> tuple[MeshPlan, ...]:
    """Plans from [{"name", "path" | "vertices" + "faces", "up_axis", "design_line"}].

    Raises SpecError naming the field. Without a design_line, a plan's line is the main axis
    of its cells (plan_line_xy).
    """
    if not isinstance(value, list) or not value:
        raise SpecError("plans", "must be a non-empty list of mesh plans")
    plans = []
    for i, item in enumerate(value):
        field = f"plans[{i}]"
        if not isinstance(item, dict):
            raise SpecError(field, "must be an object")
        for key in item:
            if key not in PLAN_KEYS:
                raise SpecError(
                    f"{field}.{key}", f"is not a field of a plan ({', '.join(PLAN_KEYS)})"
                )
        if "path" in item:
            path = Path(item["path"])
            if not path.is_absolute() and base_dir is not None:
                path = Path(base_dir) / path
            if not path.is_file():
                raise SpecError(f"{field}.path", f"names no file: {str(path)!r}")
            vertices, faces = load_mesh(path)
            default_up = "y" if path.suffix.lower() in (".glb", ".gltf") else "z"
        else:
            try:
                vertices = np.asarray(item["vertices"], dtype=np.float64)
                faces = np.asarray(item["faces"], dtype=np.int64)
            except (KeyError, TypeError, ValueError):
                raise SpecError(
                    field, "needs a path, or vertices [[x, y, z]...] and faces [[i, j, k]...]"
                ) from None
            default_up = "z"
        up = item.get("up_axis", default_up)
        if up not in UP_AXES:
            raise SpecError(f"{field}.up_axis", f"must be 'z' or 'y', got {up!r}")
        vertices = _to_z_up(vertices) if up == "y" else vertices
        _check_mesh(vertices, faces, field)
        line = _plan_line(item.get("design_line"), f"{field}.design_line")
        plans.append(MeshPlan(str(item.get("name", f"plan-{i + 1}")), vertices, faces, line))
    return tuple(plans)


def _plan_line(value, field: str) -> np.ndarray | None:
    if value is None:
        return None
    try:
        return parse_line(value)
    except SpecError as exc:
        raise SpecError(field, str(exc).removeprefix(exc.field).strip()) from None


def _to_z_up(vertices: np.ndarray) -> np.ndarray:
    """Y-up (glTF, Blender's OBJ default) to site Z-up: (x, y, z) -> (x, -z, y)."""
    return np.c_[vertices[:, 0], -vertices[:, 2], vertices[:, 1]]


def _check_mesh(vertices: np.ndarray, faces: np.ndarray, field: str) -> None:
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.isfinite(vertices).all():
        raise SpecError(f"{field}.vertices", "must be finite [x, y, z] triples")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] < 1:
        raise SpecError(f"{field}.faces", "must be a non-empty list of [i, j, k] triangles")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise SpecError(f"{field}.faces", "index a vertex that does not exist")


def load_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3)) of an OBJ, STL, PLY or GLB file, as stored (no axis
    change), with the local origin an embank export states added back (design.mesh_files)."""
    import trimesh

    from embank.design.mesh_files import read_origin_m

    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for a bad file
        raise SpecError("plans.path", f"cannot read a mesh from {str(path)!r}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh):  # force="mesh" concatenates a scene into one
        raise SpecError("plans.path", f"{str(path)!r} holds no triangle mesh")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    with open(path, "rb") as fh:
        head = fh.read(4096)
    origin = None if head[:4] == b"glTF" else read_origin_m(head)  # glTF: the node moves it
    faces = np.asarray(mesh.faces, dtype=np.int64)
    return (vertices if origin is None else vertices + origin), faces
