"""What the routes share, built once by ``create_app``: settings, database, engine, auth, events."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.auth import Principal, TokenVerifier
from service.events import EventHub
from service.metrics import Metrics
from service.settings import Settings
from service.storage.db import Database


@dataclass
class Context:
    settings: Settings
    db: Database
    engine: Any
    hub: EventHub
    verifier: TokenVerifier
    metrics: Metrics
    ros_link: Any = None


def get_context(request: Request) -> Context:
    return request.app.state.ctx


bearer = HTTPBearer(
    auto_error=False, description="an embank API token: Authorization: Bearer emb_..."
)


def get_principal(
    request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(bearer)
) -> Principal:
    ctx: Context = request.app.state.ctx
    return ctx.verifier.principal(request.headers.get("authorization"))
