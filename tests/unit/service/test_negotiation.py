"""Content negotiation of downloads and the upload format of surveys."""

from __future__ import annotations

import pytest

from embank.service.errors import NotAcceptable, UnsupportedMediaType
from embank.service.http.maps_out import DESIRED_FORMATS, MAP_FORMATS, negotiate
from embank.service.ingest.maps_in import upload_format


@pytest.mark.parametrize(
    ("format_param", "accept", "expected"),
    [
        (None, None, "json"),
        (None, "*/*", "json"),
        (None, "image/tiff", "tif"),
        (None, "model/stl, image/png;q=0.9", "stl"),
        (None, "image/png;q=0.5, application/vnd.landxml+xml", "landxml"),
        (None, "text/html, model/gltf-binary;q=0.1", "glb"),
        ("tiff", "image/png", "tif"),
        ("GEOTIFF", None, "tif"),
    ],
)
def test_negotiate_picks_the_best_offered_format(format_param, accept, expected):
    assert negotiate(format_param, accept, DESIRED_FORMATS) == expected


def test_negotiate_refuses_what_is_not_offered():
    with pytest.raises(NotAcceptable, match="obj"):
        negotiate("obj", None, MAP_FORMATS)
    with pytest.raises(NotAcceptable, match="text/html"):
        negotiate(None, "text/html", MAP_FORMATS)
    with pytest.raises(NotAcceptable):
        negotiate(None, "image/png;q=0", MAP_FORMATS)


@pytest.mark.parametrize(
    ("content_type", "param", "expected"),
    [
        ("application/json; charset=utf-8", None, "json"),
        ("image/tiff", None, "tif"),
        ("application/vnd.laszip", None, "laz"),
        ("application/octet-stream", "laz", "laz"),
        (None, "TIFF", "tif"),
    ],
)
def test_upload_format_from_content_type_or_param(content_type, param, expected):
    assert upload_format(content_type, param) == expected


def test_upload_format_refuses_unknown_types():
    with pytest.raises(UnsupportedMediaType, match="text/csv"):
        upload_format("text/csv", None)
    with pytest.raises(UnsupportedMediaType, match="xyz"):
        upload_format(None, "xyz")
