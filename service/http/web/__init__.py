"""The site page for designers and site managers, served at ``/``: plain HTML, JS and CSS.

The page (``static/``: maps.js draws the maps on canvas, charts.js the section and timeline
in SVG, app.js talks to the API) uses only the public REST API and the SSE stream of
docs/service.md. A token is taken from ``?token=`` or the page's token field and sent as a
Bearer header; ``GET /v1/tokens/me`` gives its role, and the page shows only the actions the
role may take. Maps come as map JSON; downloads are fetched with the token and saved from
blob URLs. The event stream is read with ``EventSource`` when no token is needed
(--insecure-dev) or with a streamed ``fetch`` otherwise (EventSource cannot send headers).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

from embank.service.errors import NotFound

# package data, read through importlib.resources (an installed wheel is a real folder)
STATIC_DIR = Path(str(resources.files("embank.service.http.web.static")))
# a fixed list: no path from the request ever reaches the file system
STATIC_FILES = {
    "app.js": "text/javascript; charset=utf-8",
    "charts.js": "text/javascript; charset=utf-8",
    "maps.js": "text/javascript; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
}
NO_CACHE = {"Cache-Control": "no-cache"}

router = APIRouter(include_in_schema=False)


@router.get("/")
def index() -> FileResponse:
    """The page itself."""
    return FileResponse(
        STATIC_DIR / "index.html", media_type="text/html; charset=utf-8", headers=NO_CACHE
    )


@router.get("/web/{name}")
def static_file(name: str) -> FileResponse:
    """One of the page's scripts or its style sheet."""
    media = STATIC_FILES.get(name)
    if media is None:
        raise NotFound(f"no web file {name!r}")
    return FileResponse(STATIC_DIR / name, media_type=media, headers=NO_CACHE)
