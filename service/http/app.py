"""The composition root: ``create_app(settings)`` picks the real adapters and wires the routes.

Errors become RFC 9457 problem+json here and nowhere else (``_install_problem_handlers``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
from collections.abc import AsyncIterator, Mapping
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from embank.schemas.maps import MAX_JSON_DEPTH
from embank.service.auth import TokenVerifier, has_admin_token
from embank.service.compute.processes import ProcessComputeEngine
from embank.service.errors import DatabaseUnavailable, ServiceError, StartupError
from embank.service.http.auth_first import TokenBeforeBodyMiddleware
from embank.service.http.context import Context
from embank.service.http.limits import BodySizeLimitMiddleware, problem_body
from embank.service.ingest.decodes import InProcessDecoder, ProcessDecoder, SurveyDecoder
from embank.service.logs import RequestContextMiddleware, configure_logging
from embank.service.metrics import Metrics
from embank.service.pipeline.engine import DesignEngine, load_engine
from embank.service.pipeline.revisions import RevisionPipeline
from embank.service.pipeline.workers import JobWorkers
from embank.service.ros.machine_input import MachineInputs
from embank.service.settings import Settings, compute_processes, job_threads
from embank.service.storage.blobs import BlobCorrupted
from embank.service.storage.db import Database
from embank.service.storage.outage import database_unavailable
from embank.service.watch.hub import EventHub
from embank.service.watch.latest_cache import LatestCache
from embank.service.watch.long_poll_path import LongPollPath

if TYPE_CHECKING:
    from embank.service.http.export_cache import ExportCache
    from embank.service.ros.links import RosLinks

log = logging.getLogger("embank.service")
PROBLEM_MEDIA = "application/problem+json"
DATABASE_RETRY_AFTER_S = 2  # whole seconds: a reconnect, or a lock's holder finishing
IDLE_LOOK_S = 5.0  # the longest an idle job worker waits before it looks for lapsed leases
# operationId of each route (a verb and its object), for generated clients; a route not
# listed keeps its function's name
OPERATION_IDS = {
    "healthz": "get_health",
    "readyz": "get_readiness",
    "metrics": "get_metrics",
    "post_token": "create_token",
    "post_site": "create_site",
    "post_survey": "upload_survey",
    "post_design": "create_design",
    "patch_design": "update_design",
    "latest_revision": "get_latest_revision",
    "get_desired": "get_desired_map",
    "get_line": "get_design_line",
}
HTTP_TITLES = {
    404: "Not found",
    405: "Method not allowed",
    406: "Not acceptable",
    415: "Unsupported media type",
}


def _engine(settings: Settings) -> DesignEngine:
    """The engine named by the settings; its computes in child processes when they say so
    (a compute holds the GIL: threads alone do not compute two revisions at once)."""
    processes = compute_processes(settings)
    if processes:
        return ProcessComputeEngine(settings.design_engine, processes=processes)
    return load_engine(settings.design_engine)


class ServiceApp(FastAPI):
    """The service's FastAPI app: its OpenAPI document is completed by _openapi."""

    def openapi(self) -> dict[str, Any]:
        return _openapi(self)


def create_app(settings: Settings | None = None, *, engine: DesignEngine | None = None) -> FastAPI:
    """The FastAPI app on settings' database; raises StartupError when it must not start."""
    settings = settings or Settings()
    configure_logging(settings.log_level)
    db = Database(settings.database_url)
    db.migrate()
    _check_startup(settings, db)
    hub = EventHub(db, poll_interval_s=settings.poll_interval_s)
    metrics = Metrics()
    design_engine = engine if engine is not None else _engine(settings)
    pipeline = RevisionPipeline(db, design_engine, hub, settings, metrics)
    ctx = Context(
        settings=settings,
        db=db,
        engine=design_engine,
        hub=hub,
        verifier=TokenVerifier(
            db, insecure_dev=settings.insecure_dev, cache_s=settings.token_cache_s
        ),
        metrics=metrics,
        pipeline=pipeline,
        latest=LatestCache(hub),
        latest_etag=LatestCache(hub),
        exports=_export_cache(settings),
        decoder=_decoder(settings),
        machine_input=MachineInputs(
            metrics.machine_input_refused, pose_hz=settings.machine_pose_hz
        ),
    )
    # the hub wakes the workers when a commit brings a pending job; between wakes they look
    # only for a lease that lapsed (its worker died), which takes a lease to happen
    worker = JobWorkers(pipeline, hub, idle_wait_s=min(settings.job_lease_s / 3, IDLE_LOOK_S))

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        import anyio.to_thread

        # Each thread reserves an 8 MB stack: bounded, so 50 stalled uploads cannot
        # exhaust a memory limit by making threads (RuntimeError: can't start new thread).
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.request_threads
        hub.start()
        ctx.decoder.start()
        worker.start(job_threads(settings))
        if settings.rosbridge_url:
            links = _start_ros_links(ctx)
            app.state.ctx = dataclasses.replace(ctx, ros_link=links)
        log.info("service started", extra={"path": settings.database_url.split("@")[-1]})
        try:
            yield
        finally:
            hub.close_streams()  # a server that does not call it earlier (service.http.serving)
            ctx.decoder.close()  # running decodes answer 503 now
            worker.ask_to_stop()
            if isinstance(design_engine, ProcessComputeEngine):
                design_engine.close()  # computes in its children end now, given back uncounted
            worker.stop()
            hub.stop()
            links = app.state.ctx.ros_link
            if links is not None:
                links.stop()
            ctx.machine_input.stop()  # no held pose is stored after the database closes
            db.dispose()

    app = ServiceApp(
        title="embank design service",
        version="1.0.0",
        description="Designs that re-balance cut and fill on every uploaded survey (docs/service.md).",
        lifespan=lifespan,
        generate_unique_id_function=lambda route: OPERATION_IDS.get(route.name, route.name),
    )
    app.state.ctx = ctx
    app.state.worker = worker
    _install_problem_handlers(app)
    _include_routes(app)
    app.add_middleware(LongPollPath)  # innermost: inside the request id, log and size limit
    app.add_middleware(TokenBeforeBodyMiddleware)  # a body is read only with a valid token
    app.add_middleware(UnexpectedErrorMiddleware)  # around the app and the short way, in the log
    app.add_middleware(BodySizeLimitMiddleware, settings=settings)  # its route's limit
    app.add_middleware(RequestContextMiddleware, metrics=metrics)
    return app


