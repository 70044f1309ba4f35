"""The service's ROS link: desired maps out, the excavator's current maps back (Fig. 2).

Inside the HTTP service (created by ``create_app`` when ``settings.rosbridge_url`` is set):

* every new revision's desired map goes out latched on ``desired_topic`` as a GridMap with
  layers ``desired_elevation`` (+ ``part`` when given), whole or tiled (bridge/tiles.py), and
  its design line as nav_msgs/Path on ``path_topic``, with the same header stamp;
* the excavator's map on ``excavator_topic`` comes in throttled (``throttle_ms``, newest
  kept) and each one is handed to ``submit_survey(map)``, which stores it as a survey with
  source "excavator" (so it triggers a re-balance like any upload);
* with ``pose_topic`` and ``submit_pose`` given (a machine's link), each
  geometry_msgs/PoseStamped the machine publishes there (bridge/pose.py, in the maps' frame)
  is handed to ``submit_pose(pose)``, which stores it as the machine's pose;
* rosbridge going away loses nothing: ``publish_revision`` queues the revision and wakes a
  publisher thread, which publishes the queue in order as soon as the link is up, and the
  newest again after every reconnect (a restarted rosbridge has lost its latched messages).
  Revisions are keyed by (design, number): a newer number of one design never hides
  another design's revision.
* maps, paths and poses go out in the link's RosFrame (bridge/frames.py: local coordinates
  under ``frame_id`` by default) and the transform from the CRS frame to it goes out latched
  on ``/tf_static`` with every revision and after every connect; a map or pose that comes
  back in another frame is refused (``wrong_frame``), the others are moved back into site
  coordinates;
* every map, tile manifest, tile and pose that comes in is checked first against the link's
  ``MachineLimits`` (bridge/checks.py: frame, layout, resolution, position, window, size,
  tiles), before it is decoded; a refused one is counted in the link's ``RefusalTally`` by
  reason, named in ``last_error``, counts as neither ``received`` nor ``poses``, and makes
  ``ok`` false until a message that passes arrives (a map the service refuses to store,
  reason ``survey``, and a pose coalesced away, ``pose_rate``, are counted but leave ``ok``);
* a revision counts as published only when rosbridge accepted it: no refusal of an op on
  our topics (bridge/ros_client.py reads them) within ``SETTLE_S`` of sending; a refusal
  makes ``status().ok`` false with rosbridge's own words in ``last_error`` until a
  later revision goes through.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from embank.bridge.checks import MachineLimits, RefusalTally
from embank.bridge.errors import InputRefused, PoseError
from embank.bridge.frames import (
    TF_STATIC_TOPIC,
    TF_TYPE,
    RosFrame,
    StaticTransforms,
    tf_message,
)
from embank.bridge.gridmap import DEFAULT_FRAME_ID, stamp_ns_of
from embank.bridge.path import PATH_TYPE, path_msg
from embank.bridge.pose import POSE_TYPE, pose_from_msg
from embank.bridge.ros_client import Refusal, RosClient
from embank.bridge.tiles import DEFAULT_MAX_MESSAGE_BYTES, ReceivedMap
from embank.fabrication.machine import Pose2
from embank.terrain.elevation_map import ElevationMap

LOGGER = logging.getLogger("embank.bridge.service_link")
# roslibpy re-advertises about 1 s after a reconnect; publishing a little later keeps the
# order advertise -> publish even for a bridge stricter than ours.
REPUBLISH_DELAY_S = 0.3
# rosbridge acknowledges nothing; a publish with no refusal this long after it is accepted
# (a refusal reaches us through /rosout_agg in well under 0.2 s on a loopback graph).
SETTLE_S = 0.6
LAYERS = ("desired_elevation", "part", "elevation", "error")
MAX_QUEUED = 32
# refusals that say nothing of the machine's messages' form: they leave the link ok
SOFT_REASONS = frozenset({"survey", "pose_rate"})
# publish only once rosbridge's log reaches us (RosClient.log_live), or this long after a
# connect for a server whose log we cannot read
LOG_WAIT_S = 3.0


def check_layers(layers: Iterable[str]) -> tuple[str, ...]:
    """The layer names to send, validated: a non-empty subset of LAYERS with desired_elevation."""
    names = tuple(layers)
    unknown = [n for n in names if n not in LAYERS]
    if unknown or "desired_elevation" not in names or len(set(names)) != len(names):
        raise ValueError(
            f"layers must be distinct names from {list(LAYERS)} including 'desired_elevation', "
            f"got {list(names)}"
        )
    return names


@dataclass(frozen=True)
class LinkStatus:
    """One link's state for /readyz: up and unrefused (``ok``), its errors and counters."""

    ok: bool  # connected, and rosbridge refused nothing since the last accepted revision
    connected: bool
    url: str
    last_error: str | None  # rosbridge's own words for a refusal, else ours, else the client's
    refused: int
    superseded: int  # queued revisions dropped while rosbridge was away (newest kept)
    published: int  # revisions rosbridge accepted
    received: int  # excavator maps handed to submit_survey
    poses: int
    site: str
    latest_revision: int | None  # the newest revision queued or sent
    published_revision: int | None
    reconnects: int
    wrong_frame: int = 0  # maps and poses refused for coming in another frame than frame_id
    frame_id: str = DEFAULT_FRAME_ID  # the frame of what the link sends and takes
    # the machine's messages refused, by reason (bridge/checks.py), and the last one
    input_refused: dict[str, int] = field(default_factory=dict)
    last_input_refusal: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        """The JSON form /readyz shows."""
        return asdict(self)


