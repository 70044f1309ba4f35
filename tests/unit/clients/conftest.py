"""The client tests' fixtures on the design service of tests/conftest.py (``embank serve``
under uvicorn, SQLite)."""

from __future__ import annotations

import pytest

from embank.clients.design_client import DesignClient
from embank.design.synthetic import s_curve_spec_doc, sloping_site
from tests.support.names import unique


@pytest.fixture(scope="session")
def service_url(open_service):
    """Base URL of the --insecure-dev service the client tests share."""
    return open_service


@pytest.fixture(scope="module")
def client(service_url):
    with DesignClient(service_url) as c:
        yield c


@pytest.fixture(scope="module")
def built(client):
    """A site on the paper's S-curve case (0.2 m grid), one survey and one design with revision 1."""
    site_map = sloping_site(resolution_m=0.2)
    name = unique("s-curve")
    client.create_site(name, site_map.frame)
    client.upload_survey(name, site_map, source="drone")
    design = client.create_design(name, s_curve_spec_doc(), name="s-curve")
    return name, site_map, design
