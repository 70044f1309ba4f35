"""A real design service (``embank serve`` under uvicorn, SQLite) for the client tests."""

from __future__ import annotations

import pytest

from embank.processes import start_secured_service, start_service, stop


@pytest.fixture(scope="session")
def service_url(tmp_path_factory):
    """Base URL of one --insecure-dev service shared by the client tests."""
    folder = tmp_path_factory.mktemp("client-service")
    child, url = start_service(f"sqlite:///{folder / 'embank.db'}", log_dir=folder)
    yield url
    stop(child)


@pytest.fixture(scope="session")
def secured_service(tmp_path_factory):
    """(URL, admin token) of a service that needs tokens."""
    folder = tmp_path_factory.mktemp("client-secured")
    child, url, token = start_secured_service(f"sqlite:///{folder / 'embank.db'}", log_dir=folder)
    yield url, token
    stop(child)
