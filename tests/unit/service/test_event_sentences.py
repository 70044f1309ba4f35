"""Each event in words, as the stream sends it and the site page shows it: exact lines from
the payloads of service.storage.event_payloads, and the short form when a field is missing."""

from __future__ import annotations

import json
import math

import pytest

from embank.service.storage.event_sentences import sentence_of
from embank.service.watch.feed import feed_event


@pytest.mark.parametrize(
    ("kind", "payload", "line"),
    [
        ("survey", {"site": "s", "survey_id": 12, "source": "excavator"},
         "survey 12 from excavator stored"),
        ("survey_failed", {"source": "drone", "error": "too far", "overlap_share": 0.125,
                           "median_abs_dz_m": 0.0425},
         "a survey from drone was refused: too far (overlap 13 %, median |dz| 43 mm)"),
        ("survey_failed", {"source": "drone", "error": "bad file", "overlap_share": None},
         "a survey from drone was refused: bad file"),
        ("revision", {"design_id": 2, "number": 8, "survey_id": 12, "cause": "survey",
                      "balanced": True},
         "revision 8 of design 2 from survey 12 after a new survey, balanced"),
        ("revision", {"design_id": 2, "number": 9, "survey_id": 12, "cause": "undo",
                      "balanced": False},
         "revision 9 of design 2 from survey 12 after undo, not balanced"),
        ("progress", {"design_id": 2, "number": 8, "survey_id": 12, "moved_share": 0.035,
                      "mean_error_m": 0.0314, "p95_abs_error_m": 0.0905},
         "progress of design 2 revision 8 after survey 12: 4 % moved, mean error 31 mm, "
         "95 % within 91 mm"),
        ("checks", {"design_id": 2, "number": 8, "state": "failed", "error": "no outlet"},
         "checks of design 2 revision 8 failed: no outlet"),
        ("checks", {"design_id": 2, "number": 8, "state": "done"},
         "checks of design 2 revision 8 done"),
        ("job_failed", {"design_id": 2, "error": "killed", "design_state": "failed"},
         "a revision job of design 2 failed: killed; the design is failed"),
        ("spec", {"design_id": 2, "changed": ["crest.width_m"], "locked_changed": ["swale"],
                  "confirmed": True},
         "spec of design 2 changed: crest.width_m; locked parts changed: swale (confirmed)"),
        ("spec", {"design_id": 2, "changed": [], "locked_changed": []},
         "spec of design 2 changed: nothing"),
        ("pose", {"machine": "heap1", "x_m": 18.004, "y_m": 2.5, "heading_rad": math.pi / 2},
         "heap1 at x 18.00 m, y 2.50 m, heading 90°"),
        ("forbidden", {"title": "Forbidden", "detail": "the token was revoked"},
         "the stream ended: the token was revoked"),
    ],
)  # fmt: skip
def test_each_kind_reads_as_its_line(kind, payload, line):
    assert sentence_of(kind, payload) == line


def test_a_payload_missing_a_field_or_an_unknown_kind_reads_as_its_plain_fields():
    assert sentence_of("revision", {"design_id": 2, "ok": True}) == "revision: design_id 2, ok true"
    assert sentence_of("new_kind", {"a": None, "b": [1], "c": 1.5}) == "new kind: a null, c 1.5"


def test_the_stream_sends_the_line_beside_the_payload_fields():
    payload = {"site": "s", "survey_id": 3, "source": "drone"}
    event = feed_event(7, "survey", payload)
    data = json.loads(event.frame.decode().split("data: ", 1)[1])
    assert data == {**payload, "sentence": "survey 3 from drone stored"}
    assert event.payload == payload  # the stored payload itself is unchanged
