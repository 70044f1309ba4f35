"""The excavator worker, HTTP mode: the service's REST API and SSE stream, for sites without ROS.

It follows the newest revision of the site's active design (``SiteFollower``): the SSE stream
(``/v1/sites/{site}/events``, ``revision`` events) says when one appears; the desired map
comes from ``/revisions/{n}/desired?format=npy``, its part layer from ``/revisions/{n}/parts``
and its design line from ``/revisions/{n}/line``: the worker needs no design engine. The machine's
current map goes back as an ``excavator`` survey (``POST /surveys?source=excavator``, npy)
at ``publish_hz``, which makes the service re-balance: revisions flow both ways. Given the
name of one of the site's machines, it reports the machine's pose at the same rate
(``POST /machines/{name}/poses``), which the site page draws live.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from embank.clients.design_client import (
    line_from_json,
    map_from_npy,
    npy_bytes,
    parts_from_npy,
    sse_fields,
)
from embank.schemas.maps import FramePayload
from embank.schemas.service import DesignPublic
from embank.terrain.elevation_map import ElevationMap
from embank.terrain.frame import MapFrame
from embank.worker.sim import SimExcavator, dig_once

if TYPE_CHECKING:
    import httpx

LOGGER = logging.getLogger("embank.worker.http")


class SiteFollower:
    """Follows the newest revision of a site's active design through the service's API
    (``_follow_active_design``, then ``_newest`` and ``_wake`` as revisions appear)."""

    def __init__(
        self,
        base_url: str,
        *,
        token: str,
        site: str,
        design_id: int | None = None,
        timeout_s: float = 60.0,
    ) -> None:
        import httpx

        self.base_url, self.site = base_url.rstrip("/"), site
        self.design_id = design_id
        self.http = httpx.Client(
            base_url=self.base_url, headers={"Authorization": f"Bearer {token}"}, timeout=timeout_s
        )
        self._newest = 0  # newest revision number announced
        self._wake = threading.Event()
        self.last_error: str | None = None

    # --- REST ---------------------------------------------------------------------------
    def _get(self, path: str, **params: str) -> httpx.Response:
        r = self.http.get(f"/v1/sites/{self.site}{path}", params=params)
        r.raise_for_status()
        return r

    def _npy_map(self, path: str, frame: MapFrame) -> ElevationMap:
        return map_from_npy(self._get(path, format="npy").content, frame)

    def frame(self) -> MapFrame:
        return FramePayload.model_validate(self._get("").json()["frame"]).to_domain()

    def design(self) -> DesignPublic | None:
        """The active design followed (the given one, else the site's first active one)."""
        designs = [
            DesignPublic.model_validate(d) for d in self._get("/designs", state="active").json()
        ]
        if self.design_id is not None:
            designs = [d for d in designs if d.id == self.design_id]
        return designs[0] if designs else None

    def revision_maps(
        self, design: DesignPublic, number: int, frame: MapFrame
    ) -> tuple[ElevationMap, np.ndarray, np.ndarray, ElevationMap]:
        """(desired, part, design_line_xy, current) of a revision, all as the service stored them."""
        base = f"/designs/{design.id}/revisions/{number}"
        summary = self._get(base).json()
        desired = self._npy_map(f"{base}/desired", frame)
        part = parts_from_npy(self._get(f"{base}/parts", format="npy").content)
        line = line_from_json(self._get(f"{base}/line").json())
        current = self._npy_map(f"/surveys/{summary['survey_id']}/map", frame)
        return desired, part, line, current

    # --- events -------------------------------------------------------------------------
    def _listen(self, design_id: int, stop: threading.Event) -> None:
        last_id = None
        while not stop.is_set():
            headers = {"Accept": "text/event-stream"}
            if last_id is not None:
                headers["Last-Event-ID"] = last_id
            try:
                with self.http.stream(
                    "GET", f"/v1/sites/{self.site}/events", headers=headers, timeout=None
                ) as r:
                    for event_id, event, data in sse_fields(r.iter_lines()):
                        last_id = event_id or last_id
                        if event == "revision":
                            doc = json.loads(data)
                            if (
                                doc.get("design_id") == design_id
                                and doc.get("number", 0) > self._newest
                            ):
                                self._newest = int(doc["number"])
                                self._wake.set()
                        if stop.is_set():
                            return
            except Exception as exc:  # the service restarts or the network drops: resume
                self.last_error = f"event stream: {exc}"
                stop.wait(1.0)

    def _wait_for_design(self, stop: threading.Event) -> DesignPublic | None:
        while not stop.is_set():
            design = self.design()
            if design is not None and design.latest_revision > 0:
                return design
            stop.wait(1.0)
        return None

    def _follow_active_design(self, stop: threading.Event) -> tuple[MapFrame, DesignPublic] | None:
        """(site frame, active design) once the design has a revision, with the event stream
        followed from then on; None when stopped before."""
        frame = self.frame()
        design = self._wait_for_design(stop)
        if design is None:
            return None
        self._newest = design.latest_revision
        threading.Thread(target=self._listen, args=(design.id, stop), daemon=True).start()
        return frame, design


class HttpWorker(SiteFollower):
    """Build the site's active design with a SimExcavator through the service's API."""

    def __init__(
        self,
        base_url: str,
        *,
        token: str,
        site: str,
        machine: SimExcavator,
        publish_hz: float = 1.0,
        max_cycles: int = 0,
        design_id: int | None = None,
        timeout_s: float = 60.0,
        machine_name: str | None = None,
    ) -> None:
        if not publish_hz > 0:
            raise ValueError(f"publish_hz must be > 0, got {publish_hz!r}")
        super().__init__(base_url, token=token, site=site, design_id=design_id, timeout_s=timeout_s)
        self.machine = machine
        self.period_s = 1.0 / publish_hz
        self.max_cycles = max_cycles
        self.machine_name = machine_name
        self.cycles = 0
        self.uploaded = 0
        self.poses_sent = 0
        self.adopted: list[int] = []

    def upload(self, observed: ElevationMap) -> None:
        r = self.http.post(
            f"/v1/sites/{self.site}/surveys",
            params={"source": "excavator", "format": "npy"},
            content=npy_bytes(observed.z_m),
            headers={"Content-Type": "application/x-npy"},
        )
        r.raise_for_status()
        self.uploaded += 1

    def _upload_observed(self) -> None:
        """Upload the machine's map (it has one once it has a design)."""
        observed = self.machine.observed_map()
        if observed is not None:
            self.upload(observed)

    def report_pose(self) -> None:
        """Send where the machine stands, when it has a name on the site and a mission."""
        pose = self.machine.pose()
        if self.machine_name is None or pose is None:
            return
        r = self.http.post(
            f"/v1/sites/{self.site}/machines/{self.machine_name}/poses",
            json={"x_m": pose.x_m, "y_m": pose.y_m, "heading_rad": pose.heading_rad},
        )
        r.raise_for_status()
        self.poses_sent += 1

    def adopt(self, design: DesignPublic, number: int, frame: MapFrame) -> None:
        """Hand revision number to the machine."""
        desired, part, line, current = self.revision_maps(design, number, frame)
        self.machine.set_design(desired, part, line, revision=number, ground_hint=current)
        self.adopted.append(number)
        self.report_pose()

    # --- loop ---------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> int:
        followed = self._follow_active_design(stop)
        if followed is None:
            return 0
        frame, design = followed
        held, next_upload, dirty = 0, 0.0, False
        while not stop.is_set():
            if self._newest > held:
                held = self._newest
                self.adopt(design, held, frame)
            stepped, changed = dig_once(
                self.machine, cycles=self.cycles, max_cycles=self.max_cycles
            )
            self.cycles += int(stepped)
            dirty = dirty or changed
            # Upload only a changed map: an idle machine must not make the service churn.
            if dirty and (time.monotonic() >= next_upload or not self.machine.active):
                self._upload_observed()
                self.report_pose()
                next_upload, dirty = time.monotonic() + self.period_s, False
            if self.max_cycles and self.cycles >= self.max_cycles:
                if dirty:
                    self._upload_observed()
                return 0
            if not stepped:
                self._wake.wait(0.2)
                self._wake.clear()
        return 0
