"""Real design services (``embank serve`` under uvicorn, SQLite) for session fixtures.

Each is a generator for a fixture to ``yield from``: it starts the service in a fresh
folder of ``tmp_path_factory`` (its database and log), yields, and stops it afterwards.
"""

from __future__ import annotations

from embank.processes import start_secured_service, start_service, stop


def open_service(tmp_path_factory, folder_name: str):
    """Yield the base URL of an --insecure-dev service."""
    folder = tmp_path_factory.mktemp(folder_name)
    child, url = start_service(f"sqlite:///{folder / 'embank.db'}", log_dir=folder)
    yield url
    stop(child)


def secured_service(tmp_path_factory, folder_name: str):
    """Yield (URL, admin token) of a service that needs tokens."""
    folder = tmp_path_factory.mktemp(folder_name)
    child, url, token = start_secured_service(f"sqlite:///{folder / 'embank.db'}", log_dir=folder)
    yield url, token
    stop(child)
