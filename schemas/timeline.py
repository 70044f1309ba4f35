"""Wire models of a site's dated timeline (GET /v1/sites/{site}/timeline): its surveys by
source, revisions, spec changes and finished design checks, oldest first."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, Field

TimelineKind = Literal["survey", "revision", "spec", "checks"]
TimelineSource = Literal["drone", "machine", "upload"]

TIME_ZONE_DOC = (
    "the site's IANA time zone; null: the site stores none (every time here is UTC with its "
    "offset, the page shows it in the viewer's own zone)"
)


class TimelineEntry(BaseModel):
    """One dated thing that happened on the site."""

    event_id: int = Field(description="the event it was read from (the order, and after=)")
    at: datetime = Field(description="when the service recorded it, UTC with its offset")
    kind: TimelineKind
    source: TimelineSource | None = Field(
        default=None,
        description="a survey's: drone, machine (an excavator's map) or upload (by hand); "
        "null for the other kinds",
    )
    machine: str | None = Field(default=None, description="the machine that sent a survey over ROS")
    taken_at: datetime | None = Field(default=None, description="when a survey was taken (UTC)")
    design: int | None = Field(default=None, description="design id (revision, spec, checks)")
    revision: int | None = Field(default=None, description="revision number (revision, checks)")
    survey: int | None = Field(default=None, description="survey id (survey, revision)")
    state: Literal["done", "failed"] | None = Field(default=None, description="of the checks")
    sentence: str = Field(description="the entry in words, one line")
    href: str = Field(description="the API path of what it is about")


class TimelinePublic(BaseModel):
    site: str
    time_zone: str | None = Field(default=None, description=TIME_ZONE_DOC)
    entries: list[TimelineEntry] = Field(description="oldest first")
    next_after: int | None = Field(
        description="more entries follow: ask again with after= this; null at the end"
    )