def _decoder(settings: Settings) -> SurveyDecoder:
    """Uploads decoded in worker processes that can be stopped, unless DECODE_PROCESSES=0."""
    if settings.decode_processes == 0:
        return InProcessDecoder()
    return ProcessDecoder(
        processes=settings.decode_processes,
        memory_bytes=settings.decode_memory_bytes,
        in_process_bytes=settings.decode_in_process_bytes,
    )


def _export_cache(settings: Settings) -> ExportCache:
    """The export cache folder, swept of the partial files a killed process left."""
    import tempfile
    from pathlib import Path

    from embank.service.http.export_cache import ExportCache

    folder = settings.export_cache_dir or str(Path(tempfile.gettempdir()) / "embank-exports")
    cache = ExportCache(folder, max_bytes=settings.export_cache_bytes)
    removed = cache.sweep()
    if removed:
        log.info("removed %d partial export files", removed)
    return cache


def _check_startup(settings: Settings, db: Database) -> None:
    """Raise StartupError (after closing the database) for a configuration that must not run."""
    problem = None
    if not settings.insecure_dev and not has_admin_token(db):
        problem = (
            "the database holds no admin token: create one with `embank token create --role admin "
            "--site '*'` or start with --insecure-dev for a demo"
        )
    elif settings.rosbridge_url:
        from embank.service.ros.links import check_ros_settings

        problem = check_ros_settings(settings)
    if problem is not None:
        db.dispose()
        raise StartupError(problem)


def _openapi(app: FastAPI) -> dict[str, Any]:
    """FastAPI's document plus the map JSON schema and problem+json error responses."""
    if app.openapi_schema:
        return app.openapi_schema
    from fastapi.openapi.utils import get_openapi

    from embank.schemas.maps import MapPayload
    from embank.schemas.service import DesignCreate, Problem
    from embank.schemas.spec_components import design_spec_components

    doc = get_openapi(
        title=app.title, version=app.version, description=app.description, routes=app.routes
    )
    components = doc.setdefault("components", {}).setdefault("schemas", {})
    for model in (MapPayload, Problem, DesignCreate):
        schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
        components.update(schema.pop("$defs", {}))
        components[model.__name__] = schema
    components.update(design_spec_components())
    for name in ("DesignCreate", "DesignPublic"):
        components[name]["properties"]["spec"] = {"$ref": "#/components/schemas/DesignSpec"}
    components.pop("HTTPValidationError", None)
    components.pop("ValidationError", None)
    problem_ref = {"content": {PROBLEM_MEDIA: {"schema": {"$ref": "#/components/schemas/Problem"}}}}
    for path_item in doc.get("paths", {}).values():
        for operation in path_item.values():
            responses = operation.setdefault("responses", {})
            responses.pop("422", None)
            responses["4XX"] = {"description": "RFC 9457 problem details", **problem_ref}
    app.openapi_schema = doc
    return doc


