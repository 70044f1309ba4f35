"""What the routes share, built once by ``create_app``: settings, database, engine, auth, events."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from embank.service.auth import Principal, TokenVerifier
from embank.service.http.export_budget import ExportBudget
from embank.service.http.export_cache import ExportCache
from embank.service.ingest.decodes import InProcessDecoder, SurveyDecoder
from embank.service.ingest.upload import Uploads
from embank.service.metrics import Metrics
from embank.service.pipeline.engine import DesignEngine
from embank.service.pipeline.revisions import RevisionPipeline, RevisionSubscriber
from embank.service.ros.machine_input import MachineInputs
from embank.service.settings import Settings
from embank.service.storage.db import Database
from embank.service.watch.hub import EventHub
from embank.service.watch.latest_cache import LatestCache
from embank.service.watch.single_flight import SingleFlight

if TYPE_CHECKING:
    from embank.service.ros.links import RosLinks


@dataclass(frozen=True)
class Context:
    settings: Settings
    db: Database
    engine: DesignEngine
    hub: EventHub
    verifier: TokenVerifier
    metrics: Metrics
    pipeline: RevisionPipeline
    latest: LatestCache[int]  # each design's last revision number
    latest_etag: LatestCache[tuple[int, str]]  # its number and ETag (revisions/latest)
    exports: ExportCache
    decoder: SurveyDecoder = field(default_factory=InProcessDecoder)  # survey uploads
    ros_link: RosLinks | None = None  # set when the app starts with a rosbridge URL
    reads: SingleFlight = field(default_factory=SingleFlight)  # shared long-poll reads
    # each machine's refused messages and pose rate (service.ros.machine_input)
    machine_input: MachineInputs = field(default_factory=MachineInputs)
    # the previews and exports running now (service.http.export_budget)
    budget: ExportBudget = field(default_factory=ExportBudget)

    @property
    def uploads(self) -> Uploads:
        """What survey uploads are handled with (service.ingest.upload.handle_upload)."""
        return Uploads(self.db, self.decoder, self.pipeline, self.settings, self._closing)

    def _closing(self) -> bool:
        return self.hub.closing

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
    """The caller (service.http.context.principal_of)."""
    return await principal_of(request.app.state.ctx, request.headers.get("authorization"))


async def principal_of(
    ctx: Context, authorization: str | None, *, max_age_s: float | None = None
) -> Principal:
    """The caller of a request with this Authorization header; Unauthorized when it names none.

    A cache hit answers on the event loop. A miss reads the database in a thread, once for
    every request of the same header meanwhile: each time a token's cache entry expires
    (token_cache_s), the hundred long-polls that a revision has just answered ask again at
    once, and each read the token's row before. max_age_s: a cached lookup older than this
    is read again (an open stream's re-check, service.watch.access)."""
    cached = ctx.verifier.cached(authorization, max_age_s=max_age_s)
    if cached is not None:
        return cached
    verify = functools.partial(ctx.verifier.principal, max_age_s=max_age_s)
    return await ctx.reads.run(("principal", authorization, max_age_s), verify, authorization)
