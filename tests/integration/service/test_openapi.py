"""The exported documents in schemas/ match the app (regenerate with `embank openapi`)."""

from __future__ import annotations

import json

from embank.service.http.openapi import (
    MAP_SCHEMA_PATH,
    OPENAPI_PATH,
    map_schema,
    openapi_document,
    render,
)


def test_exported_openapi_document_is_up_to_date():
    committed = OPENAPI_PATH.read_text()
    assert committed == render(openapi_document()), (
        "schemas/openapi.json is stale: run `embank openapi`"
    )


def test_exported_map_schema_is_up_to_date():
    assert MAP_SCHEMA_PATH.read_text() == render(map_schema()), (
        "schemas/map.schema.json is stale: run `embank openapi`"
    )


def test_every_route_of_the_route_table_is_in_the_openapi_document():
    paths = json.loads(OPENAPI_PATH.read_text())["paths"]
    for path, method in [
        ("/v1/sites/{site}/surveys", "post"),
        ("/v1/sites/{site}/designs", "post"),
        ("/v1/sites/{site}/designs/{design_id}/revisions/latest", "get"),
        ("/v1/sites/{site}/designs/{design_id}/revisions/{number}/desired", "get"),
        ("/v1/sites/{site}/designs/{design_id}/progress", "get"),
        ("/v1/sites/{site}/events", "get"),
        ("/readyz", "get"),
        ("/metrics", "get"),
    ]:
        assert method in paths[path], (path, method)
    upload = paths["/v1/sites/{site}/surveys"]["post"]["requestBody"]["content"]
    assert {"application/json", "image/tiff", "application/x-npy", "application/vnd.laszip"} <= set(
        upload
    )
