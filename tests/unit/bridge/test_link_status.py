"""The ROS links' status: one link's LinkStatus and the service's RosStatus, as /readyz shows them."""

from __future__ import annotations

import dataclasses

from embank.bridge.service_link import LinkStatus
from embank.service.ros.links import RosStatus
from embank.service.ros.machines import MachineLinkStatus

UP = LinkStatus(
    ok=True,
    connected=True,
    url="ws://127.0.0.1:9090",
    last_error=None,
    refused=0,
    superseded=1,
    published=4,
    received=2,
    poses=0,
    site="dyke",
    latest_revision=5,
    published_revision=4,
    reconnects=1,
)
REFUSED = dataclasses.replace(
    UP, ok=False, refused=3, last_error="rosbridge refused publish on /heap1/x: no type"
)


def test_a_link_status_reads_as_its_fields_by_name():
    assert UP.as_dict() == {
        "ok": True,
        "connected": True,
        "url": "ws://127.0.0.1:9090",
        "last_error": None,
        "refused": 0,
        "superseded": 1,
        "published": 4,
        "received": 2,
        "poses": 0,
        "site": "dyke",
        "latest_revision": 5,
        "published_revision": 4,
        "reconnects": 1,
        "wrong_frame": 0,
        "frame_id": "map",
        "input_refused": {},
        "last_input_refusal": None,
    }


def test_without_links_the_ros_side_is_ok_and_connected():
    assert RosStatus(None, {}).as_dict() == {
        "ok": True,
        "connected": True,
        "last_error": None,
        "machines": {},
    }


def test_a_refused_machine_makes_the_ros_side_not_ok_naming_it():
    status = RosStatus(UP, {"heap1": MachineLinkStatus(REFUSED, design_id=7)})
    doc = status.as_dict()
    assert not status.ok and status.connected
    assert doc == {
        **UP.as_dict(),
        "ok": False,
        "last_error": "heap1: rosbridge refused publish on /heap1/x: no type",
        "machines": {"heap1": {**REFUSED.as_dict(), "design_id": 7}},
    }


def test_the_site_links_error_comes_before_a_machines():
    site = dataclasses.replace(UP, ok=False, connected=False, last_error="connection lost")
    status = RosStatus(site, {"heap1": MachineLinkStatus(REFUSED, design_id=7)})
    assert (status.ok, status.connected, status.last_error) == (False, False, "connection lost")
