"""The ROS worker against the relay: it builds a revision sent by the service link."""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pytest

from embank.bridge.pose import POSE_TYPE, pose_from_msg
from embank.bridge.ros_client import STRING_TYPE, RosClient
from embank.bridge.service_link import ServiceRosLink
from embank.worker.ros import RosWorker
from embank.worker.sim import SimExcavator

from .conftest import wait_until


def test_worker_builds_the_revision_and_reports_back(relay, small_design):
    original, design = small_design
    surveys, lock = [], threading.Lock()

    def submit(m):
        with lock:
            surveys.append(m)

    link = ServiceRosLink(relay.url, site="demo", submit_survey=submit, throttle_ms=200).start()
    client = RosClient(relay.url).start()
    watcher = RosClient(relay.url).start()
    progress, opened = [], []
    watcher.subscribe(
        "/excavator/progress", STRING_TYPE[1], lambda m: progress.append(json.loads(m["data"]))
    )
    worker = RosWorker(client, SimExcavator(seed=0), publish_hz=4.0).start()
    stop = threading.Event()
    thread = threading.Thread(target=worker.run, args=(stop,), daemon=True)
    thread.start()
    try:
        link.publish_revision(
            design.desired, design.design_line_xy, revision=1, part=design.part, current=original
        )
        assert wait_until(lambda: worker.machine.revision == 1, deadline_s=15)
        assert worker.held.maps.map("elevation").equals(original)
        assert wait_until(lambda: progress and progress[-1]["done"], deadline_s=90)
        final = worker.machine.observed_map()
        assert wait_until(lambda: surveys and surveys[-1].equals(final), deadline_s=10)
        assert progress[-1]["revision"] == 1 and progress[-1]["mean_error_m"] < 0.1
        moved = np.nansum(np.abs(final.z_m - original.z_m))
        assert moved > 0 and link.status().received == len(surveys)
        # the machine stands still now: a subscriber that comes late still gets its pose
        # (latched), the newest the worker sent
        assert wait_until(lambda: worker.poses_sent and worker._pose_sent == worker.machine.pose())
        late = RosClient(relay.url).start()
        opened.append(late)
        poses = []
        late.subscribe("/excavator/pose", POSE_TYPE[1], lambda m: poses.append(pose_from_msg(m)))
        assert wait_until(lambda: poses, deadline_s=10), "the late subscriber got no pose"
        stands = worker.machine.pose()
        assert (poses[-1].x_m, poses[-1].y_m) == (stands.x_m, stands.y_m)
        assert math.cos(poses[-1].heading_rad - stands.heading_rad) == pytest.approx(1.0)
    finally:
        stop.set()
        thread.join(10)
        for c in (client, watcher, *opened):
            c.stop()
        link.stop()
