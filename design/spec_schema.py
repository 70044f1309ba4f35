"""The spec's JSON Schema (2020-12), written from the spec's own description (design.spec_fields).

``spec_json_schema()`` is what schemas/design_spec.schema.json holds (written by
``python -m embank.schemas.spec_components``, checked current by a test). The schema says
what a field alone admits; design.spec also refuses what depends on two fields (a face
steeper than ``soil.max_slope_deg``, balance bounds past the free parameter's own range).
"""

from __future__ import annotations

from typing import Any

from embank.design.line import MAX_LINE_VERTICES, MAX_SMOOTHING_ITERATIONS
from embank.design.plan_spec import PLAN_KEYS, UP_AXES
from embank.design.spec_fields import (
    KINDS,
    MAX_TABLE_ROWS,
    SINE,
    STATION_M,
    Choice,
    Choices,
    Field,
    Flag,
    Group,
    Kind,
    Line,
    Number,
    Pair,
    Parameter,
    Plans,
    Range,
    Text,
    Whole,
)

JsonSchema = dict[str, Any]
SCHEMA_ID = "https://embank.example/schemas/design_spec.schema.json"


def spec_json_schema() -> JsonSchema:
    """The JSON Schema of a design spec: oneOf the kinds (embankment, mesh_plans)."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": "Design spec",
        "description": "A parametric embankment (paper Sect. 2.2, Fig. 5) or a sequence of CAD "
        "mesh plans (Sect. 4.2). See docs/design.md.",
        "oneOf": [_kind(kind) for kind in KINDS.values()],
    }


def _kind(kind: Kind) -> JsonSchema:
    properties: JsonSchema = {"kind": {"const": kind.name}}
    for member in kind.members:
        properties[member.key] = _group(member) if isinstance(member, Group) else _field(member)
    return {
        "type": "object",
        "description": kind.description,
        "required": list(kind.required),
        "properties": properties,
        "additionalProperties": False,
    }


def _group(group: Group) -> JsonSchema:
    required = tuple(f.key for f in group.fields if isinstance(f, Number) and f.default is None)
    properties = {field.key: _field(field) for field in group.fields}
    return _described(_closed(properties, required=required), group.description)


def _field(field: Field) -> JsonSchema:
    if isinstance(field, Parameter):
        return _parameter(field)
    node: JsonSchema
    if isinstance(field, Number):
        node = {"type": "number", **_range(field.range)}
        node |= {} if field.default is None else {"default": field.default}
    elif isinstance(field, Choice):
        node = {"enum": list(field.options), "default": field.default}
    elif isinstance(field, Choices):
        node = {
            "type": "array",
            "items": {"enum": list(field.options)},
            "default": [*field.default],
        }
    elif isinstance(field, Flag):
        node = {"type": "boolean", "default": field.default}
    elif isinstance(field, Pair):
        number = {"type": "number", **_range(field.range)}
        node = {"type": "array", "minItems": 2, "maxItems": 2, "items": number}
    elif isinstance(field, Text):
        node = {"type": "string"}
        node |= {} if field.max_chars is None else {"maxLength": field.max_chars}
        node |= {} if field.default is None else {"default": field.default}
    elif isinstance(field, Whole):
        node = {"type": "integer"}
    elif isinstance(field, Line):
        node = {"oneOf": _line_forms()}
    elif isinstance(field, Plans):
        node = {"type": "array", "minItems": 1, "items": _plan()}
    return _described(node, field.description)


def _described(node: JsonSchema, description: str) -> JsonSchema:
    return {**node, "description": description} if description else node


def _range(admitted: Range) -> JsonSchema:
    """The JSON Schema keywords of a range: minimum or exclusiveMinimum, and the maximum's."""
    out: JsonSchema = {}
    if admitted.low is not None:
        out["exclusiveMinimum" if admitted.low_open else "minimum"] = admitted.low
    if admitted.high is not None:
        out["exclusiveMaximum" if admitted.high_open else "maximum"] = admitted.high
    return out


def _parameter(parameter: Parameter) -> JsonSchema:
    """A number, a sine on a base value or an (s, value) table, every value in its range."""
    value = {"type": "number", **_range(parameter.range)}
    reach = max(abs(parameter.range.low or 0.0), abs(parameter.range.high or 0.0))
    sine = _group(SINE)  # an amplitude past the reach makes a value out of range anyway
    sine["properties"]["amplitude"] |= {"minimum": -reach, "maximum": reach}
    row = {
        "type": "array",
        "minItems": 2,
        "maxItems": 2,
        "prefixItems": [{"type": "number", **_range(STATION_M)}, value],
    }
    table = {
        "type": "array",
        "minItems": 1,
        "maxItems": MAX_TABLE_ROWS,
        "items": row,
        "description": "[[s_m, value], ...] with s_m strictly increasing",
    }
    modulated = _closed({"value": value, "sine": sine}, required=("value",))
    return {
        "description": parameter.description,
        "default": parameter.default,
        "oneOf": [
            value,
            _described(modulated, "a base value, and a sine on it along the station (Fig. 6a)"),
            _described(
                _closed({"table": table}, required=("table",)),
                "values at stations, interpolated linearly and held past the ends",
            ),
        ],
    }


def _closed(properties: JsonSchema, *, required: tuple[str, ...] = ()) -> JsonSchema:
    """An object of these properties and no others."""
    return {
        "type": "object",
        **({"required": list(required)} if required else {}),
        "additionalProperties": False,
        "properties": properties,
    }


def _line_forms() -> list[JsonSchema]:
    """What design.line.parse_line reads: points, {points, smoothing} or COMPAS Polyline JSON."""
    point = {"type": "array", "minItems": 2, "maxItems": 3, "items": {"type": "number"}}
    points = {"type": "array", "minItems": 2, "maxItems": MAX_LINE_VERTICES, "items": point}
    iterations = {"type": "integer", "minimum": 0, "maximum": MAX_SMOOTHING_ITERATIONS}
    smoothing = _closed({"iterations": iterations})
    smoothed = {"type": "object", "required": ["points"]}
    compas_data = {"type": "object", "required": ["points"], "properties": {"points": points}}
    compas = {"type": "object", "required": ["data"]}
    return [
        points,
        {**smoothed, "properties": {"points": points, "smoothing": smoothing}},
        {**compas, "properties": {"dtype": {"type": "string"}, "data": compas_data}},
    ]


def _plan() -> JsonSchema:
    """What design.plan_spec.parse_plans reads of one plan: a mesh file or an inline mesh."""
    triple = {"type": "array", "minItems": 3, "maxItems": 3}
    forms = {
        "name": {"type": "string"},
        "path": {
            "type": "string",
            "description": "OBJ, STL, PLY or GLB file, relative to the spec file",
        },
        "vertices": {"type": "array", "items": {**triple, "items": {"type": "number"}}},
        "faces": {"type": "array", "items": {**triple, "items": {"type": "integer", "minimum": 0}}},
        "up_axis": {"enum": list(UP_AXES), "description": "default z; y for .glb/.gltf"},
        "design_line": {
            "description": "the plan's design line (toe of its face, the face on its right); "
            "default: the main axis of its cells",
            "oneOf": _line_forms(),
        },
    }
    return {
        "type": "object",
        "properties": {key: forms[key] for key in PLAN_KEYS},
        "oneOf": [{"required": ["path"]}, {"required": ["vertices", "faces"]}],
        "additionalProperties": False,
    }
