"""Operations: /healthz, /readyz, /metrics."""

from __future__ import annotations

import logging

from fastapi import APIRouter, Depends
from fastapi.responses import JSONResponse, Response

from embank.schemas.service import Health
from embank.service.http.context import Context, get_context
from embank.service.pipeline.jobs import pending_backlog

log = logging.getLogger("embank.service.http.routes.ops")
router = APIRouter(tags=["operations"])
BACKLOG_LIMIT = 1000
DATABASE_DOWN = "the database did not answer (its error is in the service log)"


@router.get("/healthz", response_model=Health)
async def healthz() -> Health:
    """The process is alive."""
    return Health(status="ok")


@router.get("/readyz", response_model=Health, responses={503: {"model": Health}})
def readyz(ctx: Context = Depends(get_context)):
    """Database reachable, job backlog below its limit, ROS link up when configured."""
    checks: dict = {}
    ready = True
    try:
        with ctx.db.read() as session:
            pending, oldest_s = pending_backlog(session)
        checks["database"] = {
            "ok": True,
            "dialect": "postgresql" if ctx.db.is_postgres else "sqlite",
        }
        checks["jobs"] = {
            "ok": pending < BACKLOG_LIMIT,
            "pending": pending,
            "oldest_pending_s": round(oldest_s, 3),
        }
        ready = pending < BACKLOG_LIMIT
    except Exception as exc:  # readiness reports the failure instead of raising it
        # anyone may ask: the reason is generic, the database's own words go to the log
        log.warning("readiness: the database failed: %s", str(exc).splitlines()[0])
        checks["database"] = {"ok": False, "error": DATABASE_DOWN}
        ready = False
    checks["events"] = {"ok": ctx.hub.listening}
    if ctx.ros_link is not None:
        ros = ctx.ros_link.status()
        checks["ros"] = ros.as_dict()
        ready = ready and ros.ok
    body = Health(status="ready" if ready else "not ready", checks=checks)
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503)


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}}})
def metrics(ctx: Context = Depends(get_context)) -> Response:
    """Prometheus text format."""
    try:
        with ctx.db.read() as session:
            pending, oldest_s = pending_backlog(session)
        ctx.metrics.jobs_pending.set(pending)
        ctx.metrics.oldest_pending.set(oldest_s)
    except Exception:  # metrics stay available when the database is not
        pass
    return Response(ctx.metrics.render(), media_type="text/plain; version=0.0.4; charset=utf-8")
