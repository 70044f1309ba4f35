"""A real design service (``embank serve`` under uvicorn, SQLite) for the client tests."""

from __future__ import annotations

import pytest

from tests.support import services


@pytest.fixture(scope="session")
def service_url(tmp_path_factory):
    """Base URL of one --insecure-dev service shared by the client tests."""
    yield from services.open_service(tmp_path_factory, "client-service")


@pytest.fixture(scope="session")
def secured_service(tmp_path_factory):
    """(URL, admin token) of a service that needs tokens."""
    yield from services.secured_service(tmp_path_factory, "client-secured")
