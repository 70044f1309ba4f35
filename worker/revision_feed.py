"""Feed a service's revisions into a ServiceRosLink from outside, over the REST API and SSE.

A sidecar for a service that does not call ``ServiceRosLink.publish_revision`` itself (and
what the end-to-end loop test uses while it does not): it follows the site's active design
like the HTTP worker does and publishes each new revision, with its part mask, design line
and the survey it was computed on, through the link.
"""

from __future__ import annotations

import logging
import threading

from embank.bridge.service_link import ServiceRosLink
from embank.worker.http import SiteFollower

LOGGER = logging.getLogger("embank.worker.revision_feed")


class RevisionFeed(SiteFollower):
    """Publish every new revision of the site's active design through ``link``."""

    def __init__(
        self,
        base_url: str,
        *,
        token: str,
        site: str,
        link: ServiceRosLink,
        design_id: int | None = None,
    ) -> None:
        super().__init__(base_url, token=token, site=site, design_id=design_id)
        self.link = link
        self.fed: list[int] = []

    def run(self, stop: threading.Event) -> int:
        followed = self._follow_active_design(stop)
        if followed is None:
            return 0
        frame, design = followed
        fed = 0
        while not stop.is_set():
            if self._newest > fed:
                number = self._newest
                try:
                    desired, part, line, current = self.revision_maps(design, number, frame)
                except Exception as exc:  # the service is busy or restarting: retry
                    self.last_error = f"revision {number}: {exc}"
                    stop.wait(0.5)
                    continue
                self.link.publish_revision(
                    desired, line, revision=number, part=part, current=current
                )
                self.fed.append(number)
                fed = number
            self._wake.wait(0.2)
            self._wake.clear()
        return 0
