"""Wire models of the design service API: ``XCreate`` for what comes in, ``XPublic`` for what goes out."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_serializer, model_validator

from embank.schemas.errors import AbsentKeyError
from embank.schemas.maps import FramePayload, MapPayload, NoNulModel
from embank.schemas.roles import Role

SurveySource = Literal["drone", "excavator", "manual"]
DesignState = Literal["active", "archived", "failed"]  # failed: revision 1 never made
DesignChoice = Literal["active", "archived"]  # what a PATCH may set
RevisionCause = Literal["design", "survey", "spec"]  # of a revision and of its job
SITE_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
SITE_SCOPE_PATTERN = r"^(\*|[A-Za-z0-9][A-Za-z0-9_.-]{0,63})$"
MAX_ID = 2**62  # ids are 64-bit signed integers in both databases
MAX_NUMBER = 2**31 - 1  # revision numbers are 32-bit


class _In(NoNulModel):
    """What comes in: no unknown fields, no NUL characters."""


class Problem(BaseModel):
    """RFC 9457 problem details."""

    type: str
    title: str
    status: int
    detail: str
    instance: str | None = None
    errors: list[dict[str, Any]] | None = None


class TokenCreate(_In):
    role: Role
    sites: list[Annotated[str, Field(pattern=SITE_SCOPE_PATTERN)]] = Field(
        min_length=1, max_length=100, description='site names, or ["*"] for all'
    )
    label: str = Field(default="", max_length=200)


class TokenPublic(BaseModel):
    id: int
    role: Role
    sites: list[str]
    label: str
    token: str = Field(description="the secret; shown once, only its sha256 is stored")


class TokenSelf(BaseModel):
    """The calling token's role and sites, for a client that shows only what it may do."""

    id: int | None = Field(description="null when the service runs with --insecure-dev")
    role: Role
    sites: list[str]


class TokenListed(BaseModel):
    """A stored token as listed: never its secret or hash."""

    id: int
    role: Role
    sites: list[str]
    label: str
    revoked: bool
    created_at: datetime


MAX_COORDINATE_M = 1e7  # design.georef.MAX_COORDINATE_M: a local origin's reach
Coordinate = Annotated[float, Field(ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M, allow_inf_nan=False)]


class LocalOrigin(_In):
    """The point of the site's CRS that local coordinates are measured from [m]: ROS frames
    (/tf_static) and local mesh files (STL, GLB, PLY, .3dm's model base point) use it."""

    x_m: Coordinate
    y_m: Coordinate
    z_m: Coordinate = 0.0

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.z_m)

    @classmethod
    def of(cls, origin_m: tuple[float, float, float]) -> LocalOrigin:
        return cls(x_m=origin_m[0], y_m=origin_m[1], z_m=origin_m[2])


LOCAL_ORIGIN_DEFAULT = "null: the frame's lower-left corner rounded down to whole metres, z 0"


HEIGHT_MARGIN_DOC = (
    "a survey's heights must lie within the site's known heights +/- this [m] (never beyond "
    "+/-12,000 m); null: the service's HEIGHT_MARGIN_M"
)
HeightMargin = Annotated[float | None, Field(gt=0, le=24_000, description=HEIGHT_MARGIN_DOC)]


class SiteCreate(_In):
    name: str = Field(pattern=SITE_NAME_PATTERN)
    frame: FramePayload
    description: str = Field(default="", max_length=2000)
    local_origin: LocalOrigin | None = Field(default=None, description=LOCAL_ORIGIN_DEFAULT)
    height_margin_m: HeightMargin = None


class SitePatch(_In):
    """What a PATCH of a site may change: its local origin and its height margin (null: back
    to the default; a field left out stays as it is)."""

    local_origin: LocalOrigin | None = Field(default=None, description=LOCAL_ORIGIN_DEFAULT)
    height_margin_m: HeightMargin = None


class SitePublic(BaseModel):
    id: int
    name: str
    frame: FramePayload
    description: str
    local_origin: LocalOrigin
    local_origin_default: bool = Field(description="true while the site uses the default origin")
    height_margin_m: HeightMargin = None
    created_at: datetime
    survey_count: int
    latest_survey_id: int | None


class SurveyPublic(BaseModel):
    id: int
    site: str
    source: SurveySource
    taken_at: datetime
    created_at: datetime
    input_format: str
    valid_share: float = Field(description="share of cells with a known height")
    reprojected_from: str | None = None
    jobs: list[int] = Field(default_factory=list, description="revision jobs queued by this survey")


class DesignCreate(_In):
    name: str = Field(min_length=1, max_length=200)
    spec: dict[str, Any] = Field(
        description="the design document (schemas/design_spec.schema.json)"
    )


class DesignPatch(_In):
    state: DesignChoice | None = None
    name: str | None = Field(default=None, min_length=1, max_length=200)
    spec: dict[str, Any] | None = Field(
        default=None, description="a new spec: the next revision is computed with it (cause spec)"
    )
    overrides: dict[str, Any] | None = Field(
        default=None,
        max_length=200,
        description='changes to the spec by dotted path, e.g. {"crest.width_m": 0.8}',
    )
    confirm_locked_change: bool = Field(
        default=False,
        description="needed to change a locked part (or the line) once building has started",
    )


