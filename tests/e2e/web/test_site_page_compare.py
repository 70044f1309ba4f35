"""The site page compares two revisions: it picks them, shows the difference picture and
the volumes the API gives."""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from embank.clients.design_client import DesignClient
from tests.e2e.web.page_helpers import build_site, open_page, wait_for_revision, wait_until

pytestmark = pytest.mark.browser


def test_the_page_compares_revision_1_and_2_with_the_apis_volumes(open_service, browser):
    with DesignClient(open_service) as client:
        name, z, design_id = build_site(client)
        later = np.array(z, dtype=np.float64)
        later[10:20, 10:30] -= 0.2  # dug near the corner: the next revision re-balances
        client.upload_survey(name, later, source="excavator")
    open_page(browser, f"{open_service}/?site={name}&design={design_id}")
    wait_for_revision(browser, 2)
    chosen = browser.execute_script(
        "return [document.getElementById('compare-from').value,"
        " document.getElementById('compare-to').value];"
    )
    assert chosen == ["1", "2"]
    browser.find_element("css selector", "#compare-form button").click()
    wait_until(browser, "return document.getElementById('compare-picture').naturalWidth > 0;")
    shown = browser.find_element("id", "compare-volumes")
    api = httpx.get(
        f"{open_service}/v1/sites/{name}/designs/{design_id}/compare", params={"from": 1, "to": 2}
    ).json()
    assert float(shown.get_attribute("data-cut")) == api["cut_m3"]
    assert float(shown.get_attribute("data-fill")) == api["fill_m3"]
    assert f"net {api['net_m3']:.2f} m" in shown.text and "mean error: revision 1" in shown.text
    browser.get("about:blank")  # its pagehide handler closes the event stream
