"""The whole loop over ROS: service -> relay -> worker -> relay -> service, through a restart.

The service creates its ServiceRosLink from ``rosbridge_url``, hands it every new revision
and stores every excavator map as a survey. (While a service build does not hand revisions
to the link itself, ``ctx.on_revision`` unset, clients.revision_feed does it over REST + SSE.)
Midway the relay is killed; a survey posted while it is away makes a revision that must still
reach the worker after the relay comes back.
"""

from __future__ import annotations

import io
import socket
import threading

import numpy as np

from embank.bridge.relay import RelayThread
from embank.bridge.ros_client import RosClient
from embank.worker.revision_feed import RevisionFeed
from embank.worker.ros import RosWorker
from embank.worker.sim import SimExcavator

from .conftest import Service, make_site, wait_until

SITE = "ros-site"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _latest(c, design_id) -> int:
    return c.get(f"/v1/sites/{SITE}/designs/{design_id}/revisions/latest").json()["number"]


def _post_map(c, observed) -> None:
    buf = io.BytesIO()
    np.save(buf, np.asarray(observed.z_m, dtype=np.float32))
    r = c.post(
        f"/v1/sites/{SITE}/surveys",
        params={"source": "manual", "format": "npy"},
        content=buf.getvalue(),
        headers={"Content-Type": "application/x-npy"},
    )
    assert r.status_code == 201, r.text


def test_the_ros_loop_builds_the_embankment_and_loses_no_revision_over_a_relay_restart(db_url):
    port = _free_port()
    relay = RelayThread(port=port).start()
    service = Service(db_url, rosbridge_url=relay.url, rosbridge_site=SITE)
    stop = threading.Event()
    threads = []
    client = None
    try:
        link = service.app.state.ctx.ros_link
        c = service.client()
        design_id = make_site(c, SITE)
        client = RosClient(relay.url, initial_delay_s=0.2, max_delay_s=1.0).start()
        worker = RosWorker(client, SimExcavator(seed=0), publish_hz=1.0).start()
        targets = [worker.run]
        if getattr(service.app.state.ctx, "on_revision", None) is None:
            feed = RevisionFeed(service.url, token=service.token, site=SITE, link=link)
            targets.append(feed.run)
        for target in targets:
            threads.append(threading.Thread(target=target, args=(stop,), daemon=True))
            threads[-1].start()
        assert wait_until(lambda: worker.machine.revision == 1, deadline_s=30), link.status()
        # excavator maps come back over ROS as surveys and make new revisions
        assert wait_until(lambda: _latest(c, design_id) >= 3, deadline_s=60)
        assert c.get("/readyz").json()["checks"]["ros"]["connected"] is True

        relay.stop()
        assert wait_until(lambda: not link.status().connected, deadline_s=10)
        assert c.get("/readyz").status_code == 503
        before = _latest(c, design_id)
        _post_map(c, worker.machine.observed_map())  # a revision made while ROS is away
        assert wait_until(lambda: _latest(c, design_id) > before, deadline_s=30)
        away = _latest(c, design_id)
        assert wait_until(lambda: link.status().site.latest_revision == away, deadline_s=30)

        relay = RelayThread(port=port).start()
        assert wait_until(lambda: (worker.machine.revision or 0) >= away, deadline_s=30)
        assert wait_until(lambda: worker.machine.progress().done, deadline_s=120)
        # the loop settles: the worker holds the service's newest revision
        assert wait_until(lambda: worker.machine.revision == _latest(c, design_id), deadline_s=60)
        status = c.get("/readyz").json()["checks"]["ros"]
        assert status["connected"] and status["reconnects"] >= 1 and status["received"] >= 2
        progress = c.get(f"/v1/sites/{SITE}/designs/{design_id}/progress").json()
        assert progress["moved_share"] > 0.3
        surveys = c.get(f"/v1/sites/{SITE}/surveys").json()
        assert sum(s["source"] == "excavator" for s in surveys) >= 2
    finally:
        stop.set()
        for t in threads:
            t.join(20)
        if client is not None:
            client.stop()
        service.stop()
        relay.stop()
