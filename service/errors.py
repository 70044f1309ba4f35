"""The service's error tree; ``app.py`` maps it to RFC 9457 problem+json in one handler.

::

    ServiceError (500)
    +-- BadRequest (400)
    +-- Unauthorized (401)
    +-- Forbidden (403)
    +-- NotFound (404)
    +-- NotAcceptable (406)
    +-- RequestTimeout (408)  the body did not arrive within body_read_timeout_s
    +-- Conflict (409)
    +-- PayloadTooLarge (413)
    |   +-- ExportTooLarge    a preview or export over its role's limits (export_budget)
    +-- UnsupportedMediaType (415)
    +-- Unprocessable (422)
    |   +-- MapRejected       a survey map that cannot be used (limits, NaN, frame, CRS)
    |   |   +-- SurveyImplausible  implausible heights (terrain.plausibility), a datum-like
    |   |                          offset from the site's state, or too little overlap
    |   +-- DesignRejected    a design spec that does not parse or cannot balance
    +-- TooManyRequests (429)  a token's previews and exports at once (export_per_token)
    +-- NotReady (503)
    |   +-- ExportBusy        previews and exports at once, their memory, their deadline
    |   +-- DatabaseUnavailable  the database is out of reach (connection lost, locked): Retry-After
    |   +-- SiteBacklogged       a site with site_max_pending_jobs jobs waiting: Retry-After
    StartupError              the service refuses to start (not an HTTP error)

DOMAIN_ERRORS: the roots of the error trees of the packages below the service; the service
catches these (never a bare ValueError) where a domain call may refuse its input.
"""

from __future__ import annotations

from embank.design.errors import DesignError
from embank.schemas.errors import SchemaError
from embank.terrain.errors import TerrainError

DOMAIN_ERRORS: tuple[type[Exception], ...] = (DesignError, TerrainError, SchemaError)

PROBLEM_BASE = "https://embank.dev/problems/"


class ServiceError(Exception):
    status = 500
    slug = "internal"
    title = "Internal error"

    def __init__(self, detail: str, *, headers: dict[str, str] | None = None):
        super().__init__(detail)
        self.detail = detail
        self.headers = headers or {}

    @property
    def type_uri(self) -> str:
        return PROBLEM_BASE + self.slug


class BadRequest(ServiceError):
    status, slug, title = 400, "bad-request", "Bad request"


class Unauthorized(ServiceError):
    status, slug, title = 401, "unauthorized", "Missing or unknown token"

    def __init__(self, detail: str):
        super().__init__(detail, headers={"WWW-Authenticate": 'Bearer realm="embank"'})


class Forbidden(ServiceError):
    status, slug, title = 403, "forbidden", "Outside the token's role or sites"


class NotFound(ServiceError):
    status, slug, title = 404, "not-found", "Not found"


class NotAcceptable(ServiceError):
    status, slug, title = 406, "not-acceptable", "No acceptable representation"


class Conflict(ServiceError):
    status, slug, title = 409, "conflict", "Conflict"


class PayloadTooLarge(ServiceError):
    status, slug, title = 413, "payload-too-large", "Upload over the size limit"


class ExportTooLarge(PayloadTooLarge):
    """A preview or export over its role's limits, counted before it starts."""


class UnsupportedMediaType(ServiceError):
    status, slug, title = 415, "unsupported-media-type", "Unsupported upload format"


class Unprocessable(ServiceError):
    status, slug, title = 422, "unprocessable", "Unprocessable input"


class MapRejected(Unprocessable):
    slug, title = "map-rejected", "Survey map rejected"


class SurveyImplausible(MapRejected):
    slug, title = "survey-implausible", "Survey implausible"


class DesignRejected(Unprocessable):
    slug, title = "design-rejected", "Design rejected"


class TooManyRequests(ServiceError):
    status, slug, title = 429, "too-many-requests", "Too many requests at once"


class NotReady(ServiceError):
    status, slug, title = 503, "not-ready", "Service not ready"


class ExportBusy(NotReady):
    """A preview or export refused for what runs at once, or stopped (memory, deadline)."""


class DatabaseUnavailable(NotReady):
    slug, title = "database-unavailable", "Database unavailable"


class SiteBacklogged(NotReady):
    slug, title = "site-backlogged", "Too many jobs pending on the site"


class StartupError(RuntimeError):
    """The service cannot start with this configuration (e.g. no admin token)."""


class RequestTimeout(ServiceError):
    """The client sent the body too slowly (body_read_timeout_s); the connection is closed."""

    status, slug, title = 408, "request-timeout", "Request body too slow"

    def __init__(self, detail: str):
        super().__init__(detail, headers={"Connection": "close"})
