"""schemas/design_spec.schema.json: the file, how it is written, and its OpenAPI components.

The file is written from the parser's own description of the spec (design.spec_fields, by
design.spec_schema.spec_json_schema); after changing a field, a default or a bound, write it
again with ``python -m embank.schemas.spec_components`` (tests/unit/design/test_spec_schema.py
fails while it is stale). The service and the light client read the file as package data.

The spec schema nests its objects inline; client generators (openapi-python-client) name
inline objects by their path and trip over the many repeated ones (every modulated number
has the same {value, sine} and {table} forms). ``design_spec_components`` hoists every
object schema into a component with a readable name, identical objects once, and leaves
``$ref`` in its place; ``DesignSpec`` is oneOf ``EmbankmentSpec`` and ``MeshPlansSpec``.
"""

from __future__ import annotations

import argparse
import copy
import json
from importlib.resources import files
from pathlib import Path

REF = "#/components/schemas/"
# objects named by their properties wherever they appear
BY_KEYS = {
    frozenset({"value", "sine"}): "ModulatedValue",
    frozenset({"amplitude", "wavelength_m", "phase_rad"}): "Sine",
    frozenset({"table"}): "StationTable",
    frozenset({"points", "smoothing"}): "SmoothedLine",
    frozenset({"iterations"}): "Smoothing",
    frozenset({"dtype", "data"}): "CompasPolyline",
    frozenset({"points"}): "CompasPolylineData",
}
VARIANTS = ("EmbankmentSpec", "MeshPlansSpec")


SPEC_SCHEMA_FILE = "design_spec.schema.json"


def design_spec_schema() -> dict:
    """The spec's JSON Schema (2020-12) as shipped in the package."""
    return json.loads(files("embank.schemas").joinpath(SPEC_SCHEMA_FILE).read_text())


def rendered_spec_schema() -> str:
    """The text the file should hold: the schema written from design.spec_fields."""
    from embank.design.spec_schema import spec_json_schema  # the light client has no design

    return json.dumps(spec_json_schema(), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write the spec's JSON Schema file (default: this folder's, in a checkout the repository's)."""
    parser = argparse.ArgumentParser(prog="python -m embank.schemas.spec_components")
    parser.add_argument("--output", type=Path, default=Path(__file__).with_name(SPEC_SCHEMA_FILE))
    args = parser.parse_args(argv)
    args.output.write_text(rendered_spec_schema())
    print(args.output)
    return 0


def design_spec_components(schema: dict | None = None) -> dict[str, dict]:
    """Components {name: schema}: DesignSpec, its two variants and every object they hold."""
    schema = copy.deepcopy(schema if schema is not None else design_spec_schema())
    components: dict[str, dict] = {}
    refs = []
    for name, variant in zip(VARIANTS, schema["oneOf"], strict=True):
        _hoist_children(variant, components, where="")
        components[name] = variant
        refs.append({"$ref": REF + name})
    top = {k: v for k, v in schema.items() if k not in ("$schema", "$id", "oneOf")}
    components["DesignSpec"] = {**top, "oneOf": refs}
    return components


def _hoist_children(node: dict, components: dict, *, where: str) -> None:
    """Hoist the objects below node; `where` names the field path it sits at (CrestHeightM)."""
    for key, child in list(node.get("properties", {}).items()):
        node["properties"][key] = _hoisted(child, components, where=where + _camel(key))
    for word in ("oneOf", "anyOf"):
        if word in node:
            node[word] = [
                _hoisted(c, components, where=where, option=i) for i, c in enumerate(node[word])
            ]
    if isinstance(node.get("items"), dict):
        node["items"] = _hoisted(node["items"], components, where=where + "Item")


def _hoisted(node: dict, components: dict, *, where: str, option: int | None = None) -> dict:
    """The node with its own objects hoisted; a $ref if it is an object itself.

    An object of known keys takes their name (Sine) where every such object has one shape,
    else where it sits says which (CrestHeightMSine); any other is Spec + where it sits."""
    if not isinstance(node, dict):
        return node
    _hoist_children(node, components, where=where)
    if "properties" not in node:
        return node
    role = BY_KEYS.get(frozenset(node["properties"]))
    if role is None:
        name = "Spec" + where + ("" if option is None else f"Option{option}")
    elif components.get(role, node) == node:
        name = role
    else:
        name = where if where.endswith(role) else where + role
    base, n = name, 1
    while components.get(name, node) != node:  # never two shapes under one name
        n += 1
        name = f"{base}{n}"
    components[name] = node
    return {"$ref": REF + name}


def _camel(key: str) -> str:
    return "".join(part[:1].upper() + part[1:] for part in key.split("_"))
