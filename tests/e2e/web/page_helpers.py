"""What the site page tests share: a built site, waits, the browser's viewport and downloads."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np

from embank.clients.design_client import DesignClient
from embank.design.synthetic import s_curve_spec_doc, sloping_site
from tests.support import polling

WAIT_S = 60
SCREENSHOTS = Path(os.environ.get("EMBANK_SCREENSHOTS", Path(__file__).parent / "screenshots"))

# every text on the page at >= 11 CSS px as drawn (an SVG's text scaled by its viewBox
# counts as drawn), and no <img>/<canvas> shown smaller than its natural size; returns
# the offenders as strings
READABILITY_JS = """
const bad = [], dpr = window.devicePixelRatio || 1;
const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
for (let node = walker.nextNode(); node; node = walker.nextNode()) {
  const el = node.parentElement;
  if (!node.textContent.trim() || !el || !el.getClientRects().length) continue;
  if (el.closest('[hidden], option, script, style, title')) continue;
  let px = parseFloat(getComputedStyle(el).fontSize);
  const svg = el.closest('svg');
  if (svg && el instanceof SVGElement) { const m = svg.getScreenCTM(); px *= m ? Math.hypot(m.a, m.b) : 1; }
  if (px < 11 - 1e-6) bad.push(`${px.toFixed(1)} px: ${el.tagName} "${node.textContent.trim().slice(0, 40)}"`);
}
for (const el of document.querySelectorAll('img, canvas')) {
  if (!el.getClientRects().length) continue;
  const natural = el.tagName === 'IMG' ? el.naturalWidth : el.width;
  const shown = el.getBoundingClientRect().width * dpr;
  if (natural && shown + 0.5 < natural) bad.push(`${el.id || el.tagName} shown ${shown.toFixed(0)} device px < natural ${natural}`);
}
return bad;
"""


def build_site(client: DesignClient) -> tuple[str, np.ndarray, int]:
    """A site on the S-curve case (0.2 m grid) with one survey and a design at revision 1."""
    site_map = sloping_site(resolution_m=0.2)
    name = f"s-curve-{uuid.uuid4().hex[:6]}"
    client.create_site(name, site_map.frame)
    client.upload_survey(name, site_map, source="drone")
    design = client.create_design(name, s_curve_spec_doc(), name="s-curve")
    return name, np.asarray(site_map.z_m), design.id


def wait_for(browser, css: str):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(browser, WAIT_S).until(
        ec.presence_of_element_located((By.CSS_SELECTOR, css))
    )


def wait_until(browser, script: str, *args):
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(browser, WAIT_S).until(lambda b: b.execute_script(script, *args))


def open_page(browser, url: str) -> None:
    """Load the page and wait until it has drawn its maps (or said why not)."""
    browser.get(url)
    wait_until(browser, "return document.body.dataset.ready === 'yes';")


def wait_for_revision(browser, number: int) -> None:
    wait_for(browser, f'#timeline tbody tr[data-number="{number}"]')
    wait_until(
        browser,
        "return document.getElementById('maps-revision').textContent.endsWith(arguments[0]);",
        f"revision {number}",
    )


def viewport(browser, width: int, height: int, *, scale: float = 1, mobile: bool = False):
    """Emulate a viewport of width x height CSS px (CDP device metrics)."""
    browser.execute_cdp_cmd(
        "Emulation.setDeviceMetricsOverride",
        {"width": width, "height": height, "deviceScaleFactor": scale, "mobile": mobile},
    )


def reset_viewport(browser) -> None:
    browser.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})


def allow_downloads(browser, folder: Path) -> None:
    browser.execute_cdp_cmd(
        "Page.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(folder)}
    )


def downloaded(folder: Path, name: str) -> bytes:
    """The bytes of a finished download (Chromium writes *.crdownload until it is done)."""
    path = folder / name

    def finished() -> bool:
        return (
            path.exists()
            and not (folder / f"{name}.crdownload").exists()
            and bool(path.read_bytes())
        )

    if not polling.wait_until(finished, deadline_s=WAIT_S, poll_s=0.1):
        raise AssertionError(
            f"{name} was not downloaded; the folder holds {sorted(os.listdir(folder))}"
        )
    return path.read_bytes()


def hover(browser, element, dx: int, dy: int) -> None:
    """Move the pointer to (dx, dy) CSS px from the element's centre."""
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(browser).move_to_element_with_offset(element, dx, dy).perform()
