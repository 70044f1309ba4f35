"""A machine's pose over the real rosbridge_server (ROS 1): the worker publishes it as
geometry_msgs/PoseStamped on ``<ns>/excavator/pose`` and the service stores it as the
machine's pose, as ``POST .../machines/{name}/poses`` does; ``rostopic`` judges the type and
frame, and a typed rospy publisher (``rostopic pub``) in another frame is refused.
"""

from __future__ import annotations

import math
import subprocess
import threading

import pytest

from embank.bridge.ros_client import RosClient
from embank.bridge.topics import topics_of
from embank.worker.ros import RosWorker
from embank.worker.sim import SimExcavator

from .conftest import Service, make_site, wait_until

SITE = "machine-pose"
ODOM_POSE = (
    "{header: {frame_id: odom}, pose: {position: {x: 6.5, y: 7.25, z: 0.0},"
    " orientation: {x: 0.0, y: 0.0, z: 0.7071067811865476, w: 0.7071067811865476}}}"
)


def _rostopic_pub(real_ros1, topic: str, msg: str) -> subprocess.Popen:
    argv = ["rostopic", "pub", "-r", "2", topic, "geometry_msgs/PoseStamped", msg]
    return subprocess.Popen(
        argv, env=real_ros1.node_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )


def _subscribers(real_ros1, topic: str) -> str:
    """The Subscribers section of ``rostopic info``."""
    return real_ros1.command("rostopic", "info", topic).stdout.partition("Subscribers:")[2]


def test_the_worker_publishes_its_pose_and_the_service_stores_it_as_the_machines(real_ros1, db_url):
    service = Service(db_url, rosbridge_url=real_ros1.url)
    client = publisher = None
    stop = threading.Event()
    try:
        c = service.client()
        design_id = make_site(c, SITE)
        body = {
            "name": "poser",
            "ros_namespace": "/poser",
            "ros_version": 1,
            "design_id": design_id,
        }
        r = c.post(f"/v1/sites/{SITE}/machines", json=body)
        assert r.status_code == 201, r.text
        topics = r.json()["topics"]
        assert topics == topics_of("/poser") and topics["pose"] == "/poser/excavator/pose"
        poses = f"/v1/sites/{SITE}/machines/poser/poses"
        status = lambda: c.get("/readyz").json()["checks"]["ros"]["machines"]["poser"]  # noqa: E731

        # a typed publisher in another frame than the maps': refused, named, nothing stored
        publisher = _rostopic_pub(real_ros1, topics["pose"], ODOM_POSE)
        refusal = "header.frame_id must be 'map' (the maps' frame), got 'odom'"
        assert wait_until(lambda: refusal in (status()["last_error"] or ""), deadline_s=30)
        assert c.get(poses).json() == []
        publisher.terminate()
        publisher.communicate(timeout=20)
        publisher = None

        echo = subprocess.Popen(  # subscribed before the worker publishes
            ["rostopic", "echo", "-n", "1", f"{topics['pose']}/header/frame_id"],
            env=real_ros1.node_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert wait_until(
            lambda: "/rostopic_" in _subscribers(real_ros1, topics["pose"]), deadline_s=30
        )
        client = RosClient(real_ros1.url).start()
        worker = RosWorker(
            client,
            SimExcavator(seed=0),
            desired_topic=topics["desired"],
            path_topic=topics["path"],
            excavator_topic=topics["excavator"],
            progress_topic=topics["progress"],
            pose_topic=topics["pose"],
            publish_hz=4.0,
            max_cycles=10,
        ).start()
        thread = threading.Thread(target=worker.run, args=(stop,), daemon=True)
        thread.start()
        assert wait_until(lambda: worker.poses_sent >= 1, deadline_s=60), worker.last_error
        info = real_ros1.command("rostopic", "info", topics["pose"])
        assert "Type: geometry_msgs/PoseStamped" in info.stdout, info.stdout
        out, err = echo.communicate(timeout=60)
        assert echo.returncode == 0 and out.splitlines()[0] == '"map"', err
        thread.join(120)  # max_cycles: the worker publishes its last state and returns
        assert not thread.is_alive()
        final = worker.machine.pose()
        assert wait_until(
            lambda: (got := c.get(poses).json()) and got[-1]["x_m"] == final.x_m, deadline_s=30
        )
        stored = c.get(poses).json()
        assert 1 <= len(stored) <= worker.poses_sent
        last = stored[-1]
        assert (last["machine"], last["design_id"]) == ("poser", design_id)
        assert (last["x_m"], last["y_m"]) == (final.x_m, final.y_m)
        wrapped = math.atan2(math.sin(final.heading_rad), math.cos(final.heading_rad))
        assert last["heading_rad"] == pytest.approx(wrapped, abs=1e-12)
    finally:
        stop.set()
        if publisher is not None:
            publisher.terminate()
            publisher.communicate(timeout=20)
        if client is not None:
            client.stop()
        service.stop()
