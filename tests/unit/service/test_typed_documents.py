"""The typed volumes and errors by part send back the JSON they were given: the keys stored,
unknown ones too, and no null for a field a document lacks (clients of the dicts keep working)."""

from __future__ import annotations

import json
from datetime import UTC, datetime

from embank.design.result import PartVolumes, PlanStatus, Volumes
from embank.schemas.service import (
    ErrorsByPartPublic,
    PartVolumesPublic,
    RevisionPublic,
    VolumesPublic,
)

VOLUMES = Volumes(
    cut_m3=12.5,
    fill_m3=13.125,
    swell_factor=1.05,
    balanced=True,
    parts={"swale": PartVolumes(cut_m3=12.5, fill_m3=0.0)},
    plans=[PlanStatus(name="rough", cells=40, mean_abs_error_m=0.25, complete=False)],
)


def test_the_volumes_document_comes_back_as_it_was_stored():
    stored = VOLUMES.as_dict() | {"checks": {"ponds": 0}, "added_later_m3": 1.5}
    typed = VolumesPublic(**stored)
    assert json.loads(typed.model_dump_json()) == stored
    assert (
        isinstance(typed.parts["swale"], PartVolumesPublic) and typed.parts["swale"].cut_m3 == 12.5
    )
    assert typed.plans[0].cells == 40 and typed.net_m3 == 13.125 - 12.5


def test_the_typed_documents_read_like_the_dicts_they_were():
    typed = VolumesPublic(**VOLUMES.as_dict())
    assert typed["cut_m3"] == 12.5 and typed.get("fill_m3") == 13.125
    assert typed.get("needed_m3") is None and typed.get("needed_m3", 0.0) == 0.0
    assert "needed_m3" not in json.loads(typed.model_dump_json())


def test_a_revision_sends_only_the_parts_with_an_error():
    revision = RevisionPublic(
        design_id=1,
        number=2,
        cause="survey",
        survey_id=3,
        created_at=datetime(2026, 1, 1, tzinfo=UTC),
        volumes=VolumesPublic(cut_m3=1.0, fill_m3=1.05),
        free_parameter="crest.height_m",
        free_value=0.6,
        balanced=True,
        imbalance_m3=0.0,
        mean_error_m=0.1,
        mean_error_by_part_m=ErrorsByPartPublic(swale=0.125),
        moved_share=0.5,
        etag='"e"',
    )
    sent = json.loads(revision.model_dump_json())
    assert sent["volumes"] == {"cut_m3": 1.0, "fill_m3": 1.05}
    assert sent["mean_error_by_part_m"] == {"swale": 0.125}
    empty = revision.model_copy(update={"mean_error_by_part_m": ErrorsByPartPublic()})
    assert json.loads(empty.model_dump_json())["mean_error_by_part_m"] == {}
