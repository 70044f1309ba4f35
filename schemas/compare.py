"""Wire models of a comparison of two states of a site (GET .../compare): the volumes between
them (terrain.compare) and the two states as the API lists them."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from embank.schemas.service import RevisionPublic, SurveyPublic


class VolumesBetween(BaseModel):
    """The soil moved from one state to the other, on the cells known in both."""

    model_config = ConfigDict(populate_by_name=True)

    cut_m3: float = Field(description="volume where `to` lies below `from` (soil gone) [m3]")
    fill_m3: float = Field(description="volume where `to` lies above `from` (soil placed) [m3]")
    net_m3: float = Field(description="fill_m3 - cut_m3 [m3]")
    known_cells: int = Field(description="cells where both heights are known: the ones counted")
    cells: int = Field(description="cells of the site grid")
    cell_area_m2: float


class RevisionsCompared(VolumesBetween):
    """Two revisions' desired surfaces; each carries its mean error by part as stored
    (mean_error_m, mean_error_by_part_m against the survey that caused it)."""

    design_id: int
    from_: RevisionPublic = Field(alias="from")
    to: RevisionPublic


class SurveysCompared(VolumesBetween):
    """Two surveys' maps."""

    from_: SurveyPublic = Field(alias="from")
    to: SurveyPublic