class SpecChange(BaseModel):
    path: str = Field(description="dotted spec path")
    before: Any = None
    after: Any = None


class SpecDiffPublic(BaseModel):
    design_id: int
    from_number: int
    to_number: int
    changes: list[SpecChange]


class DesignPublic(BaseModel):
    id: int
    site: str
    name: str
    spec: dict[str, Any]
    kind: str = Field(description="parametric or mesh plans, from the spec")
    swell_factor: float | None
    max_slope_deg: float | None
    locked_parts: list[str]
    free_parts: list[str] = Field(description="the free (balance) parameters")
    state: DesignState
    original_survey_id: int | None
    created_at: datetime
    latest_revision: int = Field(description="0 before the first revision")


ERROR_DOC = (
    "{what} [m] of {survey} against the desired map, along the desired surface's normal "
    "(paper Sect. 4), over the design's worked parts: swale and front face (for mesh plans "
    "every footprint cell); null when no such cell is known"
)
BY_PART_DOC = (
    "mean |error| [m] of {survey} along the desired surface's normal, per part of the "
    "design ('swale', 'front_face', 'crest', 'back_face') that has a known cell"
)


class _GivenOnly(BaseModel):
    """A stored JSON document, typed: it is sent back with the keys it was given (unknown keys
    of older or newer rows too), never with nulls for the fields it lacks. Reads like the dict
    it was (``doc["cut_m3"]``, ``doc.get("plans")``) for the Python callers of that time."""

    model_config = ConfigDict(extra="allow")

    @model_serializer(mode="wrap")
    def _given_keys(self, handler: Any):  # no return type: it would replace the JSON schema
        return {k: v for k, v in handler(self).items() if k in self.model_fields_set}

    def __getitem__(self, key: str) -> Any:
        if key not in self.model_fields_set:
            raise AbsentKeyError(key)
        return getattr(self, key)

    def get(self, key: str, default: Any = None) -> Any:
        return getattr(self, key) if key in self.model_fields_set else default


class PartVolumesPublic(_GivenOnly):
    cut_m3: float
    fill_m3: float


class PlanStatusPublic(_GivenOnly):
    name: str
    cells: int
    mean_abs_error_m: float | None
    complete: bool


class VolumesPublic(_GivenOnly):
    """The volumes of a design (design.result.Volumes.as_dict): fields it lacks were None."""

    cut_m3: float | None = Field(None, description="cut volume [m3] (null: unknown)")
    fill_m3: float | None = Field(None, description="fill volume [m3], swell included")
    net_m3: float | None = None
    swell_factor: float | None = None
    cut_so_far_m3: float | None = None
    fill_so_far_m3: float | None = None
    unplaced_m3: float | None = None
    imbalance_m3: float | None = None
    needed_m3: float | None = None
    available_m3: float | None = None
    free_parameter: str | None = None
    free_value: float | None = None
    balanced: bool | None = None
    message: str | None = None
    active_plan: int | None = None
    parts: dict[str, PartVolumesPublic] | None = Field(None, description="per part of the design")
    plans: list[PlanStatusPublic] | None = Field(None, description="the mesh plans, in order")
    checks: dict[str, Any] | None = Field(
        None, description="the checks headline as stored (the revision's checks field reads it)"
    )


class ErrorsByPartPublic(_GivenOnly):
    """Mean |error| [m] per part of the design; a part without a known cell is left out."""

    swale: float | None = None
    front_face: float | None = None
    crest: float | None = None
    back_face: float | None = None


class RevisionChecksPublic(BaseModel):
    """The headline of a revision's design checks (the whole report: .../revisions/{n}/checks).

    The checks follow the revision: ``pending`` until they are made (a ``checks`` event then
    announces them), ``done`` with the counts below, or ``failed`` with the reason in
    ``error`` (the revision stands)."""

    state: Literal["pending", "done", "failed"] = Field(
        "done", description="pending until the checks are made; failed: see error"
    )
    drains: bool | None = Field(
        None, description="the swale drains (null: the design has no swale)"
    )
    stops_draining: bool | None = Field(
        None,
        description="the swale drained in the revision before and does not in this one "
        "(null for revisions stored before the summary carried it)",
    )
    previous_drains: bool | None = Field(None, description="drains of the revision before")
    carries_design_storm: bool | None = Field(
        None, description="the swale carries the design storm's peak flow where it drains"
    )
    ponds: int | None = Field(None, description="ponds on the desired surface in the footprint")
    flat_stretches: int | None = Field(None, description="swale stretches below the minimum grade")
    flat_stations: int | None = None
    overflow_stations: int | None = Field(
        None, description="stations where the design storm overflows the swale"
    )
    faces_flagged: int | None = Field(
        None, description="faces whose factor of safety is below the warning or the refusal"
    )
    built_ponds: int | None = Field(None, description="ponds on the surveyed (built) surface")
    error: str | None = Field(None, description="why the checks could not be made")

    @model_validator(mode="before")
    @classmethod
    def _state_of_old_rows(cls, data: Any) -> Any:
        """A headline stored before it carried its state: made with its revision."""
        if isinstance(data, dict) and "state" not in data and data.get("error") is not None:
            return {**data, "state": "failed"}
        return data


