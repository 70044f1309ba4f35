"""The spec's JSON Schema is written from the parser's own fields (design.spec_fields): the
committed file is current, its defaults are what parse_spec fills in, and every bound it
states is where parse_spec starts refusing too, naming the field."""

import copy
import json
from pathlib import Path

import jsonschema
import pytest

from embank.design.errors import SpecError
from embank.design.spec import parse_spec
from embank.design.spec_schema import spec_json_schema
from embank.schemas.spec_components import SPEC_SCHEMA_FILE, main, rendered_spec_schema

ROOT = Path(__file__).resolve().parents[3]
SCHEMA = spec_json_schema()
EMBANKMENT, MESH_PLANS = (variant["properties"] for variant in SCHEMA["oneOf"])
S_CURVE = json.loads((ROOT / "examples" / "s-curve.json").read_text())
TRIANGLE = {
    "kind": "mesh_plans",
    "plans": [{"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]]}],
}
EPS = 1e-6


def test_the_committed_schema_file_is_the_one_written_from_the_parser_fields():
    committed = (ROOT / "schemas" / SPEC_SCHEMA_FILE).read_text()
    assert committed == rendered_spec_schema(), (
        "schemas/design_spec.schema.json is stale: run `python -m embank.schemas.spec_components`"
    )


def test_the_writer_writes_the_rendered_schema(tmp_path, capsys):
    out = tmp_path / "spec.json"
    assert main(["--output", str(out)]) == 0
    assert out.read_text() == rendered_spec_schema()
    assert capsys.readouterr().out.strip() == str(out)


def test_the_schema_is_a_valid_2020_12_schema_and_takes_the_examples():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    for name in ("s-curve.json", "s-curve-paper.json", "corner.json"):
        jsonschema.validate(json.loads((ROOT / "examples" / name).read_text()), SCHEMA)


def _defaults(properties: dict) -> dict[str, object]:
    """Dotted path -> the schema's default, of every field that states one."""
    out = {}
    for key, node in properties.items():
        if "default" in node:
            out[key] = node["default"]
        for name, child in node.get("properties", {}).items():
            if "default" in child:
                out[f"{key}.{name}"] = child["default"]
    return out


def _parsed(spec, path: str):
    """The value parse_spec gave the field at path."""
    group, _, key = path.partition(".")
    if group in ("swale", "front_face", "crest", "back_face"):
        return spec.parameter(path).base
    if path == "soil.type":
        return spec.soil.soil_type
    if path == "rebalance.locked_parts":
        return [part.key for part in spec.locked_parts]
    if path == "completion.mean_abs_error_m":
        return spec.completion_tolerance_m
    if group == "extent":
        return getattr(spec, key)
    return getattr(getattr(spec, group), key) if key else getattr(spec, group)


@pytest.mark.parametrize(
    ("properties", "doc"),
    [(EMBANKMENT, {"design_line": [[0, 0], [10, 0]]}), (MESH_PLANS, TRIANGLE)],
    ids=["embankment", "mesh_plans"],
)
def test_every_default_of_the_schema_is_what_parse_spec_fills_in(properties, doc):
    defaults = _defaults(properties)
    assert len(defaults) == (25 if "design_line" in doc else 11)
    spec = parse_spec(doc)
    for path, default in defaults.items():
        assert _parsed(spec, path) == default, path


def _bounds(properties: dict):
    """(dotted path, a number just outside the field's range) for every bounded number."""
    for key, node in properties.items():
        for name, child in node.get("properties", {}).items():
            number = next((n for n in child.get("oneOf", [child]) if n.get("type") == "number"), {})
            for word, outside in (
                ("minimum", lambda b: b - EPS),
                ("exclusiveMinimum", lambda b: b),
                ("maximum", lambda b: b + EPS),
                ("exclusiveMaximum", lambda b: b),
            ):
                if word in number:
                    yield f"{key}.{name}", outside(number[word]), word


OUTSIDE = [(S_CURVE, *b) for b in _bounds(EMBANKMENT)] + [
    (TRIANGLE, *b) for b in _bounds(MESH_PLANS) if not b[0].startswith(("soil", "drainage"))
]


@pytest.mark.parametrize(
    ("base", "path", "value", "word"), OUTSIDE, ids=[f"{o[1]}-{o[3]}" for o in OUTSIDE]
)
def test_a_number_just_outside_its_schema_range_is_refused_by_parse_spec_too(
    base, path, value, word
):
    doc = copy.deepcopy(base)
    group, key = path.split(".")
    doc.setdefault(group, {})[key] = value
    assert not jsonschema.Draft202012Validator(SCHEMA).is_valid(doc)
    with pytest.raises(SpecError) as caught:
        parse_spec(doc)
    assert caught.value.field == path


def test_the_bounds_cover_every_number_of_every_group():
    paths = {path for _, path, _, _ in OUTSIDE}
    assert len(paths) == 21
    assert {"soil.swell_factor", "crest.height_m", "completion.mean_abs_error_m"} <= paths


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        ("crest.width_m", {"value": 0.6, "wide": 1}, "crest.width_m.wide"),
        (
            "crest.width_m",
            {"value": 0.6, "sine": {"amplitude": 0.1, "wavelength_m": 9, "phase": 1}},
            "crest.width_m.sine.phase",
        ),
        ("crest.width_m", {"table": [[0, 0.5]], "value": 0.5}, "crest.width_m.value"),
    ],
)
def test_a_field_inside_a_parameter_that_the_spec_does_not_name_is_refused_by_both(
    path, value, field
):
    doc = copy.deepcopy(S_CURVE)
    doc["crest"]["width_m"] = value
    assert not jsonschema.Draft202012Validator(SCHEMA).is_valid(doc)
    with pytest.raises(SpecError, match="is not a field") as caught:
        parse_spec(doc)
    assert caught.value.field == field


def test_a_plan_field_the_spec_does_not_name_is_refused_by_both():
    doc = copy.deepcopy(TRIANGLE)
    doc["plans"][0]["colour"] = "red"
    assert not jsonschema.Draft202012Validator(SCHEMA).is_valid(doc)
    with pytest.raises(SpecError) as caught:
        parse_spec(doc)
    assert caught.value.field == "plans[0].colour"
