"""The excavator worker, ROS mode: desired map + design line in, current map + progress out.

Like HEAP in the paper (Fig. 2; Sect. 2.3 item 1) the worker subscribes to the desired
elevation map (``/design/desired_elevation_map``, GridMap layers ``desired_elevation``,
``part`` and optionally ``elevation``, whole or tiled) and the design line
(``/design/path``, nav_msgs/Path), runs the fabrication loop against the simulated
excavator, and publishes what its sensors see on ``/excavator/elevation_map`` (latched,
at ``publish_hz``) plus a std_msgs/String JSON progress message on ``/excavator/progress``
and, once it has a mission, where it stands as geometry_msgs/PoseStamped on
``/excavator/pose`` (the maps' frame; the service stores it as the machine's pose) at up to
``pose_hz``, only when it moved, latched: a subscriber that comes late (the service's link
after a restart, a viewer) gets where an idle machine stands. A machine
of the service (``POST /machines``) has these topics under its namespace (``--namespace``,
bridge/topics.py).
A map and the line published for it share a header stamp; the worker adopts a map once its
line is there (or after ``path_wait_s`` with the newest line it has). Its maps and poses go
out in the frame of the design it builds (the header's frame_id: the service's frame for this
machine, bridge/frames.py), positions as they came. A ``--ground`` file in the CRS (a GeoTIFF
in LV95, say) is moved into that frame by the service's transform on ``/tf_static`` before
the first mission; until that transform is there the worker waits, and ``last_error`` says so.

HTTP mode (``--service URL``) is in worker/http.py.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from embank.bridge.errors import FrameError
from embank.bridge.frames import (
    TF_STATIC_TOPIC,
    TF_TYPE,
    crs_frame_id,
    placed_in_frame,
    transforms_of,
)
from embank.bridge.gridmap import DEFAULT_FRAME_ID
from embank.bridge.path import PATH_TYPE, line_from_path_msg
from embank.bridge.pose import POSE_TYPE, pose_msg
from embank.bridge.ros_client import STRING_TYPE, RosClient
from embank.bridge.tiles import DEFAULT_MAX_MESSAGE_BYTES, ReceivedMap
from embank.terrain.elevation_map import ElevationMap
from embank.worker.sim import SimExcavator, WorkerProgress, dig_once

if TYPE_CHECKING:
    from embank.fabrication.machine import Pose2

LOGGER = logging.getLogger("embank.worker.ros")


def design_of(received: ReceivedMap) -> tuple[ElevationMap, np.ndarray | None, ElevationMap | None]:
    """(desired, part or None, ground hint or None) from a desired-map message."""
    layers = received.maps.layers
    name = "desired_elevation" if "desired_elevation" in layers else next(iter(layers))
    desired = received.maps.map(name)
    part = None
    if "part" in layers:
        part = np.nan_to_num(layers["part"], nan=0.0).astype(np.uint8)
    ground = received.maps.map("elevation") if "elevation" in layers else None
    return desired, part, ground


def progress_msg(progress: WorkerProgress, *, cycles_run: int) -> dict[str, str]:
    """std_msgs/String with the progress and the cycles this worker ran as JSON (NaN as null)."""
    doc = {**progress.as_dict(), "cycles_run": cycles_run}
    clean = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in doc.items()}
    return {"data": json.dumps(clean)}


class RosWorker:
    """Glue between a RosClient and a SimExcavator; ``run`` loops until stopped."""

    def __init__(
        self,
        client: RosClient,
        machine: SimExcavator,
        *,
        desired_topic: str = "/design/desired_elevation_map",
        path_topic: str = "/design/path",
        excavator_topic: str = "/excavator/elevation_map",
        progress_topic: str = "/excavator/progress",
        pose_topic: str | None = "/excavator/pose",
        publish_hz: float = 1.0,
        pose_hz: float = 2.0,
        max_cycles: int = 0,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        path_wait_s: float = 2.0,
        on_design: Callable[[ReceivedMap], None] | None = None,
    ) -> None:
        if not publish_hz > 0:
            raise ValueError(f"publish_hz must be > 0, got {publish_hz!r}")
        if not pose_hz > 0:
            raise ValueError(f"pose_hz must be > 0, got {pose_hz!r}")
        self.client, self.machine = client, machine
        self.desired_topic, self.path_topic = desired_topic, path_topic
        self.excavator_topic, self.progress_topic = excavator_topic, progress_topic
        self.pose_topic = pose_topic
        self.period_s = 1.0 / publish_hz
        self.pose_period_s = 1.0 / pose_hz
        self.max_cycles = max_cycles
        self.max_message_bytes = max_message_bytes
        self.path_wait_s = path_wait_s
        self.on_design = on_design
        self._lock = threading.Lock()
        self._pending: tuple[ReceivedMap, float] | None = None
        self._paths: dict[int, np.ndarray] = {}
        self._latest_path: np.ndarray | None = None
        self.held: ReceivedMap | None = None
        self.frame_id = DEFAULT_FRAME_ID  # the frame of the newest design received
        self.transforms: dict[str, tuple[str, tuple[float, float, float]]] = {}  # /tf_static
        self.cycles = 0
        self.published = 0
        self.poses_sent = 0
        self._pose_sent: Pose2 | None = None  # the last pose published
        self.last_error: str | None = None

    def start(self) -> RosWorker:
        self.client.subscribe_map(self.desired_topic, self._on_design, expect_manifest=True)
        self.client.subscribe(self.path_topic, PATH_TYPE[self.client.ros_version], self._on_path)
        self.client.subscribe(TF_STATIC_TOPIC, TF_TYPE[self.client.ros_version], self._on_tf)
        return self

    def _on_tf(self, msg: dict[str, Any]) -> None:
        """Keep the service's transforms: a --ground file in the CRS is placed by them."""
        try:
            known = transforms_of(msg)
        except (FrameError, KeyError, TypeError) as exc:
            self.last_error = f"bad /tf_static message: {exc}"
            return
        with self._lock:
            self.transforms.update(known)

    def _on_design(self, received: ReceivedMap) -> None:
        with self._lock:
            self._pending = (received, time.monotonic())
            self.held = received
            self.frame_id = received.maps.frame_id
        if self.on_design is not None:
            self.on_design(received)

    def _on_path(self, msg: dict[str, Any]) -> None:
        from embank.bridge.gridmap import stamp_ns_of

        try:
            line = line_from_path_msg(msg)
        except ValueError as exc:
            self.last_error = f"bad design line: {exc}"
            return
        with self._lock:
            self._paths[stamp_ns_of(msg.get("header") or {})] = line
            self._latest_path = line
            for stamp in sorted(self._paths)[:-8]:
                del self._paths[stamp]

    def _take_design(self) -> tuple[ReceivedMap, np.ndarray] | None:
        with self._lock:
            if self._pending is None:
                return None
            received, since = self._pending
            line = self._paths.get(received.maps.stamp_ns)
            if line is None and time.monotonic() - since >= self.path_wait_s:
                line = self._latest_path
            if line is None:
                return None
            self._pending = None
            return received, line

    def _adopt(self, received: ReceivedMap, line: np.ndarray) -> None:
        desired, part, ground = design_of(received)
        if not self._place_ground(received):
            with self._lock:  # tried again once the transform is there
                self._pending = self._pending or (received, time.monotonic())
                self._paths[received.maps.stamp_ns] = line
            return
        try:
            self.machine.set_design(
                desired, part, line, revision=received.revision, ground_hint=ground
            )
        except ValueError as exc:
            self.last_error = f"revision {received.revision}: {exc}"
            LOGGER.error("cannot build revision %s: %s", received.revision, exc)

    def _place_ground(self, received: ReceivedMap) -> bool:
        """Move the --ground map, when it is in the CRS, into the design's frame before the
        first mission (False, with last_error saying why, while /tf_static lacks the
        transform from the CRS frame to that frame)."""
        ground = self.machine.ground
        if self.machine.mission is not None or ground is None:
            return True
        frame_id = received.maps.frame_id
        with self._lock:
            placed = placed_in_frame(ground, frame_id, self.transforms)
        if placed is None:
            error = (
                f"the ground (--ground) is in {ground.frame.crs} and the design in frame "
                f"{frame_id!r}: waiting for the transform from {crs_frame_id(ground.frame.crs)!r} "
                f"to {frame_id!r} on {TF_STATIC_TOPIC} to place it"
            )
            if error != self.last_error:
                LOGGER.error("%s", error)
            self.last_error = error
            return False
        self.machine.ground = placed
        return True

    def publish_state(self, *, map_too: bool = True) -> bool:
        """Publish the progress message, and the current map when map_too."""
        observed = self.machine.observed_map()
        ok = True
        if map_too and observed is not None:
            ok = self.client.publish_map(
                self.excavator_topic,
                {"elevation": observed},
                max_message_bytes=self.max_message_bytes,
                frame_id=self.frame_id,
            )
        msg = progress_msg(self.machine.progress(), cycles_run=self.cycles)
        ok = (
            self.client.publish(self.progress_topic, STRING_TYPE[self.client.ros_version], msg)
            and ok
        )
        if ok:
            self.published += 1
        return ok

    def publish_pose(self) -> bool:
        """Publish where the machine stands when it moved since the last pose sent (an idle
        machine adds no poses); nothing before its first mission."""
        pose = self.machine.pose()
        if self.pose_topic is None or pose is None or pose == self._pose_sent:
            return True
        version = self.client.ros_version
        msg = pose_msg(
            pose, ros_version=version, frame_id=self.frame_id, stamp_ns=self.client.next_stamp_ns()
        )
        # latched: an idle machine sends no more poses, so a late subscriber gets the last
        if not self.client.publish(self.pose_topic, POSE_TYPE[version], msg, latch=True):
            return False
        self._pose_sent = pose
        self.poses_sent += 1
        return True

    def run(self, stop: threading.Event) -> int:
        """Loop: adopt new designs, step dig cycles, publish at the configured rate.

        The map goes out only when it changed since the last one (soil moved, or a scan saw
        more: worker.sim.dig_once), the last cycle's too (each map becomes a survey and a
        re-balance in the service: an idle machine must not make it churn); progress goes
        out at every period, the pose at up to pose_hz when the machine moved.
        """
        next_publish, next_pose, dirty = 0.0, 0.0, False
        while not stop.is_set():
            design = self._take_design()
            if design is not None:
                self._adopt(*design)
            stepped, changed = dig_once(
                self.machine, cycles=self.cycles, max_cycles=self.max_cycles
            )
            self.cycles += int(stepped)
            dirty = dirty or changed
            if time.monotonic() >= next_pose and self.publish_pose():
                next_pose = time.monotonic() + self.pose_period_s
            due = time.monotonic() >= next_publish
            if (due or (dirty and not self.machine.active)) and self.publish_state(map_too=dirty):
                next_publish, dirty = time.monotonic() + self.period_s, False
            if self.max_cycles and self.cycles >= self.max_cycles:
                self.publish_state(map_too=dirty)
                self.publish_pose()
                return 0
            if not stepped:
                stop.wait(0.05)
        return 0


