"""The ROS link inside the service, against the local rosbridge relay: each new revision is
published as a GridMap, and an excavator map from ROS becomes an 'excavator' survey."""

from __future__ import annotations

import functools
import io

import numpy as np
import pytest
from svc_helpers import FRAME, PAD, make_site, ramp_map, start_server, upload

from tests.support.polling import wait_until

_wait = functools.partial(wait_until, deadline_s=20.0)


@pytest.fixture()
def relay():
    from embank.bridge.relay import RelayThread

    server = RelayThread().start()
    yield server
    server.stop()


def test_revisions_go_out_and_excavator_maps_come_in_over_ros(relay, tmp_path):
    from embank.bridge.ros_client import RosClient

    site = "ros-site"
    server = start_server(
        f"sqlite:///{tmp_path / 'ros.db'}", rosbridge_url=relay.url, rosbridge_site=site
    )
    excavator = RosClient(relay.url).start()
    try:
        assert excavator.wait_connected()
        got = []
        excavator.subscribe_map("/design/desired_elevation_map", got.append, expect_manifest=True)
        with server.client(server.admin_token) as c:
            assert _wait(lambda: c.get("/readyz").status_code == 200)
            make_site(c, site)
            upload(c, site, ramp_map())
            design_id = c.post(
                f"/v1/sites/{site}/designs", json={"name": "d", "spec": {"pad": PAD}}
            ).json()["id"]
            assert _wait(lambda: any(m.revision == 1 for m in got))
            desired = np.load(
                io.BytesIO(
                    c.get(
                        f"/v1/sites/{site}/designs/{design_id}/revisions/1/desired?format=npy"
                    ).content
                )
            )
            sent = next(m for m in got if m.revision == 1).maps.map("desired_elevation")
            np.testing.assert_allclose(sent.z_m, desired, atol=1e-6)
            # The excavator publishes its map: a survey of the site, and revision 2 from it.
            excavator.publish_map(
                "/excavator/elevation_map", {"elevation": ramp_map(offset_m=1.0)}, revision=7
            )
            assert _wait(lambda: len(c.get(f"/v1/sites/{site}/surveys").json()) == 2)
            survey = c.get(f"/v1/sites/{site}/surveys").json()[-1]
            assert survey["source"] == "excavator" and survey["input_format"] == "ros"
            assert _wait(lambda: any(m.revision == 2 for m in got))
            # "published" counts what rosbridge accepted: no refusal within the settle time
            ros = lambda: c.get("/readyz").json()["checks"]["ros"]  # noqa: E731
            assert _wait(lambda: ros()["published"] >= 2)
            status = ros()
            assert status["connected"] and status["received"] == 1
            assert FRAME["rows"] == sent.frame.rows
    finally:
        excavator.stop()
        server.stop()
