"""A site's timeline as the API sends it: one entry per stored event of a timeline kind, in
words, filtered, and as CSV.

The sentences are the live events' (service.storage.event_sentences), so an entry reads alike
in the timeline and in the stream; a survey's adds the machine that sent it and its share of
the site.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from dataclasses import dataclass

from embank.schemas.timeline import TimelineEntry, TimelineSource
from embank.service.storage.event_sentences import percent_words, sentence_of
from embank.service.storage.timeline import TimelineEvent

# a survey's stored source (schemas.service.SurveySource) as the timeline names it
SOURCE_OF: dict[str, TimelineSource] = {
    "drone": "drone",
    "excavator": "machine",
    "manual": "upload",
}
CSV_COLUMNS = (
    "event_id",
    "at",
    "kind",
    "source",
    "machine",
    "taken_at",
    "design",
    "revision",
    "survey",
    "state",
    "sentence",
    "href",
)


@dataclass(frozen=True)
class TimelineFilter:
    """What a timeline keeps: an entry whose field holds another value than asked is left
    out; one without that field (a revision has no source, a survey no design) stays."""

    kinds: frozenset[str] | None = None
    sources: frozenset[str] | None = None
    design: int | None = None

    def keeps(self, entry: TimelineEntry) -> bool:
        if self.kinds is not None and entry.kind not in self.kinds:
            return False
        if self.sources is not None and entry.source not in (None, *self.sources):
            return False
        return self.design is None or entry.design is None or entry.design == self.design


def entry_of(site: str, event: TimelineEvent) -> TimelineEntry:
    """The timeline entry of one stored event."""
    said = _FIELDS[event.kind](f"/v1/sites/{site}", event)
    return TimelineEntry.model_validate(
        {"event_id": event.event_id, "at": event.at, "kind": event.kind, **said}
    )


def _survey(base: str, event: TimelineEvent) -> dict[str, object]:
    p, facts = event.payload, event.survey
    source = SOURCE_OF.get(str(p.get("source")), "upload")
    machine = facts.machine if facts else None
    who = f"machine {machine}" if machine else source
    share = "" if facts is None else f", {percent_words(facts.valid_share)} of the site"
    return {
        "source": source,
        "machine": machine,
        "taken_at": facts.taken_at if facts else None,
        "survey": p["survey_id"],
        "sentence": f"survey {p['survey_id']} from {who} stored{share}",
        "href": f"{base}/surveys/{p['survey_id']}",
    }


def _spec(base: str, event: TimelineEvent) -> dict[str, object]:
    design = int(event.payload["design_id"])
    sentence = sentence_of("spec", event.payload)
    return {"design": design, "sentence": sentence, "href": f"{base}/designs/{design}"}


def _checks(base: str, event: TimelineEvent) -> dict[str, object]:
    p, design, number = event.payload, int(event.payload["design_id"]), int(event.payload["number"])
    state = "failed" if p.get("state") == "failed" else "done"
    said = f"failed: {p.get('error')}" if state == "failed" else state
    return {
        "design": design,
        "revision": number,
        "state": state,
        "sentence": f"checks of design {design} revision {number} {said}",
        "href": f"{base}/designs/{design}/revisions/{number}/checks",
    }


def _revision(base: str, event: TimelineEvent) -> dict[str, object]:
    p, design, number = event.payload, int(event.payload["design_id"]), int(event.payload["number"])
    return {
        "design": design,
        "revision": number,
        "survey": p.get("survey_id"),
        "sentence": sentence_of("revision", p),
        "href": f"{base}/designs/{design}/revisions/{number}",
    }


_FIELDS: dict[str, Callable[[str, TimelineEvent], dict[str, object]]] = {
    "survey": _survey,
    "spec": _spec,
    "checks": _checks,
    "revision": _revision,
}


def timeline_csv(entries: list[TimelineEntry]) -> bytes:
    """A header row, then one row per entry (times in ISO 8601 with their offset, an empty
    field for null)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\r\n")  # RFC 4180
    writer.writerow(CSV_COLUMNS)
    for entry in entries:
        doc = entry.model_dump(mode="json")
        writer.writerow(["" if doc[c] is None else doc[c] for c in CSV_COLUMNS])
    return out.getvalue().encode()
