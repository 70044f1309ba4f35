"""The event log's payloads: one class per kind, its fields the payload's keys in order."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import get_args

import pytest

from embank.schemas.machines import PosePublic
from embank.service.storage import models
from embank.service.storage.db import Database
from embank.service.storage.event_payloads import (
    Event,
    EventKind,
    JobFailedEvent,
    PoseEvent,
    ProgressEvent,
    RevisionEvent,
    SpecEvent,
    SurveyEvent,
    SurveyFailedEvent,
)
from embank.service.storage.events import add_event, events_after


def test_every_event_kind_has_one_class_and_every_class_a_kind():
    kinds = [cls.kind for cls in get_args(Event)]
    assert sorted(kinds) == sorted(get_args(EventKind))


def test_a_survey_event_says_where_which_and_from_whom():
    event = SurveyEvent("quarry", 7, "drone")
    assert event.payload() == {"site": "quarry", "survey_id": 7, "source": "drone"}


def test_a_refused_survey_keeps_an_unknown_median_as_null():
    event = SurveyFailedEvent("quarry", "excavator", "overlaps 2.0%", 0.02, None)
    assert event.payload() == {
        "site": "quarry",
        "source": "excavator",
        "error": "overlaps 2.0%",
        "overlap_share": 0.02,
        "median_abs_dz_m": None,
    }


def test_a_revision_and_its_progress_share_site_design_number_and_survey():
    revision = RevisionEvent("quarry", 3, 2, 9, True, "survey")
    progress = ProgressEvent("quarry", 3, 2, 9, 0.25, 0.125, {"swale": 0.5}, 0.75)
    assert revision.payload() == {
        "site": "quarry",
        "design_id": 3,
        "number": 2,
        "survey_id": 9,
        "balanced": True,
        "cause": "survey",
    }
    assert progress.payload() == {
        "site": "quarry",
        "design_id": 3,
        "number": 2,
        "survey_id": 9,
        "moved_share": 0.25,
        "mean_error_m": 0.125,
        "mean_error_by_part_m": {"swale": 0.5},
        "p95_abs_error_m": 0.75,
    }


def test_a_failed_job_names_the_design_state_only_when_it_changed():
    kept = JobFailedEvent("quarry", 3, 11, "boom")
    failed = JobFailedEvent("quarry", 3, 11, "boom", "failed")
    assert kept.payload() == {"site": "quarry", "design_id": 3, "job_id": 11, "error": "boom"}
    assert failed.payload() == {**kept.payload(), "design_state": "failed"}


def test_a_spec_event_lists_its_paths_as_json_lists():
    event = SpecEvent("quarry", 3, ("crest.height_m", "line"), ("line",), True)
    assert event.payload() == {
        "site": "quarry",
        "design_id": 3,
        "changed": ["crest.height_m", "line"],
        "locked_changed": ["line"],
        "confirmed": True,
    }


def test_a_pose_event_carries_the_wire_model_of_the_pose():
    at = datetime(2024, 5, 1, 12, 0, tzinfo=UTC)
    pose = PosePublic(
        id=4, machine="cat", design_id=3, x_m=1.5, y_m=-2.0, heading_rad=0.5, created_at=at
    )
    assert PoseEvent(pose).payload() == pose.model_dump(mode="json")


@pytest.fixture
def session_and_site():
    """A write session on a new in-memory database and the id of its one site."""
    db = Database("sqlite://")
    models.Base.metadata.create_all(db.write_engine)
    with db.write() as session:
        site = models.Site(
            name="quarry", origin_x_m=0.0, origin_y_m=0.0, resolution_m=1.0, rows=2, cols=2
        )
        session.add(site)
        session.flush()
        yield session, site.id
    db.dispose()


def test_add_event_stores_the_kind_and_payload_of_an_event(session_and_site):
    session, site = session_and_site
    add_event(session, site, SurveyEvent("quarry", 7, "drone"))
    add_event(session, site, SpecEvent("quarry", 3, ("crest.width_m",), (), True))
    rows = events_after(session, site, 0)
    assert [(row.kind, row.payload) for row in rows] == [
        ("survey", {"site": "quarry", "survey_id": 7, "source": "drone"}),
        (
            "spec",
            {
                "site": "quarry",
                "design_id": 3,
                "changed": ["crest.width_m"],
                "locked_changed": [],
                "confirmed": True,
            },
        ),
    ]
