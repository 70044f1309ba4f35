"""What each kind of event of a site's log says: one frozen dataclass per kind.

An event row (service.storage.events.add_event) keeps the class's ``kind`` and its
``payload()``, a JSON object; a stream sends them as ``event: <kind>`` and
``data: <payload>`` (service.watch.feed). The payload's keys are the fields, in order.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, ClassVar, Literal

if TYPE_CHECKING:
    from embank.schemas.machines import PosePublic

EventKind = Literal[
    "survey", "survey_failed", "revision", "progress", "checks", "job_failed", "spec", "pose"
]
ChecksState = Literal["pending", "done", "failed"]  # of a revision's design checks
Payload = dict[str, object]  # a JSON object


@dataclass(frozen=True)
class _Fields:
    """A payload made of the dataclass's fields (tuples as lists, mappings as dicts)."""

    def payload(self) -> Payload:
        doc: Payload = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                value = list(value)
            elif isinstance(value, Mapping):
                value = dict(value)
            doc[f.name] = value
        return doc


@dataclass(frozen=True)
class SurveyEvent(_Fields):
    """A survey was stored (service.storage.store.add_survey); its jobs are queued with it."""

    kind: ClassVar[Literal["survey"]] = "survey"
    site: str
    survey_id: int
    source: str


@dataclass(frozen=True)
class SurveyFailedEvent(_Fields):
    """A survey was refused as implausible (its heights, or against the site's state);
    nothing was stored."""

    kind: ClassVar[Literal["survey_failed"]] = "survey_failed"
    site: str
    source: str
    error: str
    overlap_share: float | None  # None: the site had no state to overlap
    median_abs_dz_m: float | None  # None: no cell overlaps


@dataclass(frozen=True)
class RevisionEvent(_Fields):
    """A revision of a design was stored (service.storage.store.insert_revision)."""

    kind: ClassVar[Literal["revision"]] = "revision"
    site: str
    design_id: int
    number: int
    survey_id: int
    balanced: bool
    cause: str  # the job's: "survey", "design" or "spec"


@dataclass(frozen=True)
class ProgressEvent(_Fields):
    """The build's progress against a revision (service.pipeline.progress), stored with it."""

    kind: ClassVar[Literal["progress"]] = "progress"
    site: str
    design_id: int
    number: int
    survey_id: int
    moved_share: float | None
    mean_error_m: float | None
    mean_error_by_part_m: Mapping[str, float]
    p95_abs_error_m: float | None


@dataclass(frozen=True)
class ChecksEvent(_Fields):
    """The design checks of a stored revision are done, or failed with the reason
    (service.pipeline.revision_checks); the revision itself was announced before them."""

    kind: ClassVar[Literal["checks"]] = "checks"
    site: str
    design_id: int
    number: int
    state: ChecksState  # "done" or "failed"
    error: str | None  # why they failed; None when done


@dataclass(frozen=True)
class JobFailedEvent(_Fields):
    """A revision job ended failed (service.pipeline.jobs.fail_job).

    design_state: "failed" when the design's first revision failed (it gets no more),
    "removed" when the design was deleted with it; left out of the payload when None.
    """

    kind: ClassVar[Literal["job_failed"]] = "job_failed"
    site: str
    design_id: int
    job_id: int
    error: str
    design_state: Literal["failed", "removed"] | None = None

    def payload(self) -> Payload:
        doc = super().payload()
        if self.design_state is None:
            del doc["design_state"]
        return doc


@dataclass(frozen=True)
class SpecEvent(_Fields):
    """A design's spec changed: the paths that changed, those of locked parts among them
    once building had started, and whether the client confirmed those."""

    kind: ClassVar[Literal["spec"]] = "spec"
    site: str
    design_id: int
    changed: tuple[str, ...]
    locked_changed: tuple[str, ...]
    confirmed: bool


@dataclass(frozen=True)
class PoseEvent:
    """A machine reported its pose (service.ros.machines); the payload is the wire model's."""

    kind: ClassVar[Literal["pose"]] = "pose"
    pose: PosePublic

    def payload(self) -> Payload:
        return self.pose.model_dump(mode="json")


Event = (
    SurveyEvent
    | SurveyFailedEvent
    | RevisionEvent
    | ProgressEvent
    | ChecksEvent
    | JobFailedEvent
    | SpecEvent
    | PoseEvent
)
