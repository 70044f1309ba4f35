"""Grasshopper Hops on the wire: component metadata and the data trees of a solve.

Hops (the Grasshopper component that calls a server over HTTP) asks ``GET <uri>`` for a
component's description and sends ``POST <uri>`` (or ``POST /solve`` with ``"pointer":
<uri>``) with its inputs::

    {"pointer": "/hops/embankment", "values": [
        {"ParamName": "site", "InnerTree": {"{0}": [{"type": "System.String", "data": "\\"s\\""}]}},
        {"ParamName": "points", "InnerTree": {"{0}": [
            {"type": "Rhino.Geometry.Point3d", "data": "{\\"X\\": 10.0, \\"Y\\": 7.0, \\"Z\\": 0.0}"}]}}]}

and reads ``{"values": [{"ParamName": ..., "InnerTree": {"0": [{"type", "data"}]}}]}`` back.
Every ``data`` is a JSON text: numbers as themselves, strings quoted, points as {X, Y, Z},
geometry as the JSON of rhino3dm's ``CommonObject.Encode()``. This module is pure (no
rhino3dm): the service and the light designer's client share it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from embank.schemas.errors import HopsInputError

# Hops ParamType -> the .NET type of its items
RESULT_TYPES = {
    "Number": "System.Double",
    "Integer": "System.Int32",
    "Text": "System.String",
    "Boolean": "System.Boolean",
    "Point": "Rhino.Geometry.Point3d",
    "Mesh": "Rhino.Geometry.Mesh",
    "Curve": "Rhino.Geometry.Curve",
    "Geometry": "Rhino.Geometry.GeometryBase",  # Grasshopper's Param_Geometry: a mesh, a cloud...
}
MANY = 2147483647  # AtMost of a list access parameter


@dataclass(frozen=True)
class HopsParam:
    """One input or output of a component; list=True takes or gives any number of items.

    Hops gives an input item access (a slider or a panel, one value) only for AtLeast =
    AtMost = 1, list access else (RemoteDefinition.AccessFromInput), and makes an input
    optional for AtLeast = 0 (HopsComponent): an optional single value with a Default is
    thus AtLeast = AtMost = 1 (Hops puts the Default in it), one without AtLeast = 0. Hops
    refuses a number below Minimum or above Maximum itself (RemoteDefinition.CheckMinMax).
    A request without the input reads as default, or as None with default_is_hint (the
    Default is then only what Hops fills in: a sender that leaves the input out keeps what
    the server has, such as a design's own section).
    """

    name: str
    param_type: str
    description: str
    list: bool = False
    optional: bool = False
    default: Any = None
    minimum: float | None = None
    maximum: float | None = None
    default_is_hint: bool = False

    def metadata(self) -> dict:
        meta = {
            "Name": self.name,
            "Nickname": self.name,
            "Description": self.description,
            "ParamType": self.param_type,
            "ResultType": RESULT_TYPES[self.param_type],
            "AtLeast": 0 if self.optional and (self.list or self.default is None) else 1,
            "AtMost": MANY if self.list else 1,
        }
        bounds = {"Default": self.default, "Minimum": self.minimum, "Maximum": self.maximum}
        return meta | {key: value for key, value in bounds.items() if value is not None}


@dataclass(frozen=True)
class HopsComponent:
    uri: str
    name: str
    nickname: str
    description: str
    inputs: tuple[HopsParam, ...]
    outputs: tuple[HopsParam, ...]
    category: str = "embank"
    subcategory: str = "design"
    extra: dict = field(default_factory=dict)

    def metadata(self) -> dict:
        """What Hops reads from ``GET <uri>``."""
        return {
            "Uri": self.uri,
            "Name": self.name,
            "Nickname": self.nickname,
            "Description": self.description,
            "Category": self.category,
            "Subcategory": self.subcategory,
            "Inputs": [p.metadata() for p in self.inputs],
            "Outputs": [p.metadata() for p in self.outputs],
        }


def pointer_path(pointer: str) -> str:
    """The component path of a solve's pointer: a uri (http://host/hops/x?a) or a path, with
    or without its leading slash (Hops sends "hops/x" for a server's component)."""
    path = pointer.split("://", 1)[-1]
    path = "/" + path.split("/", 1)[1] if "://" in pointer and "/" in path else path
    path = path if path.startswith("/") else "/" + path
    return path.split("?")[0].rstrip("/") or "/"


def item(param_type: str, value: Any) -> dict:
    """One tree item: a number, int, str, bool, (x, y, z) point, or a rhino3dm Encode() dict."""
    if param_type == "Point":
        x, y, z = (float(v) for v in value)
        data = json.dumps({"X": x, "Y": y, "Z": z})
    else:
        data = json.dumps(value)
    return {"type": RESULT_TYPES[param_type], "data": data}


def tree(name: str, items: list[dict], *, branch: str = "{0}") -> dict:
    return {"ParamName": name, "InnerTree": {branch: items}}


def solve_request(pointer: str, inputs: dict[str, tuple[str, list]]) -> dict:
    """The body Hops posts: inputs {name: (param type, [values])} in one branch each."""
    values = [
        tree(name, [item(kind, v) for v in values]) for name, (kind, values) in inputs.items()
    ]
    return {"pointer": pointer, "values": values}


def read_inputs(component: HopsComponent, body: dict) -> dict[str, Any]:
    """{name: value or [values]} of a solve body; missing optional inputs are None.

    Items of every branch are taken in branch order (Hops sends one branch per input here).
    Raises HopsInputError naming the input.
    """
    given = {}
    for entry in body.get("values") or []:
        if isinstance(entry, dict) and isinstance(entry.get("ParamName"), str):
            given[entry["ParamName"]] = entry.get("InnerTree") or {}
    out = {}
    for param in component.inputs:
        branches = given.get(param.name)
        tree = branches or {}
        items = [i for key in sorted(tree) for i in tree[key] or []]
        if not items:
            if not param.optional:
                raise HopsInputError(f"input {param.name!r} of {component.name} needs a value")
            out[param.name] = [] if param.list else None if param.default_is_hint else param.default
            continue
        if len(items) > 1 and not param.list:
            raise HopsInputError(
                f"input {param.name!r} of {component.name} takes one value, not {len(items)}"
            )
        values = [_value(param, i) for i in items]
        out[param.name] = values if param.list else values[0]
    return out


def reply(
    values: list[dict] | None = None,
    *,
    errors: list[str] | None = None,
    warnings: list[str] | None = None,
) -> dict:
    """A body Hops reads as its Schema (Resthopper.IO.Schema): the output trees, and the
    errors and warnings it shows on the component (red, orange), one sentence each. Hops
    reads every reply so, a failed one too; ``values`` must be a list (Hops loops on it),
    empty errors and warnings are left out (as Hops' Schema writes them: DefaultValueHandling
    .Ignore)."""
    messages = {"errors": errors, "warnings": warnings}
    return {"values": values or []} | {key: m for key, m in messages.items() if m}


def outputs(component: HopsComponent, values: dict[str, Any], warnings: list[str] | None = None):
    """The solve answer: each output's items (tree items; None: no item) in branch "0"."""
    answer = []
    for param in component.outputs:
        items = values.get(param.name)
        items = [] if items is None else items if isinstance(items, list) else [items]
        answer.append({"ParamName": param.name, "InnerTree": {"0": items}})
    return reply(answer, warnings=warnings)


def read_outputs(answer: dict) -> dict[str, list[Any]]:
    """{name: [decoded data]} of a solve answer: numbers, strings and Encode() dicts."""
    result = {}
    for entry in answer.get("values", []):
        items = [i for key in sorted(entry["InnerTree"]) for i in entry["InnerTree"][key]]
        result[entry["ParamName"]] = [json.loads(i["data"]) for i in items]
    return result


def _value(param: HopsParam, entry: Any):
    try:
        raw = entry["data"]
        if param.param_type == "Text" and isinstance(raw, str) and not raw.startswith('"'):
            return raw  # a bare string, as some senders give text
        if param.param_type == "Geometry":  # kept as its JSON text: the decode workers read it
            return raw if isinstance(raw, str) else json.dumps(raw)
        data = json.loads(raw) if isinstance(raw, str) else raw
        if param.param_type == "Point":
            return (float(data["X"]), float(data["Y"]), float(data["Z"]))
        if param.param_type == "Number":
            return float(data)
        if param.param_type == "Integer":
            return int(data)
        if param.param_type == "Boolean":
            return bool(data)
        if param.param_type == "Text":
            return str(data)
        return data
    except (KeyError, TypeError, ValueError, AttributeError):
        raise HopsInputError(
            f"input {param.name!r} holds {str(entry)[:80]!r}, not a {param.param_type}"
        ) from None
