"""RevisionResult and Volumes: typed values, the JSON document of the volumes, identity ==."""

from __future__ import annotations

import json
import pickle
from dataclasses import replace

import pytest

from embank.design.result import PartVolumes, PlanStatus, Volumes
from embank.design.spec import parse_spec

EMBANKMENT_KEYS = {
    "cut_m3",
    "fill_m3",
    "net_m3",
    "swell_factor",
    "cut_so_far_m3",
    "fill_so_far_m3",
    "unplaced_m3",
    "parts",
    "imbalance_m3",
    "needed_m3",
    "available_m3",
    "free_parameter",
    "free_value",
    "balanced",
    "message",
}


def test_as_dict_writes_the_set_fields_and_the_net_volume():
    v = Volumes(
        cut_m3=2.0,
        fill_m3=2.5,
        swell_factor=1.25,
        parts={"swale": PartVolumes(2.0, 0.0), "crest": PartVolumes(0.0, 2.5)},
        imbalance_m3=0.0,
        balanced=True,
    )
    assert v.as_dict() == {
        "cut_m3": 2.0,
        "fill_m3": 2.5,
        "net_m3": 0.5,
        "swell_factor": 1.25,
        "imbalance_m3": 0.0,
        "balanced": True,
        "parts": {
            "swale": {"cut_m3": 2.0, "fill_m3": 0.0},
            "crest": {"cut_m3": 0.0, "fill_m3": 2.5},
        },
    }


def test_as_dict_of_bare_volumes_holds_no_parts_and_no_plans():
    assert Volumes(cut_m3=1.0, fill_m3=1.0, swell_factor=1.0).as_dict() == {
        "cut_m3": 1.0,
        "fill_m3": 1.0,
        "net_m3": 0.0,
        "swell_factor": 1.0,
    }


def test_as_dict_lists_the_plans_in_order():
    v = Volumes(
        cut_m3=0.0,
        fill_m3=3.0,
        swell_factor=1.05,
        active_plan=1,
        plans=(PlanStatus("a", 12, 0.01, True), PlanStatus("b", 0, 0.5, False)),
    )
    doc = v.as_dict()
    assert doc["active_plan"] == 1
    assert doc["plans"] == [
        {"name": "a", "cells": 12, "mean_abs_error_m": 0.01, "complete": True},
        {"name": "b", "cells": 0, "mean_abs_error_m": 0.5, "complete": False},
    ]


def test_an_embankment_revision_stores_the_keys_it_always_stored(first_revision):
    doc = first_revision.volumes.as_dict()
    assert set(doc) == EMBANKMENT_KEYS
    assert set(doc["parts"]) == {"swale", "front_face", "crest", "back_face"}
    assert doc["free_parameter"] == first_revision.free_parameter == "crest.height_m"
    assert doc["imbalance_m3"] == first_revision.imbalance_m3
    assert json.loads(json.dumps(doc, allow_nan=False)) == doc


def test_volumes_are_frozen_values(first_revision):
    v = first_revision.volumes
    with pytest.raises(AttributeError):
        v.cut_m3 = 0.0
    assert Volumes(1.0, 2.0, 1.05) == Volumes(1.0, 2.0, 1.05)


TRIANGLE_PLANS = {
    "kind": "mesh_plans",
    "plans": [{"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 1]], "faces": [[0, 1, 2]]}],
}


def test_array_holding_design_values_compare_by_identity(spec_doc, first_revision):
    a, b = parse_spec(spec_doc), parse_spec(spec_doc)
    assert (a == b) is False and (a == a) is True  # raised "truth value ... ambiguous" before
    twin = replace(first_revision)
    assert (twin == first_revision) is False and (first_revision == first_revision) is True
    plan, other = parse_spec(TRIANGLE_PLANS).plans[0], parse_spec(TRIANGLE_PLANS).plans[0]
    assert (plan == other) is False and (plan == plan) is True


def test_the_parts_of_volumes_are_read_only_and_plans_a_tuple():
    given = {"crest": PartVolumes(0.0, 1.0)}
    v = Volumes(0.0, 1.0, 1.05, parts=given, plans=[PlanStatus("a", 1, 0.0, True)])
    given["swale"] = PartVolumes(1.0, 0.0)
    assert list(v.parts) == ["crest"]
    with pytest.raises(TypeError):
        v.parts["swale"] = PartVolumes(1.0, 0.0)
    assert v.plans == (PlanStatus("a", 1, 0.0, True),)


def test_volumes_pickle_to_equal_read_only_values():
    """A revision crosses to and from a compute process (service.compute.processes) by pickle."""
    volumes = Volumes(
        1.0,
        2.0,
        1.05,
        parts={"crest": PartVolumes(0.5, 1.5)},
        plans=[PlanStatus("a", 3, 0.1, True)],
    )
    back = pickle.loads(pickle.dumps(volumes))
    assert back == volumes
    assert back.as_dict() == volumes.as_dict()
    with pytest.raises(TypeError):
        back.parts["crest"] = PartVolumes(0.0, 0.0)  # type: ignore[index]