def worker_topics(args: argparse.Namespace) -> dict[str, str]:
    """The topics by role: each --<role>-topic given, else the one under --namespace."""
    from embank.bridge.topics import topics_of

    return {
        role: getattr(args, f"{role}_topic", None) or topic
        for role, topic in topics_of(getattr(args, "namespace", None) or "").items()
    }


def run_from_args(args: argparse.Namespace) -> int:
    """`embank worker`: ROS mode with --rosbridge, HTTP mode with --service."""
    import logging as _logging
    import signal

    _logging.basicConfig(
        level=_logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    ground = None
    if getattr(args, "ground", None):
        from embank.terrain.io import read_map

        ground = read_map(args.ground)
    machine = SimExcavator(ground=ground, seed=args.seed, policy=args.policy)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if args.service:
        from embank.worker.http import HttpWorker

        http_worker = HttpWorker(
            args.service,
            token=args.token,
            site=args.site,
            machine=machine,
            publish_hz=args.publish_hz,
            max_cycles=args.max_cycles,
            machine_name=getattr(args, "machine", None),
        )
        try:
            return http_worker.run(stop)
        except KeyboardInterrupt:
            return 130
    client = RosClient(args.rosbridge, ros_version=args.ros_version).start()
    topics = worker_topics(args)
    worker = RosWorker(
        client,
        machine,
        desired_topic=topics["desired"],
        path_topic=topics["path"],
        excavator_topic=topics["excavator"],
        progress_topic=topics["progress"],
        pose_topic=topics["pose"],
        publish_hz=args.publish_hz,
        max_cycles=args.max_cycles,
    ).start()
    try:
        return worker.run(stop)
    except KeyboardInterrupt:
        return 130
    finally:
        client.stop()
