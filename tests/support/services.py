"""Session fixtures: real design services (``embank serve`` under uvicorn, SQLite).

A conftest imports the ones its tests use; each conftest that does gets its own services,
each in a fresh folder of ``tmp_path_factory`` (its database, log and export cache), stopped
at the end.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import pytest

from embank.processes import start_secured_service, start_service, stop


@contextlib.contextmanager
def _own_exports(folder: Path) -> Iterator[None]:
    """A service started meanwhile caches exports in folder: the default folder is shared by
    every service on the machine, and a service removes its partial files as it starts."""
    with pytest.MonkeyPatch.context() as env:
        env.setenv("EMBANK_EXPORT_CACHE_DIR", str(folder / "exports"))
        yield


@pytest.fixture(scope="session")
def open_service(tmp_path_factory):
    """Base URL of an --insecure-dev service."""
    folder = tmp_path_factory.mktemp("open-service")
    with _own_exports(folder):
        child, url = start_service(f"sqlite:///{folder / 'embank.db'}", log_dir=folder)
    yield url
    stop(child)


@pytest.fixture(scope="session")
def secured_service(tmp_path_factory):
    """(URL, admin token) of a service that needs tokens."""
    folder = tmp_path_factory.mktemp("secured-service")
    with _own_exports(folder):
        child, url, token = start_secured_service(
            f"sqlite:///{folder / 'embank.db'}", log_dir=folder
        )
    yield url, token
    stop(child)
