"""pipeline.engine.spec_summary: what a design shows besides its spec, read from the stored
document with the defaults the parser declares (design.spec_fields), never a copy of them."""

from __future__ import annotations

import pytest

from embank.design.spec import parse_spec
from embank.service.pipeline.engine import spec_summary

LINE = [[0.0, 0.0], [10.0, 0.0]]
TRIANGLE = {"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "faces": [[0, 1, 2]]}


def test_a_spec_that_leaves_everything_out_shows_what_parse_spec_fills_in():
    doc = {"design_line": LINE}
    spec = parse_spec(doc)
    assert spec_summary(doc) == {
        "kind": "embankment",
        "swell_factor": spec.soil.swell_factor,
        "max_slope_deg": spec.soil.max_slope_deg,
        "locked_parts": [part.key for part in spec.locked_parts],
        "free_parts": [spec.balance.free_parameter],
    }
    assert spec_summary(doc)["locked_parts"] == ["swale", "front_face"]


def test_the_fields_a_spec_gives_are_shown_as_given():
    doc = {
        "design_line": LINE,
        "soil": {"swell_factor": 1.2, "max_slope_deg": 38},
        "balance": {"free_parameter": "back_face.slope_deg"},
        "rebalance": {"locked_parts": ["swale"]},
    }
    assert spec_summary(doc) == {
        "kind": "embankment",
        "swell_factor": 1.2,
        "max_slope_deg": 38.0,
        "locked_parts": ["swale"],
        "free_parts": ["back_face.slope_deg"],
    }


def test_mesh_plans_lock_nothing_and_free_nothing():
    doc = {"kind": "mesh_plans", "plans": [TRIANGLE], "soil": {"swell_factor": 1.1}}
    assert parse_spec(doc).soil.swell_factor == 1.1
    assert spec_summary(doc) == {
        "kind": "mesh_plans",
        "swell_factor": 1.1,
        "max_slope_deg": 45.0,
        "locked_parts": [],
        "free_parts": [],
    }


@pytest.mark.parametrize("swell", ["1.2", True, None, float("nan")])
def test_a_field_not_of_its_type_shows_the_default(swell):
    # a stand-in engine's spec is stored unparsed: its summary must still be a summary
    doc = {"pad": {}, "soil": {"swell_factor": swell}, "rebalance": "none"}
    summary = spec_summary(doc)
    assert summary["swell_factor"] == 1.05
    assert summary["locked_parts"] == ["swale", "front_face"]
