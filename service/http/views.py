"""ORM rows -> wire models (schemas.service).

The routes hand rows from service.storage over unread; the columns are read here. A text
column holding one of a Literal's values (a survey's source, a design's state) is cast to it:
the service writes nothing else there.
"""

from __future__ import annotations

from typing import cast

from embank.schemas.maps import FramePayload
from embank.schemas.service import (
    DesignLinePublic,
    DesignPublic,
    DesignState,
    ErrorsByPartPublic,
    JobPublic,
    LocalOrigin,
    RevisionCause,
    RevisionChecksPublic,
    RevisionPublic,
    SitePublic,
    StateSurvey,
    SurveyPublic,
    SurveySource,
    VolumesPublic,
)
from embank.service.pipeline.engine import spec_summary
from embank.service.storage import models, store


def etag_of(design_id: int, number: int, checks_state: str | None) -> str:
    """A revision's ETag: it changes when its checks follow (pending -> done or failed)."""
    tail = f"-checks-{checks_state}" if checks_state else ""
    return f'"d{design_id}-r{number}{tail}"'


def site_public(
    site: models.Site, *, survey_count: int, latest_survey_id: int | None
) -> SitePublic:
    return SitePublic(
        id=site.id,
        name=site.name,
        frame=FramePayload.from_domain(store.site_frame(site)),
        description=site.description,
        local_origin=LocalOrigin.of(store.site_local_origin_m(site)),
        local_origin_default=site.local_origin_x_m is None,
        height_margin_m=site.height_margin_m,
        created_at=site.created_at,
        survey_count=survey_count,
        latest_survey_id=latest_survey_id,
    )


def survey_public(
    survey: models.Survey, site: models.Site, jobs: list[int] | None = None
) -> SurveyPublic:
    return SurveyPublic(
        id=survey.id,
        site=site.name,
        source=cast(SurveySource, survey.source),
        taken_at=survey.taken_at,
        created_at=survey.created_at,
        input_format=survey.input_format,
        valid_share=survey.valid_share,
        reprojected_from=survey.reprojected_from,
        jobs=jobs or [],
    )


def design_public(design: models.Design, site: models.Site) -> DesignPublic:
    summary = spec_summary(design.spec)
    return DesignPublic(
        id=design.id,
        site=site.name,
        name=design.name,
        spec=design.spec,
        kind=summary["kind"],
        swell_factor=summary["swell_factor"],
        max_slope_deg=summary["max_slope_deg"],
        locked_parts=summary["locked_parts"],
        free_parts=summary["free_parts"],
        state=cast(DesignState, design.state),
        original_survey_id=design.original_survey_id,
        created_at=design.created_at,
        latest_revision=design.last_number,
    )


def state_survey(survey: models.Survey, counts: dict[int, int]) -> StateSurvey:
    """A survey of a site's fused state, with how many cells it set (counts: by survey id)."""
    return StateSurvey(
        survey_id=survey.id,
        source=survey.source,
        taken_at=survey.taken_at,
        cells=counts[survey.id],
    )


def job_public(job: models.Job) -> JobPublic:
    return JobPublic.model_validate(job, from_attributes=True)


def _checks_headline(stored: dict | None) -> RevisionChecksPublic | None:
    """The stored headline of a revision's checks (service.pipeline.revision_checks.headline)."""
    if not isinstance(stored, dict):
        return None
    return RevisionChecksPublic(
        **{k: v for k, v in stored.items() if k in RevisionChecksPublic.model_fields}
    )


def revision_public(revision: models.Revision) -> RevisionPublic:
    checks = _checks_headline((revision.volumes or {}).get("checks"))
    return RevisionPublic(
        design_id=revision.design_id,
        number=revision.number,
        cause=cast(RevisionCause, revision.cause),
        survey_id=revision.survey_id,
        created_at=revision.created_at,
        volumes=VolumesPublic(**(revision.volumes or {})),
        free_parameter=revision.free_parameter,
        free_value=revision.free_value,
        balanced=revision.balanced,
        imbalance_m3=revision.imbalance_m3,
        mean_error_m=revision.mean_error_m,
        mean_error_by_part_m=ErrorsByPartPublic(**(revision.mean_error_by_part_m or {})),
        p95_abs_error_m=revision.p95_abs_error_m,
        moved_share=revision.moved_share,
        checks=checks,
        etag=etag_of(revision.design_id, revision.number, checks.state if checks else None),
    )


def design_line_public(revision: models.Revision) -> DesignLinePublic:
    return DesignLinePublic(design_line_xy=[list(map(float, xy)) for xy in revision.design_line])
