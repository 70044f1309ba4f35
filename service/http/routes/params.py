"""Path parameters shared by the routes, bounded so no value overflows a database integer."""

from __future__ import annotations

from typing import Annotated

from fastapi import Path

from embank.schemas.service import MAX_ID, MAX_NUMBER, SITE_NAME_PATTERN

DesignId = Annotated[int, Path(ge=1, le=MAX_ID, description="design id")]
SurveyId = Annotated[int, Path(ge=1, le=MAX_ID, description="survey id")]
RevisionNumber = Annotated[
    int, Path(ge=1, le=MAX_NUMBER, description="revision number (1, 2, ...)")
]
SiteName = Annotated[str, Path(pattern=SITE_NAME_PATTERN, description="site name")]
