"""The upload use case (service.ingest.upload) called directly: a real SQLite database and the
real pipeline, no HTTP. Idempotency: a repeated key replays, a reused one is refused, a race
between two uploads with one key replays the winner."""

from __future__ import annotations

import hashlib
import io
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest

from embank.service.errors import Unprocessable
from embank.service.ingest.decodes import InProcessDecoder
from embank.service.ingest.upload import (
    SurveyUpload,
    Uploads,
    checked_key,
    handle_upload,
    request_sha256,
    taken_at_utc,
)
from embank.service.pipeline.engine import DesignPackageEngine
from embank.service.pipeline.revisions import RevisionPipeline
from embank.service.settings import Settings
from embank.service.storage import models, store
from embank.service.storage.db import Database
from embank.service.watch.hub import EventHub
from embank.terrain.frame import MapFrame

FRAME = MapFrame(0.0, 0.0, 1.0, 4, 6, None)
SITE = "upload-site"


def npy_body(offset_m: float = 0.0) -> bytes:
    """A ramp z = col + offset on FRAME, as NPY float32."""
    z = np.tile(np.arange(FRAME.cols, dtype=np.float32), (FRAME.rows, 1)) + offset_m
    out = io.BytesIO()
    np.save(out, z, allow_pickle=False)
    return out.getvalue()


def present(survey: models.Survey, site: models.Site, jobs: list[int]) -> tuple[int, str]:
    return survey.id, site.name


@pytest.fixture
def uploads(tmp_path) -> Uploads:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'upload.db'}")
    db = Database(settings.database_url)
    db.migrate()
    with db.write() as session:
        store.add_site(session, SITE, FRAME, description="")
    hub = EventHub(db, poll_interval_s=1.0)
    pipeline = RevisionPipeline(db, DesignPackageEngine(), hub, settings)
    yield Uploads(db, InProcessDecoder(), pipeline, settings, lambda: False)
    db.dispose()


def survey_count(uploads: Uploads) -> int:
    with uploads.db.read() as session:
        return session.query(models.Survey).count()


def test_an_upload_is_stored_and_its_answer_made_from_the_new_survey(uploads):
    uploaded = handle_upload(uploads, SurveyUpload(SITE, npy_body(), "npy", "drone"), present)
    assert uploaded.replayed is False
    assert uploaded.answer == (1, SITE)
    with uploads.db.read() as session:
        survey = store.get_survey(session, store.get_site(session, SITE), 1)
        assert (survey.source, survey.input_format) == ("drone", "npy")


def test_a_repeated_key_replays_the_stored_survey_and_stores_nothing_more(uploads):
    upload = SurveyUpload(SITE, npy_body(), "npy", "manual", idempotency_key="k-1")
    first = handle_upload(uploads, upload, present)
    again = handle_upload(uploads, upload, present)
    assert (first.replayed, again.replayed) == (False, True)
    assert again.answer == first.answer
    assert survey_count(uploads) == 1


def test_a_key_reused_for_other_bytes_is_refused_naming_the_key(uploads):
    handle_upload(
        uploads, SurveyUpload(SITE, npy_body(), "npy", "manual", idempotency_key="k"), present
    )
    other = SurveyUpload(SITE, npy_body(0.01), "npy", "manual", idempotency_key="k")
    with pytest.raises(Unprocessable, match="Idempotency-Key 'k' was used before for a different"):
        handle_upload(uploads, other, present)
    assert survey_count(uploads) == 1


class RacingDecoder(InProcessDecoder):
    """Stores a rival upload with the same key while the first one decodes."""

    def __init__(self, rival: SurveyUpload):
        self.rival: SurveyUpload | None = rival
        self.uploads: Uploads | None = None
        self.rival_answer: tuple[int, str] | None = None

    def decode(self, body, fmt, site_frame, *, limits, timeout_s, stopping):
        rival, self.rival = self.rival, None  # the rival's own decode goes straight on
        if rival is not None and self.uploads is not None:
            self.rival_answer = handle_upload(self.uploads, rival, present).answer
        return super().decode(
            body, fmt, site_frame, limits=limits, timeout_s=timeout_s, stopping=stopping
        )


def test_of_two_uploads_racing_with_one_key_the_second_replays_the_first(uploads):
    upload = SurveyUpload(SITE, npy_body(), "npy", "manual", idempotency_key="race")
    decoder = RacingDecoder(upload)
    racing = Uploads(uploads.db, decoder, uploads.pipeline, uploads.settings, lambda: False)
    decoder.uploads = racing
    uploaded = handle_upload(racing, upload, present)
    assert uploaded.replayed is True
    assert uploaded.answer == decoder.rival_answer == (1, SITE)
    assert survey_count(uploads) == 1


def test_the_request_hash_is_that_of_format_source_reference_and_bytes_then_taken_at():
    body = npy_body()
    plain = SurveyUpload(SITE, body, "npy", "manual", idempotency_key="k")
    assert request_sha256(plain) == hashlib.sha256(b"npy|manual|False|" + body).hexdigest()
    taken = datetime(2024, 5, 1, 12, tzinfo=UTC)
    dated = SurveyUpload(SITE, body, "npy", "manual", taken_at=taken)
    expected = b"npy|manual|False|" + body + b"|2024-05-01T12:00:00+00:00"
    assert request_sha256(dated) == hashlib.sha256(expected).hexdigest()
    others = [
        SurveyUpload(SITE, body, "json", "manual"),
        SurveyUpload(SITE, body, "npy", "drone"),
        SurveyUpload(SITE, body, "npy", "manual", replaces_reference=True),
        SurveyUpload(SITE, body + b"\0", "npy", "manual"),
    ]
    assert len({request_sha256(u) for u in [plain, dated, *others]}) == 6


def test_taken_at_is_converted_to_utc_and_bounded_on_its_wall_time():
    assert taken_at_utc(None) is None
    assert taken_at_utc(datetime(2024, 5, 1, 12)) == datetime(2024, 5, 1, 12, tzinfo=UTC)
    local = datetime(2024, 5, 1, 14, tzinfo=timezone(timedelta(hours=2)))
    assert taken_at_utc(local) == datetime(2024, 5, 1, 12, tzinfo=UTC)
    late = datetime(9999, 12, 31, 23, 59, 59, tzinfo=timezone(timedelta(hours=-14)))
    with pytest.raises(Unprocessable, match="is outside 1970-01-01 .. 2200-01-01"):
        taken_at_utc(late)
    with pytest.raises(Unprocessable, match="is outside"):  # 1969-12-31T23:00Z
        taken_at_utc(datetime(1970, 1, 1, 0, tzinfo=timezone(timedelta(hours=1))))


def test_an_idempotency_key_must_be_printable_ascii():
    assert checked_key(None) is None
    assert checked_key("abc-123") == "abc-123"
    for bad in ("caf\u00e9", "tab\there", "nl\n"):
        with pytest.raises(Unprocessable, match="printable ASCII"):
            checked_key(bad)
