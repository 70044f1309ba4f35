"""The one place the service reads its environment (``EMBANK_*`` variables)."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///embank.db"
# A mesh export's memory and time grow with its cells (docs/service.md, Limits).
DEFAULT_EXPORT_MAX_CELLS = {
    "viewer": 250_000,
    "excavator": 1_000_000,
    "designer": 1_000_000,
    "admin": 1_000_000,
}
DEFAULT_EXPORT_MAX_BYTES = {"viewer": 64 * 1024**2, "excavator": 1024**3, "designer": 1024**3}
DEFAULT_EXPORT_MEMORY_BYTES = {
    "viewer": 128 * 1024**2,
    "excavator": 2 * 1024**3,
    "designer": 2 * 1024**3,
}


class Settings(BaseSettings):
    """Service configuration; pass one instance to ``create_app``."""

    model_config = SettingsConfigDict(env_prefix="EMBANK_", extra="ignore")

    database_url: str = DEFAULT_DATABASE_URL
    rosbridge_url: str | None = None
    rosbridge_site: str | None = Field(default=None, description="site whose revisions go to ROS")
    ros_version: int = Field(default=1, ge=1, le=2, description="ROS message layout: 1 or 2")
    ros_max_message_bytes: int = Field(
        default=8_000_000,
        ge=10_000,
        le=10 * 1024 * 1024,
        description="largest publish frame sent to rosbridge; bigger maps go as tiles",
    )
    ros_layers: str = Field(
        default="desired_elevation,part,elevation,error",
        description="comma-separated GridMap layers of the desired map",
    )
    ros_decimals: int | None = Field(
        default=None, ge=0, le=9, description="round heights to this many decimals (None: exact)"
    )
    machine_pose_hz: float = Field(
        default=10.0,
        gt=0,
        le=1000,
        description="poses stored per machine a second (over ROS or HTTP); more are coalesced, "
        "the newest kept",
    )
    insecure_dev: bool = False
    max_upload_bytes: int = Field(default=128 * 1024 * 1024, ge=1)
    max_json_bytes: int = Field(
        default=4 * 1024 * 1024, ge=1024, description="a JSON document other than a survey"
    )
    hops_max_bytes: int = Field(
        default=4 * 1024 * 1024,
        ge=1024,
        description="the body of a Hops solve (413 above); its parse holds the GIL throughout",
    )
    hops_survey_max_bytes: int = Field(
        default=128 * 1024 * 1024,
        ge=1024,
        description="the body of a Hops survey solve (/hops/survey, or /solve with its pointer "
        "in the first hops_token_window_bytes): meshes and point clouds, decoded in the decode "
        "workers (413 above; max_upload_bytes caps it)",
    )
    hops_token_window_bytes: int = Field(
        default=64 * 1024,
        ge=1024,
        description="a Hops solve without an Authorization header: the leading bytes of its "
        "body searched for the token input before the rest is read (401 without one)",
    )
    max_multipart_parts: int = Field(
        default=16, ge=1, description="parts of a multipart/form-data upload (413 above)"
    )
    parse_threads: int = Field(
        default=1,
        ge=1,
        description="threads parsing and validating JSON and multipart bodies at once (the "
        "work holds the GIL: more threads add no throughput, only event-loop latency)",
    )
    max_cells: int = Field(default=16_000_000, ge=1)
    max_points: int = Field(default=30_000_000, ge=1, description="points of a cloud upload")
    max_header_bytes: int = Field(
        default=1 << 20, ge=1024, description="LAS header + VLRs, PLY header of an upload"
    )
    role_max_cells: dict[str, int] = Field(
        default_factory=dict, description='per-role upload cell limit, e.g. {"excavator": 4000000}'
    )
    role_max_points: dict[str, int] = Field(
        default_factory=dict, description="per-role upload point limit (else max_points)"
    )
    decode_timeout_s: float = Field(
        default=60.0, gt=0, description="decoding and gridding of one upload (422 above)"
    )
    decode_processes: int = Field(
        default=2,
        ge=0,
        description="worker processes decoding uploads, each stoppable (service.ingest.decodes); "
        "0: in the request thread",
    )
    decode_memory_bytes: int = Field(
        default=2 * 1024**3, ge=0, description="address space of one decode worker (0: no limit)"
    )
    decode_in_process_bytes: int = Field(
        default=8 << 20,
        ge=0,
        description="NPY and map-JSON uploads this small (their bytes, and 8 bytes a site "
        "cell) decode in the request thread",
    )
    export_max_cells: dict[str, int] = Field(
        default_factory=lambda: dict(DEFAULT_EXPORT_MAX_CELLS),
        description='cells of a mesh/LandXML export per role, or per "role:format" (413 above)',
    )
    export_cache_dir: str | None = Field(
        default=None, description="folder of cached exports (default: <temp>/embank-exports)"
    )
    export_cache_bytes: int = Field(default=2 * 1024**3, ge=0)
    export_max_bytes: dict[str, int] = Field(
        default_factory=lambda: dict(DEFAULT_EXPORT_MAX_BYTES),
        description='output bytes of a preview or export per role, or per "role:format" (413)',
    )
    export_memory_bytes: dict[str, int] = Field(
        default_factory=lambda: dict(DEFAULT_EXPORT_MEMORY_BYTES),
        description="estimated memory of one preview or export per role (413 above)",
    )
    export_memory_total_bytes: int = Field(
        default=2 * 1024**3,
        ge=1,
        description="estimated memory of the previews and exports running at once (503 with "
        "Retry-After above)",
    )
    export_per_token: int = Field(
        default=2, ge=1, description="previews and exports of one token at once (429 above)"
    )
    export_at_once: int = Field(
        default=4, ge=1, description="previews and exports at once in all (503 above)"
    )
    export_timeout_s: float = Field(
        default=30.0, gt=0, description="deadline of one preview or export (503 past it)"
    )
    preview_max_plan_pairs: int = Field(
        default=10_000_000,
        ge=1,
        description="cell-triangle pairs a mesh-plan preview rasterizes (413 above)",
    )
    body_read_timeout_s: float = Field(
        default=20.0, gt=0, description="longest wait for the next bytes of a request body (408)"
    )
    header_timeout_s: float = Field(
        default=10.0, gt=0, description="a request's head must arrive within this (408, closed)"
    )
    max_request_head_bytes: int = Field(
        default=64 * 1024, ge=1024, description="request line and headers of a request (431)"
    )
    max_connections: int = Field(
        default=1000,
        ge=1,
        description="open connections (SSE streams and long-polls count); past it 503 "
        "(embank serve lowers it to what RLIMIT_NOFILE leaves room for)",
    )
    keep_alive_timeout_s: float = Field(
        default=5.0, gt=0, description="an idle kept-alive connection is closed after this"
    )
    keep_alive_max_requests: int = Field(
        default=1000, ge=1, description="requests on one connection; its last response closes it"
    )
    workers: int = Field(
        default=1,
        ge=0,
        description="revisions this process computes at once (service.pipeline.workers: its job "
        "threads, and one more when the computes run in child processes)",
    )
    compute_processes: int | None = Field(
        default=None,
        ge=0,
        description="child processes computing revisions (service.compute.processes); "
        "None: as many as workers when workers > 1, else 0 (computes in the worker thread)",
    )
    request_threads: int = Field(
        default=16,
        ge=2,
        description="threads for blocking request work (anyio's 40 reserve 320 MB of stacks)",
    )
    design_engine: str = Field(
        default="embank.service.pipeline.engine:DesignPackageEngine",
        description="import path module:attr of the design engine (a class or factory)",
    )
    job_lease_s: float = Field(
        default=30.0, gt=0, description="a claimed job's lease, renewed every third of it"
    )
    site_max_pending_jobs: int = Field(
        default=100,
        ge=1,
        description="unfinished jobs of one site past which its uploads get 503 with "
        "Retry-After (before /readyz's limit of 1000 for all sites)",
    )
    max_job_attempts: int = Field(
        default=3, ge=1, description="claims of a job that never finished before it fails"
    )
    max_datum_offset_m: float = Field(
        default=1.0, gt=0, description="refuse surveys whose median |dz| to the state exceeds it"
    )
    min_overlap_share: float = Field(
        default=0.5,
        ge=0,
        le=1,
        description="refuse surveys overlapping the state by less, and references knowing "
        "less of the site",
    )
    height_margin_m: float = Field(
        default=100.0,
        gt=0,
        le=24_000,
        description="refuse surveys with a height beyond the site's known heights +/- this "
        "(a site's own height_margin_m wins; never beyond +/-12,000 m)",
    )
    spike_limit_m: float = Field(
        default=10.0,
        gt=0,
        description="refuse surveys with a cell standing more than this (or 20 median steps, "
        "if more) beyond all of its neighbours",
    )
    poll_interval_s: float = Field(default=0.1, gt=0, description="event poll period on SQLite")
    token_cache_s: float = Field(default=2.0, ge=0)
    log_level: str = "INFO"


def compute_processes(settings: Settings) -> int:
    """The child processes computing revisions (0: in the calling thread)."""
    if settings.compute_processes is not None:
        return settings.compute_processes
    return settings.workers if settings.workers > 1 else 0


def job_threads(settings: Settings) -> int:
    """The job worker threads: WORKERS, and one more when the computes run in child processes.

    The extra thread reads the next job's maps and stores the last job's revision while the
    children compute, so a child does not wait for them: without it each of two children
    idled about a tenth of the time between its computes (py-spy, bench/service.py
    --sections parallel). The children bound the computes at once to WORKERS still.
    """
    if settings.workers == 0:
        return 0
    return settings.workers + (1 if compute_processes(settings) > 0 else 0)