@dataclass(frozen=True, eq=False)
class _Revision:
    desired: ElevationMap
    design_line_xy: np.ndarray
    revision: int
    part: np.ndarray | None
    current: ElevationMap | None = None
    design_id: int | None = None


class ServiceRosLink:
    """Publishes desired maps and collects excavator maps over one rosbridge connection."""

    def __init__(
        self,
        url: str,
        *,
        site: str,
        submit_survey: Callable[[ElevationMap], object],
        desired_topic: str = "/design/desired_elevation_map",
        path_topic: str = "/design/path",
        excavator_topic: str = "/excavator/elevation_map",
        pose_topic: str | None = None,
        submit_pose: Callable[[Pose2], object] | None = None,
        throttle_ms: int = 1000,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        ros_version: int = 1,
        decimals: int | None = None,
        layers: Iterable[str] = LAYERS,
        initial_delay_s: float = 0.5,
        max_delay_s: float = 5.0,
        frame: RosFrame | None = None,
        crs: str | None = None,
        transforms: StaticTransforms | None = None,
        limits_of: Callable[[RosFrame], MachineLimits] | None = None,
        refusals: RefusalTally | None = None,
    ) -> None:
        if not callable(submit_survey):
            raise ValueError("submit_survey must be callable")
        if (pose_topic is None) != (submit_pose is None):
            raise ValueError("give pose_topic and submit_pose together, or neither")
        if throttle_ms < 0:
            raise ValueError(f"throttle_ms must be >= 0, got {throttle_ms!r}")
        self.site = site
        self.submit_survey = submit_survey
        self.desired_topic, self.path_topic, self.excavator_topic = (
            desired_topic,
            path_topic,
            excavator_topic,
        )
        self.pose_topic, self.submit_pose = pose_topic, submit_pose
        self.throttle_ms = throttle_ms
        self.max_message_bytes = max_message_bytes
        self.decimals = decimals
        self.layers = check_layers(layers)
        self.frame = RosFrame() if frame is None else frame
        self.crs = crs  # the site's: maps that come back are placed in it
        self.transforms = StaticTransforms() if transforms is None else transforms
        self.transforms.add(self.frame)
        self.client = RosClient(
            url, ros_version=ros_version, initial_delay_s=initial_delay_s, max_delay_s=max_delay_s
        )
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._queue: list[_Revision] = []  # revisions not yet sent, oldest first
        self._latest: _Revision | None = None  # the newest revision sent (re-sent on reconnect)
        self._newest: dict[int | None, int] = {}  # design -> newest revision number queued
        self._sent_on: int | None = None  # connection number _latest was last sent on
        self._connected_at = 0.0
        self._unsettled: list[tuple[_Revision, float, float]] = []  # (rev, started, sent)
        self._refusal: Refusal | None = None  # the last refusal not yet followed by a success
        self._thread: threading.Thread | None = None
        self.published = 0
        self.published_revision: int | None = None
        self.published_design: int | None = None
        self.received = 0
        self._pose_stamp_ns = 0  # the stamp of the last pose taken (a latched one comes again)
        self.poses = 0
        self.wrong_frame = 0
        # what the machine may send in the link's frame as it is now; by default its frame id
        self.limits_of = limits_of or (lambda frame: MachineLimits(frame_id=frame.frame_id))
        self.refusals = RefusalTally() if refusals is None else refusals
        self._input_refusal: str | None = None  # why the last map or pose in was refused
        self.refused = 0
        self.superseded = 0
        self.last_error: str | None = None

    # --- lifecycle ----------------------------------------------------------------------
    def start(self) -> ServiceRosLink:
        self.client.on_connect(self._on_connect)
        self.client.on_refusal(self._on_refusal)
        self.client.start()
        self.client.subscribe_map(
            self.excavator_topic,
            self._on_excavator_map,
            throttle_ms=self.throttle_ms,
            limits=self.limits,
            on_refused=self._refuse,
        )
        if self.pose_topic is not None:
            pose_type = POSE_TYPE[self.client.ros_version]
            self.client.subscribe(self.pose_topic, pose_type, self._on_pose)
        self._thread = threading.Thread(target=self._run, name="ros-link-publisher", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stopping.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(10)
        self.client.stop()

    def status(self) -> LinkStatus:
        """State for /readyz."""
        with self._lock:
            newest = self._queue[-1] if self._queue else self._latest
            latest = newest.revision if newest else None
            refusal = self._refusal
        client = self.client.status()
        error = (
            f"rosbridge refused {refusal.op} on {refusal.topic}: {refusal.message}"
            if refusal
            else None
        )
        input_refusal = self._input_refusal
        refusals = self.refusals.snapshot()
        return LinkStatus(
            ok=client.connected and refusal is None and input_refusal is None,
            connected=client.connected,
            url=client.url,
            last_error=error or input_refusal or self.last_error or client.last_error,
            refused=self.refused,
            superseded=self.superseded,
            published=self.published,
            received=self.received,
            poses=self.poses,
            wrong_frame=self.wrong_frame,
            frame_id=self.frame.frame_id,
            input_refused=dict(refusals.counts),
            last_input_refusal=None if refusals.last is None else refusals.last.as_dict(),
            site=self.site,
            latest_revision=latest,
            published_revision=self.published_revision,
            reconnects=max(0, client.connects - 1),
        )

    # --- desired maps out ---------------------------------------------------------------
    def publish_revision(
        self,
        desired: ElevationMap,
        design_line_xy: ArrayLike,
        *,
        revision: int,
        part: ArrayLike | None = None,
        current: ElevationMap | None = None,
        design_id: int | None = None,
    ) -> None:
        """Queue a revision to publish (thread-safe, returns at once), in order per design.

        A revision number not newer than one already queued for the same design is ignored.
        ``current`` (optional: the survey the revision was computed on) goes out as the
        ``elevation`` layer with the normal ``error`` beside it; a simulated worker starts
        its site from it.
        """
        line = np.asarray(design_line_xy, dtype=np.float64).reshape(-1, 2)
        if part is not None and np.shape(part) != desired.frame.shape:
            raise ValueError(
                f"part has shape {np.shape(part)}, the desired map {desired.frame.shape}"
            )
        if current is not None and not current.frame.same_grid(desired.frame):
            raise ValueError("current must lie on the desired map's grid")
        part = None if part is None else np.asarray(part)
        with self._lock:
            if self._newest.get(design_id, -1) >= revision:
                return
            self._newest[design_id] = int(revision)
            self._queue.append(_Revision(desired, line, int(revision), part, current, design_id))
            if len(self._queue) > MAX_QUEUED:  # rosbridge away for long: keep the newest
                del self._queue[0]
                self.superseded += 1
        self._wake.set()

    def set_frame(self, frame: RosFrame, crs: str | None) -> None:
        """Move the link to the site's frame as it is now (the site was created, or its local
        origin changed): /tf_static and the newest revision go out again, in it (nothing
        when the frame is the link's already)."""
        if (frame, crs) == (self.frame, self.crs):
            return
        self.frame, self.crs = frame, crs
        self.transforms.add(frame)
        with self._lock:
            self._sent_on = None  # the newest revision is re-sent (and /tf_static with it)
        if self.client.connected:
            self.publish_transforms()
        self._wake.set()

    def _on_refusal(self, refusal: Refusal) -> None:
        with self._lock:
            self._refusal = refusal
            self.refused += 1

    def publish_transforms(self) -> bool:
        """The service's CRS -> machine frame transforms, latched on /tf_static."""
        version = self.client.ros_version
        msg = tf_message(
            self.transforms.frames(), ros_version=version, stamp_ns=self.client.next_stamp_ns()
        )
        return self.client.publish(TF_STATIC_TOPIC, TF_TYPE[version], msg, latch=True)

    def _on_connect(self) -> None:
        self._connected_at = time.monotonic()
        self.publish_transforms()
        timer = threading.Timer(REPUBLISH_DELAY_S, self._wake.set)
        timer.daemon = True
        timer.start()

        def wake_when_the_log_is_live() -> None:
            self.client.log_live.wait(LOG_WAIT_S)
            self._wake.set()

        threading.Thread(target=wake_when_the_log_is_live, daemon=True).start()

    def _run(self) -> None:
        while not self._stopping.is_set():
            self._wake.wait(SETTLE_S / 2 if self._unsettled else 1.0)
            self._wake.clear()
            if self._stopping.is_set():
                return
            self._settle()
            connection = self.client.connects
            if connection <= self.client.disconnects:
                continue  # the link is not up yet, or its "ready" is not counted yet
            if (
                not self.client.log_live.is_set()
                and time.monotonic() - self._connected_at < LOG_WAIT_S
            ):
                continue  # a refusal now would go unseen: wait (bounded) for the log channel
            with self._lock:
                if self._queue:
                    rev, queued = self._queue[0], True
                elif self._latest is not None and self._sent_on != connection:
                    rev, queued = self._latest, False
                else:
                    continue
            if not self.client.connected:
                continue
            try:
                sent_at = time.monotonic()
                if self._publish(rev):
                    with self._lock:
                        if queued and self._queue and self._queue[0] is rev:
                            del self._queue[0]
                        self._latest, self._sent_on = rev, connection
                        self._unsettled.append((rev, sent_at, time.monotonic()))
                    self._wake.set()  # the next queued revision, if any
            except Exception as exc:  # keep the thread alive; the next wake retries
                self.last_error = f"publishing revision {rev.revision}: {exc}"
                LOGGER.exception("publishing revision %d failed", rev.revision)

    def _settle(self) -> None:
        """Count as published what rosbridge did not refuse within SETTLE_S of sending.

        The window opens when the last frame was handed to the connection; a refusal counts
        against the revision from the moment its encoding started.
        """
        now = time.monotonic()
        with self._lock:
            while self._unsettled and now - self._unsettled[0][2] >= SETTLE_S:
                rev, started_at, _ = self._unsettled.pop(0)
                if self._refusal is not None and self._refusal.at_s >= started_at:
                    continue
                self._refusal = None
                self.published += 1
                self.published_revision = rev.revision
                self.published_design = rev.design_id
                LOGGER.info("revision %d accepted on %s", rev.revision, self.desired_topic)

    def _publish(self, rev: _Revision) -> bool:
        layers = {"desired_elevation": rev.desired}
        if rev.part is not None and "part" in self.layers:
            layers["part"] = rev.desired.with_z(rev.part.astype(np.float32))
        if rev.current is not None and "elevation" in self.layers:
            layers["elevation"] = rev.current
        if rev.current is not None and "error" in self.layers:
            from embank.terrain.metrics import normal_error_m

            layers["error"] = rev.desired.with_z(normal_error_m(rev.current, rev.desired))
        self.publish_transforms()
        stamp_ns = self.client.next_stamp_ns()
        ok = self.client.publish_map(
            self.desired_topic,
            {name: self.frame.map_out(m) for name, m in layers.items()},
            revision=rev.revision,
            stamp_ns=stamp_ns,
            max_message_bytes=self.max_message_bytes,
            decimals=self.decimals,
            frame_id=self.frame.frame_id,
        )
        if ok and len(rev.design_line_xy):
            z_m = rev.desired.sample_bilinear(rev.design_line_xy[:, 0], rev.design_line_xy[:, 1])
            msg = path_msg(
                self.frame.xy_out(rev.design_line_xy),
                ros_version=self.client.ros_version,
                frame_id=self.frame.frame_id,
                stamp_ns=stamp_ns,
                z_m=z_m - self.frame.offset_m[2],
            )
            ok = self.client.publish(
                self.path_topic, PATH_TYPE[self.client.ros_version], msg, latch=True
            )
        if ok:
            LOGGER.info("sent revision %d on %s", rev.revision, self.desired_topic)
        return ok

    # --- excavator maps in --------------------------------------------------------------
    def limits(self) -> MachineLimits:
        """What the machine may send now (bridge/checks.py), in the link's current frame."""
        return self.limits_of(self.frame)

    def _refuse(self, exc: InputRefused) -> None:
        """Count a refused message by reason; one of a bad form makes the link not ok."""
        self.refusals.add(exc)
        with self._lock:
            if exc.reason == "frame":
                self.wrong_frame += 1
            if exc.reason not in SOFT_REASONS:
                self._input_refusal = f"refused ({exc.reason}): {exc}"
        LOGGER.warning("%s: refused (%s): %s", self.site, exc.reason, exc)

    def _passed(self) -> None:
        with self._lock:
            self._input_refusal = None

    def _on_excavator_map(self, received: ReceivedMap) -> None:
        """Store a map that passed its checks (RosClient.subscribe_map made them)."""
        layers = received.maps.layers
        name = "elevation" if "elevation" in layers else next(iter(layers))
        try:  # made before decoding too; a map assembled from tiles carries the last one's
            self.limits().check_frame_id(received.maps.frame_id, f"a map on {self.excavator_topic}")
        except InputRefused as exc:
            self._refuse(exc)
            return
        self._passed()
        try:
            elevation = received.maps.map(name)
            crs = self.crs or elevation.frame.crs  # a link without a site CRS keeps the map's
            self.submit_survey(self.frame.map_in(elevation, crs=crs))
        except InputRefused as exc:  # the service refused to store it (reason "survey")
            self.last_error = f"storing an excavator map: {exc}"
            self._refuse(exc)
            return
        except Exception as exc:  # report, keep the link up
            self.last_error = f"storing an excavator map: {exc}"
            LOGGER.exception("submit_survey failed")
            return
        self.received += 1

    # --- the machine's pose in ------------------------------------------------------------
    def _pose_of(self, msg: dict[str, Any]) -> Pose2:
        """The pose of a PoseStamped that passes the checks, in site coordinates."""
        what = f"a pose on {self.pose_topic}"
        limits = self.limits()
        header = msg.get("header")
        limits.check_frame_id(header.get("frame_id", "") if isinstance(header, dict) else "", what)
        try:
            pose = pose_from_msg(msg, frame_id=self.frame.frame_id)
        except PoseError as exc:
            raise InputRefused("position", f"{what}: {exc}") from None
        limits.check_pose(pose, what)
        return self.frame.pose_in(pose)

    def _on_pose(self, msg: dict[str, Any]) -> None:
        if self.submit_pose is None:
            return
        try:
            pose = self._pose_of(msg)
        except InputRefused as exc:
            self._refuse(exc)
            return
        self._passed()
        header = msg.get("header")
        stamp_ns = stamp_ns_of(header) if isinstance(header, dict) else 0
        if stamp_ns and stamp_ns == self._pose_stamp_ns:
            return  # the latched pose again, at a new subscription: stored already
        self._pose_stamp_ns = stamp_ns
        try:
            self.submit_pose(pose)
        except InputRefused as exc:
            self._refuse(exc)
            return
        except Exception as exc:  # report, keep the link up
            self.last_error = f"storing a pose from {self.pose_topic}: {exc}"
            LOGGER.exception("submit_pose failed")
            return
        self.poses += 1
