"""The exported API documents: schemas/openapi.json and schemas/map.schema.json.

Regenerate with ``embank openapi`` (a test fails when the committed files are stale).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

# package data, read through importlib.resources (an installed wheel is a real folder)
SCHEMAS_DIR = Path(str(resources.files("embank.schemas")))
OPENAPI_PATH = SCHEMAS_DIR / "openapi.json"
MAP_SCHEMA_PATH = SCHEMAS_DIR / "map.schema.json"


def openapi_document() -> dict:
    """The OpenAPI document of create_app (built on a throw-away in-memory database)."""
    from embank.service.http.app import create_app
    from embank.service.settings import Settings

    app = create_app(Settings(database_url="sqlite://", insecure_dev=True, workers=0))
    app.state.ctx.db.dispose()
    return app.openapi()


def map_schema() -> dict:
    from embank.schemas.maps import MapPayload

    schema = MapPayload.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = "https://embank.dev/schemas/map.schema.json"
    return schema


def render(document: dict) -> str:
    return json.dumps(document, indent=2, sort_keys=True) + "\n"


def write_documents(
    openapi_path: Path = OPENAPI_PATH, map_schema_path: Path = MAP_SCHEMA_PATH
) -> list[Path]:
    """Write both documents atomically; returns the paths written."""
    written = []
    for path, document in ((openapi_path, openapi_document()), (map_schema_path, map_schema())):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(render(document))
        tmp.replace(path)
        written.append(path)
    return written
