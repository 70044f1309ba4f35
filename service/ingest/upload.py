"""A survey upload as one command (``SurveyUpload``) and its one use case (``handle_upload``):
decode the body on the site's grid, answer a repeated Idempotency-Key again, accept the map
through the revision pipeline (service.pipeline.revisions.accept_survey).

Idempotency: an upload with a key stores the key with the sha256 of what a retry must
repeat (its format, source, replaces_reference, taken_at and bytes). The same key again gets
the stored survey back, replayed; with anything else different, a 422. Of two concurrent
uploads with one key, the second fails on the key's unique constraint and replays the first.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Generic, TypeVar

from sqlalchemy.exc import IntegrityError

from embank.service.errors import SiteBacklogged, Unprocessable
from embank.service.http.limits import upload_limits
from embank.service.ingest.decodes import SurveyDecoder
from embank.service.pipeline.jobs import site_unfinished_jobs
from embank.service.pipeline.revisions import RevisionPipeline, SurveyIntake
from embank.service.settings import Settings
from embank.service.storage import models, store
from embank.service.storage.db import Database

T = TypeVar("T")
# The request's answer from the stored survey, its site and its job ids; made before the
# commit of a new survey, so a failure making it stores nothing.
Present = Callable[[models.Survey, models.Site, list[int]], T]

BACKLOG_RETRY_AFTER_S = 5  # whole seconds, as Retry-After takes them
TAKEN_AT_RANGE = (datetime(1970, 1, 1, tzinfo=UTC), datetime(2200, 1, 1, tzinfo=UTC))


@dataclass(frozen=True)
class SurveyUpload:
    """One upload of a survey: the body in `format` (service.ingest.maps_in.FORMATS) for
    `site`, and how it is to be accepted."""

    site: str
    body: bytes = field(repr=False)
    format: str
    source: str  # drone, excavator or manual
    taken_at: datetime | None = None  # in UTC (taken_at_utc); None: taken when accepted
    replaces_reference: bool = False
    idempotency_key: str | None = None  # checked_key
    role: str = "admin"  # whose upload limits apply (service.http.limits.upload_limits)


@dataclass(frozen=True)
class Uploads:
    """What uploads are handled with (service.http.context.Context.uploads)."""

    db: Database
    decoder: SurveyDecoder
    pipeline: RevisionPipeline
    settings: Settings
    stopping: Callable[[], bool]  # the service is shutting down: a decode stops


@dataclass(frozen=True)
class Uploaded(Generic[T]):
    answer: T  # what present() made
    replayed: bool  # the answer of an earlier upload with the same Idempotency-Key


def handle_upload(uploads: Uploads, upload: SurveyUpload, present: Present[T]) -> Uploaded[T]:
    """Decode, replay or accept the upload; present() makes the answer either way.

    Raises what decoding (MapRejected, PayloadTooLarge, NotReady) and the pipeline
    (SurveyImplausible) raise, SiteBacklogged before any work for a site with too many
    jobs waiting, and Unprocessable for a key used with another upload.
    """
    idempotency = None
    if upload.idempotency_key is not None:
        idempotency = (upload.idempotency_key, request_sha256(upload))
    with uploads.db.read() as session:
        site = store.get_site(session, upload.site)
        frame = store.site_frame(site)
        if idempotency is not None:
            replay = _replay(session, site, idempotency, present)
            if replay is not None:
                return Uploaded(replay, True)
        check_backlog(session, site, uploads.settings.site_max_pending_jobs)
    decoded = uploads.decoder.decode(
        upload.body,
        upload.format,
        frame,
        limits=upload_limits(uploads.settings, upload.role),
        timeout_s=uploads.settings.decode_timeout_s,
        stopping=uploads.stopping,
    )
    made: list[T] = []
    try:
        intake = SurveyIntake(
            source=upload.source,
            input_format=decoded.input_format,
            taken_at=upload.taken_at,
            reprojected_from=decoded.reprojected_from,
            replaces_reference=upload.replaces_reference,
            idempotency=idempotency,
        )
        uploads.pipeline.accept_survey(
            upload.site,
            decoded.elevation,
            intake,
            lambda row, site_row, job_ids: made.append(present(row, site_row, job_ids)),
        )
        return Uploaded(made[0], False)
    except IntegrityError:
        if idempotency is None:
            raise
    with uploads.db.read() as session:  # a concurrent upload with the same key won
        replay = _replay(session, site, idempotency, present)
        if replay is None:
            raise Unprocessable(f"Idempotency-Key {idempotency[0]!r} could not be stored")
        return Uploaded(replay, True)


def check_backlog(session, site: models.Site, max_pending: int) -> None:
    """SiteBacklogged (503, Retry-After) while the site has more than max_pending unfinished
    jobs: an upload then would only lengthen the queue (a replay above is still answered)."""
    pending = site_unfinished_jobs(session, site.id)
    if pending > max_pending:
        raise SiteBacklogged(
            f"site {site.name!r} has {pending} jobs waiting, more than the limit of "
            f"{max_pending} (site_max_pending_jobs); send the survey again in "
            f"{BACKLOG_RETRY_AFTER_S} s",
            headers={"Retry-After": str(BACKLOG_RETRY_AFTER_S)},
        )


def request_sha256(upload: SurveyUpload) -> str:
    """The hash of what a retry with the same Idempotency-Key must repeat."""
    parts = [
        upload.format.encode(),
        upload.source.encode(),
        str(upload.replaces_reference).encode(),
        upload.body,
    ]
    if upload.taken_at is not None:  # absent: the hash of keys stored before it counted
        parts.append(upload.taken_at.isoformat().encode())
    return hashlib.sha256(b"|".join(parts)).hexdigest()


def _replay(
    session, site: models.Site, idempotency: tuple[str, str], present: Present[T]
) -> T | None:
    """The answer of the upload stored with the key; None for a new key."""
    key, request_hash = idempotency
    keyed = store.keyed_survey(session, site, key)
    if keyed is None:
        return None
    stored_hash, survey = keyed
    if stored_hash != request_hash:
        raise Unprocessable(
            f"Idempotency-Key {key!r} was used before for a different upload "
            "(its format, source, taken_at or bytes differ)"
        )
    return present(survey, site, [job.id for job in store.survey_jobs(session, survey)])


def checked_key(key: str | None) -> str | None:
    """The Idempotency-Key as given; Unprocessable unless it is printable ASCII."""
    if key is not None and not (key.isascii() and key.isprintable()):
        raise Unprocessable("Idempotency-Key must be printable ASCII")
    return key


def taken_at_utc(taken_at: datetime | None) -> datetime | None:
    """taken_at in UTC (SQLite keeps no offset, so a local time would read back shifted);
    Unprocessable outside 1970..2200 (checked on the wall time first:
    9999-12-31T23:59:59-14:00 overflows when converted)."""
    if taken_at is None:
        return None
    low, high = TAKEN_AT_RANGE
    outside = f"taken_at {taken_at.isoformat()} is outside {low.date()} .. {high.date()}"
    if not low.year <= taken_at.year < high.year:
        raise Unprocessable(outside)
    taken = models.as_utc(taken_at)
    if not low <= taken < high:
        raise Unprocessable(outside)
    return taken