class RevisionPublic(BaseModel):
    design_id: int
    number: int
    cause: RevisionCause
    survey_id: int | None
    created_at: datetime
    volumes: VolumesPublic = Field(
        description="cut_m3, fill_m3, net_m3, swell_factor, ... (design.result)"
    )
    free_parameter: str
    free_value: float
    balanced: bool
    imbalance_m3: float
    mean_error_m: float | None = Field(
        description=ERROR_DOC.format(what="mean |error|", survey="the causing survey")
    )
    mean_error_by_part_m: ErrorsByPartPublic = Field(
        default_factory=ErrorsByPartPublic,
        description=BY_PART_DOC.format(survey="the causing survey"),
    )
    p95_abs_error_m: float | None = Field(
        None,
        description=ERROR_DOC.format(
            what="95th percentile of |error|", survey="the causing survey"
        ),
    )
    moved_share: float | None = Field(description="share of the design's volume already moved")
    checks: RevisionChecksPublic | None = Field(
        None, description="the headline of the revision's design checks, when they were made"
    )
    etag: str


class DesignLinePublic(BaseModel):
    design_line_xy: list[list[float]] = Field(
        description="the revision's design line: [x, y] vertices in site coordinates [m]"
    )


class ProgressPublic(BaseModel):
    design_id: int
    revision: int
    survey_id: int
    moved_share: float = Field(
        description="volume moved toward the design / volume it needs, on its footprint, "
        "ignoring per-cell changes below 0.05 m (docs/service.md)"
    )
    mean_error_m: float | None = Field(
        description=ERROR_DOC.format(what="mean |error|", survey="the latest survey")
    )
    mean_error_by_part_m: ErrorsByPartPublic = Field(
        default_factory=ErrorsByPartPublic,
        description=BY_PART_DOC.format(survey="the latest survey"),
    )
    p95_abs_error_m: float | None = Field(
        None,
        description=ERROR_DOC.format(what="95th percentile of |error|", survey="the latest survey"),
    )
    error_cells: int = Field(
        description="cells of the worked parts (swale, front face) where both the survey and "
        "the desired map are known: the cells mean_error_m and p95_abs_error_m average over"
    )


class JobPublic(BaseModel):
    id: int
    design_id: int
    survey_id: int
    state: Literal["pending", "running", "done", "failed"]
    error: str | None
    cause: RevisionCause = "survey"
    attempts: int = Field(default=0, description="claims so far (a crash during one counts)")


class Health(BaseModel):
    status: str
    checks: dict[str, Any] = Field(default_factory=dict)


class PreviewCreate(_In):
    """Parameter overrides on the design's spec (dotted paths), or a whole spec instead."""

    overrides: dict[str, Any] = Field(
        default_factory=dict,
        description='dotted spec paths -> values, e.g. {"crest.width_m": 0.8}',
        max_length=200,
    )
    spec: dict[str, Any] | None = Field(
        default=None, description="a whole design spec instead of the design's own"
    )


class PreviewPublic(BaseModel):
    design_id: int
    survey_id: int = Field(description="the site's latest survey, the current state previewed")
    free_parameter: str
    free_value: float = Field(description="the balanced value of the free parameter")
    balanced: bool
    imbalance_m3: float
    message: str = ""
    volumes: VolumesPublic = Field(description="cut_m3, fill_m3, ... (design.result)")
    step: int = Field(
        default=1, description="the desired map sent holds every step-th cell (?step=)"
    )
    desired_frame: FramePayload | None = Field(
        default=None,
        description="the frame of the desired map sent: the site's at step 1, else step times "
        "its resolution, cell (i, j) = cell (o + i step, o + j step), o = (step - 1) // 2",
    )
    desired: MapPayload | None = Field(
        default=None, description="the desired map (map JSON) unless ?format=summary"
    )
    parts: MapPayload | None = Field(
        default=None,
        description="with ?format=json: the part layer on desired_frame (map JSON of the labels "
        "as float32, as GET .../revisions/{n}/parts?format=json), the outlines of the parts",
    )


class StateSurvey(BaseModel):
    """One survey that set cells of a site's fused state."""

    survey_id: int
    source: str
    taken_at: datetime
    cells: int = Field(description="cells of the state whose height this survey set")


class StateProvenancePublic(BaseModel):
    """Per cell of the site's fused state, the survey that set its height (0: never known)."""

    site: str
    latest_survey_id: int = Field(description="the state is the one after this survey")
    frame: FramePayload
    dtype: Literal["int32"] = "int32"
    byte_order: Literal["little"] = "little"
    survey_id_b64: str = Field(
        description="base64 of rows*cols little-endian int32 survey ids, row-major, row 0 = south"
    )
    surveys: list[StateSurvey]
