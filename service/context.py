"""What the routes share, built once by ``create_app``: settings, database, engine, auth, events."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from fastapi import Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from embank.service.auth import Principal, TokenVerifier
from embank.service.decodes import InProcessDecoder, SurveyDecoder
from embank.service.engine import DesignEngine
from embank.service.events import EventHub
from embank.service.export_cache import ExportCache
from embank.service.latest_cache import LatestCache
from embank.service.metrics import Metrics
from embank.service.pipeline import RevisionPipeline, RevisionSubscriber
from embank.service.settings import Settings
from embank.service.single_flight import SingleFlight
from embank.service.storage.db import Database

if TYPE_CHECKING:
    from embank.service.ros import RosLinks


@dataclass(frozen=True)
class Context:
    settings: Settings
    db: Database
    engine: DesignEngine
    hub: EventHub
    verifier: TokenVerifier
    metrics: Metrics
    pipeline: RevisionPipeline
    latest: LatestCache
    exports: ExportCache
    decoder: SurveyDecoder = field(default_factory=InProcessDecoder)  # survey uploads
    ros_link: RosLinks | None = None  # set when the app starts with a rosbridge URL
    reads: SingleFlight = field(default_factory=SingleFlight)  # shared long-poll reads

    @property
    def on_revision(self) -> RevisionSubscriber | None:
        """The hand-off of committed revisions to the ROS links, when there are some."""
        return None if self.ros_link is None else self.ros_link.on_revision


async def get_context(request: Request) -> Context:
    return request.app.state.ctx


bearer = HTTPBearer(
    auto_error=False, description="an embank API token: Authorization: Bearer emb_..."
)


async def get_principal(
    request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(bearer)
) -> Principal:
    """The caller; a cache hit answers on the event loop, a miss reads the database in a thread."""
    ctx: Context = request.app.state.ctx
    authorization = request.headers.get("authorization")
    cached = ctx.verifier.cached(authorization)
    if cached is not None:
        return cached
    return await run_in_threadpool(ctx.verifier.principal, authorization)
