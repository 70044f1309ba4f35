"""The ``.../file`` twins of the downloads that answer map JSON or a file, for generated
clients (service.http.openapi exports the document they appear in)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from embank.service.http.maps_out import DESIRED_FORMATS, MAP_FORMATS, MEDIA

if TYPE_CHECKING:
    from fastapi import APIRouter

# A generated client (openapi-python-client) reads each reply by the first media type it
# knows, application/json before the others, so one operation answering map JSON or a file
# returns a MapPayload even for a TIFF. Each such download has a twin at <its path>/file:
# the same handler and query, declared as bytes (application/octet-stream, then each
# format's media type). handler name -> (the twin's operation id, the formats it sends).
FILE_TWINS: dict[str, tuple[str, tuple[str, ...]]] = {
    "get_desired": ("get_desired_file", DESIRED_FORMATS[1:]),
    "preview_design": ("preview_design_file", DESIRED_FORMATS[1:]),
    "get_survey_map": ("get_survey_map_file", ("tif", "npy")),
    "get_state": ("get_state_file", ("tif", "npy")),
    "get_provenance": ("get_provenance_file", ("npy",)),
    "get_parts": ("get_parts_file", ("npy",)),
    "get_error_map": ("get_error_map_file", MAP_FORMATS[1:]),
    "get_checks": ("get_checks_file", ("png",)),
}


def file_content(formats: tuple[str, ...]) -> dict:
    """The OpenAPI ``content`` of a download sent as bytes in any of formats."""
    binary = {"schema": {"type": "string", "format": "binary"}}
    return {"application/octet-stream": binary} | {MEDIA[f]: binary for f in formats}


def add_file_twins(router: APIRouter) -> None:
    """Route <path>/file to each handler of FILE_TWINS in router, declared as bytes (once:
    the routers are module-wide, and every create_app includes them)."""
    from fastapi import Response
    from fastapi.routing import APIRoute

    names = {getattr(route, "name", None) for route in router.routes}
    for route in list(router.routes):
        if not isinstance(route, APIRoute) or route.name not in FILE_TWINS:
            continue
        operation_id, formats = FILE_TWINS[route.name]
        if f"{route.name}_file" in names:
            continue
        router.add_api_route(
            route.path.removeprefix(router.prefix) + "/file",
            route.endpoint,
            methods=sorted(route.methods or ()),
            response_model=None,
            response_class=Response,
            responses={200: {"description": "the file", "content": file_content(formats)}},
            tags=list(route.tags),
            dependencies=route.dependencies,
            summary=f"{route.summary or route.name.replace('_', ' ').capitalize()} (file)",
            description=f"As {route.path}, the reply as bytes: ?format= names the file "
            f"({', '.join(formats)}; json without it).\n\n{route.description}",
            operation_id=operation_id,
            name=f"{route.name}_file",
            route_class_override=type(route),
        )