def _include_routes(app: FastAPI) -> None:
    from embank.service.http.file_twins import add_file_twins
    from embank.service.http.routes import (
        compare,
        designs,
        driving,
        events,
        hops,
        machines,
        ops,
        preview,
        report,
        revisions,
        sites,
        spec_history,
        state,
        surveys,
        timeline,
    )
    from embank.service.http.web import router as web_router

    for module in (
        ops,
        sites,
        compare,
        surveys,
        state,
        designs,
        preview,
        spec_history,
        revisions,
        events,
        hops,
        machines,
        driving,
        timeline,
        report,
    ):  # fmt: skip  (compare before surveys: /surveys/compare is no survey id)
        add_file_twins(module.router)  # <download>/file: the same reply declared as bytes
        app.include_router(module.router)
    app.include_router(spec_history.bounds_router)
    app.include_router(web_router)


def _start_ros_links(ctx: Context) -> RosLinks:
    """The ROS links of the settings (the site's, one per machine), started; each committed
    revision goes out on them, their maps come in as surveys through the pipeline."""
    from embank.service.ros.links import start_link

    links = start_link(ctx)
    ctx.pipeline.subscribe(links.on_revision)
    return links


def problem(
    status: int,
    slug: str,
    title: str,
    detail: str,
    *,
    headers: Mapping[str, str] | None = None,
    **extra: object,
) -> JSONResponse:
    body = problem_body(status, slug, title, detail, **extra)
    return JSONResponse(body, status_code=status, media_type=PROBLEM_MEDIA, headers=headers)


class UnexpectedErrorMiddleware:
    """Pure ASGI: an exception no handler took (a bug) becomes the 500 problem here and the
    keep-alive connection stays open; Starlette's ServerErrorMiddleware, where the
    ``Exception`` handler below sits, sends it and re-raises, and uvicorn then closes the
    connection, so the client's next request on it failed too."""

    def __init__(self, app: ASGIApp):
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracked(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, tracked)
        except Exception as exc:
            if started:  # part of a response went out: only closing the connection is left
                raise
            if not database_unavailable(exc):
                log.exception("unhandled error on %s %s", scope.get("method"), scope.get("path"))
            await _internal_error(exc, scope.get("path", ""))(scope, receive, send)


def _internal_error(exc: Exception, path: str) -> JSONResponse:
    """The 500 problem of a bug on path; a 503 with Retry-After when the database is out of
    reach."""
    if database_unavailable(exc):
        log.warning("database unavailable: %s", str(exc).splitlines()[0])
        return problem(
            DatabaseUnavailable.status,
            DatabaseUnavailable.slug,
            DatabaseUnavailable.title,
            f"the database did not answer ({type(exc).__name__}); retry in "
            f"{DATABASE_RETRY_AFTER_S} s",
            headers={"Retry-After": str(DATABASE_RETRY_AFTER_S)},
            instance=path,
        )
    return problem(
        500,
        "internal",
        "Internal error",
        f"{type(exc).__name__}: the server failed on this request",
        instance=path,
    )


def _install_problem_handlers(app: FastAPI) -> None:
    @app.exception_handler(ServiceError)
    async def _service_error(request: Request, exc: ServiceError) -> JSONResponse:
        return problem(
            exc.status,
            exc.slug,
            exc.title,
            exc.detail,
            headers=exc.headers,
            instance=request.url.path,
        )

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {
                "loc": [str(p) for p in e.get("loc", ())],
                "msg": str(e.get("msg", "")),
                "type": str(e.get("type", "")),
            }
            for e in exc.errors()
        ]
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        where = ".".join(first["loc"]) or "request"
        return problem(
            422,
            "validation",
            "Request validation failed",
            f"{where}: {first['msg']}",
            errors=errors,
            instance=request.url.path,
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        cause = exc.__cause__
        if isinstance(cause, ServiceError):  # raised while FastAPI read the body (408)
            return await _service_error(request, cause)
        if isinstance(cause, RecursionError):
            return problem(
                422,
                "validation",
                "Request validation failed",
                "body: the JSON nests too deeply for the parser (documents may nest at most "
                f"{MAX_JSON_DEPTH} levels)",
                instance=request.url.path,
            )
        title = HTTP_TITLES.get(exc.status_code, "HTTP error")
        detail = exc.detail if isinstance(exc.detail, str) else title
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"no route {request.url.path!r}"
        elif exc.status_code == 405:
            detail = f"method {request.method} is not allowed on {request.url.path!r}"
        slug = title.lower().replace(" ", "-")
        return problem(
            exc.status_code,
            slug,
            title,
            detail,
            headers=getattr(exc, "headers", None),
            instance=request.url.path,
        )

    @app.exception_handler(BlobCorrupted)
    async def _corrupted(request: Request, exc: BlobCorrupted) -> JSONResponse:
        log.error("stored data corrupted on %s: %s", request.url.path, exc)
        return problem(
            500,
            "stored-data-corrupted",
            "Stored data corrupted",
            str(exc),
            instance=request.url.path,
        )

    @app.exception_handler(Exception)
    async def _unexpected(
        request: Request, exc: Exception
    ) -> JSONResponse:  # a middleware's own bug
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return _internal_error(exc, request.url.path)
