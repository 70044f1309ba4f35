"""A real design service (``embank serve`` under uvicorn, SQLite) for the client tests."""

from __future__ import annotations

import pytest

from tests.support.services import open_service, secured_service  # noqa: F401 (fixtures)


@pytest.fixture(scope="session")
def service_url(open_service):  # noqa: F811 (the imported fixture)
    """Base URL of one --insecure-dev service shared by the client tests."""
    return open_service
