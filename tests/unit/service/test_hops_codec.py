"""schemas.hops: the data trees Hops sends and reads, both ways."""

import pytest

from embank.schemas.hops import (
    HopsComponent,
    HopsInputError,
    HopsParam,
    item,
    outputs,
    read_inputs,
    read_outputs,
    solve_request,
)

COMPONENT = HopsComponent(
    uri="/hops/t",
    name="T",
    nickname="T",
    description="test",
    inputs=(
        HopsParam("site", "Text", "site"),
        HopsParam("points", "Point", "points", list=True),
        HopsParam("width", "Number", "width", optional=True),
        HopsParam("step", "Integer", "step", optional=True, default=1),
    ),
    outputs=(HopsParam("cut", "Number", "cut"), HopsParam("names", "Text", "names", list=True)),
)


def test_a_solve_request_reads_back_to_its_values():
    body = solve_request(
        "/hops/t", {"site": ("Text", ["a b"]), "points": ("Point", [(1, 2, 3), (4.5, 5, 6)])}
    )
    assert body["values"][1]["InnerTree"]["{0}"][0] == {
        "type": "Rhino.Geometry.Point3d",
        "data": '{"X": 1.0, "Y": 2.0, "Z": 3.0}',
    }
    assert read_inputs(COMPONENT, body) == {
        "site": "a b",
        "points": [(1.0, 2.0, 3.0), (4.5, 5.0, 6.0)],
        "width": None,
        "step": 1,
    }


def test_bare_text_and_missing_inputs():
    body = {
        "values": [
            {"ParamName": "site", "InnerTree": {"{0}": [{"type": "System.String", "data": "s"}]}}
        ]
    }
    with pytest.raises(HopsInputError, match="input 'points' of T needs a value"):
        read_inputs(COMPONENT, body)
    body["values"].append(
        {"ParamName": "points", "InnerTree": {"{0}": [{"type": "x", "data": "[1, 2]"}]}}
    )
    with pytest.raises(HopsInputError, match="input 'points' holds"):
        read_inputs(COMPONENT, body)


def test_outputs_read_back_and_metadata_counts():
    answer = outputs(COMPONENT, {"cut": item("Number", 2.5), "names": [item("Text", "swale")]})
    assert answer == {
        "values": [
            {"ParamName": "cut", "InnerTree": {"0": [{"type": "System.Double", "data": "2.5"}]}},
            {
                "ParamName": "names",
                "InnerTree": {"0": [{"type": "System.String", "data": '"swale"'}]},
            },
        ]
    }
    assert read_outputs(answer) == {"cut": [2.5], "names": ["swale"]}
    meta = COMPONENT.metadata()
    assert [(p["Name"], p["AtLeast"], p["AtMost"]) for p in meta["Inputs"]] == [
        ("site", 1, 1),
        ("points", 1, 2147483647),
        ("width", 0, 1),  # optional without a Default: Hops needs AtLeast 0
        ("step", 1, 1),  # item access (a slider), holding its Default
    ]
    assert meta["Inputs"][3]["Default"] == 1 and "Default" not in meta["Inputs"][2]


def test_several_values_for_a_single_input_name_it():
    body = solve_request(
        "/hops/t",
        {"site": ("Text", ["s"]), "points": ("Point", [(1, 2, 3)]), "width": ("Number", [1, 2])},
    )
    with pytest.raises(HopsInputError, match="^input 'width' of T takes one value, not 2$"):
        read_inputs(COMPONENT, body)
