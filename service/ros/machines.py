"""A site's machines: storage, and one ROS link per machine under its namespace.

Each machine gets ``<ns>/design/desired_elevation_map``, ``<ns>/design/path``,
``<ns>/excavator/elevation_map`` and ``<ns>/excavator/pose`` in its own ROS version
(bridge/topics.py); only revisions of its assigned design go to it (keyed by (design,
number), in order), each map it sends is stored as an "excavator" survey of the site with a
``machine_surveys`` row naming the machine, and each pose it sends as its pose
(``record_pose``, as ``POST .../poses`` does).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from embank.bridge.checks import SITE_MARGIN_M as POSE_MARGIN_M
from embank.bridge.checks import Refusals
from embank.bridge.topics import topics_of
from embank.schemas.machines import (
    DrivingPathPublic,
    InputRefusal,
    MachineCreate,
    MachineInput,
    MachinePublic,
    PoseCreate,
    PosePublic,
)
from embank.service.errors import Conflict, NotFound, Unprocessable
from embank.service.storage import models, store
from embank.service.storage.event_payloads import PoseEvent
from embank.service.storage.events import add_event, lock_site

if TYPE_CHECKING:
    from embank.bridge.service_link import LinkStatus, ServiceRosLink
    from embank.design.result import RevisionResult
    from embank.service.metrics import Metrics
    from embank.service.pipeline.revisions import RevisionPipeline
    from embank.service.ros.machine_input import MachineInputs
    from embank.service.settings import Settings
    from embank.service.storage.db import Database
    from embank.terrain.elevation_map import ElevationMap

log = logging.getLogger("embank.service.ros.machines")
# the ROS versions a machine row may hold (MachineCreate admits only these)
ROS_VERSIONS: dict[int, Literal[1, 2]] = {1: 1, 2: 2}


class RosContext(Protocol):
    """What the ROS side uses of the service's Context (service/http/context.py, which
    imports the ROS side and so cannot be imported back)."""

    @property
    def settings(self) -> Settings: ...
    @property
    def db(self) -> Database: ...
    @property
    def pipeline(self) -> RevisionPipeline: ...
    @property
    def metrics(self) -> Metrics: ...
    @property
    def machine_input(self) -> MachineInputs: ...


@dataclass(frozen=True)
class MachineLinkStatus:
    """A machine link's status and the design the machine builds."""

    link: LinkStatus
    design_id: int

    def as_dict(self) -> dict[str, Any]:
        """The JSON form under /readyz's ``ros.machines``: the link's fields and design_id."""
        return {**self.link.as_dict(), "design_id": self.design_id}


def machine_input(refusals: Refusals) -> MachineInput:
    """A tally's snapshot (bridge/checks.py) as the wire's MachineInput."""
    last = refusals.last
    return MachineInput(
        refused=dict(refusals.counts),
        last_refusal=None
        if last is None
        else InputRefusal(reason=last.reason, detail=last.detail, at=last.at),
    )


def machine_public(
    machine: models.Machine, site: models.Site, refusals: Refusals | None = None
) -> MachinePublic:
    """The machine on the wire, with what this process refused of its messages."""
    return MachinePublic(
        id=machine.id,
        site=site.name,
        name=machine.name,
        ros_namespace=machine.ros_namespace,
        ros_version=ROS_VERSIONS[machine.ros_version],
        design_id=machine.design_id,
        frame_id=machine.frame_id,
        coordinates="crs" if machine.coordinates == "crs" else "local",
        topics=topics_of(machine.ros_namespace),
        input=machine_input(refusals or Refusals()),
    )


def add_machine(session: Session, site: models.Site, body: MachineCreate) -> models.Machine:
    """Store a machine; NotFound for a design of another site, Conflict for a taken name."""
    design = store.get_design(session, site, body.design_id)
    taken = session.execute(
        select(models.Machine).where(
            (models.Machine.ros_namespace == body.ros_namespace)
            | ((models.Machine.site_id == site.id) & (models.Machine.name == body.name))
        )
    ).first()
    if taken is not None:
        raise Conflict(
            f"a machine named {body.name!r} or on namespace {body.ros_namespace!r} exists"
        )
    machine = models.Machine(
        site_id=site.id,
        name=body.name,
        ros_namespace=body.ros_namespace,
        ros_version=body.ros_version,
        design_id=design.id,
        frame_id=body.frame_id,
        coordinates=body.coordinates,
    )
    session.add(machine)
    try:
        session.flush()
    except IntegrityError as exc:  # a concurrent create took the name
        raise Conflict(f"a machine named {body.name!r} exists") from exc
    return machine


def list_machines(session: Session, site: models.Site | None = None) -> list[models.Machine]:
    query = select(models.Machine).order_by(models.Machine.id)
    if site is not None:
        query = query.where(models.Machine.site_id == site.id)
    return list(session.execute(query).scalars())


def get_machine(session: Session, site: models.Site, name: str) -> models.Machine:
    machine = session.execute(
        select(models.Machine).where(models.Machine.site_id == site.id, models.Machine.name == name)
    ).scalar_one_or_none()
    if machine is None:
        raise NotFound(f"site {site.name!r} has no machine {name!r}")
    return machine


def machine_survey_ids(session: Session, machine: models.Machine) -> list[int]:
    rows = session.execute(
        select(models.MachineSurvey.survey_id)
        .where(models.MachineSurvey.machine_id == machine.id)
        .order_by(models.MachineSurvey.survey_id)
    )
    return [r[0] for r in rows]


def check_pose_on_site(site: models.Site, body: PoseCreate) -> None:
    """Unprocessable when the position lies more than POSE_MARGIN_M off the site's grid."""
    frame = store.site_frame(site)
    x0, y0 = frame.origin_x_m - POSE_MARGIN_M, frame.origin_y_m - POSE_MARGIN_M
    x1 = frame.origin_x_m + frame.cols * frame.resolution_m + POSE_MARGIN_M
    y1 = frame.origin_y_m + frame.rows * frame.resolution_m + POSE_MARGIN_M
    if not (x0 <= body.x_m <= x1 and y0 <= body.y_m <= y1):
        raise Unprocessable(
            f"pose ({body.x_m}, {body.y_m}) lies more than {POSE_MARGIN_M} m off site "
            f"{site.name!r} (x {x0}..{x1} m, y {y0}..{y1} m): a pose in another frame?"
        )


def record_pose(
    session: Session, site: models.Site, machine: models.Machine, body: PoseCreate
) -> PosePublic:
    """Store a pose the machine reports and publish it as a ``pose`` event of its site.

    Unprocessable when the position lies more than POSE_MARGIN_M off the site's grid.
    """
    check_pose_on_site(site, body)
    heading = math.atan2(math.sin(body.heading_rad), math.cos(body.heading_rad))
    lock_site(session, site.id)
    row = models.MachinePose(machine_id=machine.id, x_m=body.x_m, y_m=body.y_m, heading_rad=heading)
    session.add(row)
    session.flush()
    public = pose_public(row, machine)
    add_event(session, site.id, PoseEvent(public))
    return public


def store_pose(db: Database, machine_id: int, body: PoseCreate) -> PosePublic:
    """record_pose in a transaction of its own (a pose the machine's gate let through)."""
    with db.write() as session:
        machine = session.get_one(models.Machine, machine_id)
        return record_pose(session, session.get_one(models.Site, machine.site_id), machine, body)


def pose_public(row: models.MachinePose, machine: models.Machine) -> PosePublic:
    return PosePublic(
        id=row.id,
        machine=machine.name,
        design_id=machine.design_id,
        x_m=row.x_m,
        y_m=row.y_m,
        heading_rad=row.heading_rad,
        created_at=row.created_at,
    )


def machine_poses(
    session: Session, machine: models.Machine, *, after: int, limit: int
) -> list[PosePublic]:
    """The newest ``limit`` poses of the machine with an id above ``after``, oldest first."""
    rows = session.execute(
        select(models.MachinePose)
        .where(models.MachinePose.machine_id == machine.id, models.MachinePose.id > after)
        .order_by(models.MachinePose.id.desc())
        .limit(limit)
    ).scalars()
    return [pose_public(r, machine) for r in reversed(list(rows))]


def driving_path_public(
    session: Session, site: models.Site, design: models.Design, number: int
) -> DrivingPathPublic:
    """The driving path of revision ``number`` as the simulated machine plans it (its
    default MachineSpec and MissionConfig clearance); Unprocessable when none exists."""
    from embank.fabrication.driving_path import design_driving_path
    from embank.fabrication.errors import DrivingPathError
    from embank.fabrication.machine import MachineSpec
    from embank.fabrication.mission import MissionConfig

    revision = store.get_revision(session, design, number)
    frame = store.site_frame(site)
    spec, clearance_m = MachineSpec(), MissionConfig().clearance_m
    line = np.asarray(revision.design_line, dtype=float).reshape(-1, 2)
    try:
        path = design_driving_path(
            store.desired_map(revision, frame),
            store.part_array(revision, frame),
            line,
            spec,
            clearance_m=clearance_m,
        )
    except DrivingPathError as exc:
        raise Unprocessable(f"revision {number} has no driving path: {exc}") from None
    on_line = path.base_xy_m is not None and np.array_equal(path.base_xy_m, line)
    return DrivingPathPublic(
        design_id=design.id,
        revision=number,
        path_xy_m=path.xy_m.tolist(),
        offset_m=float(path.offset_m or 0.0),
        base="design_line" if on_line else "face_line",
        length_m=path.length_m,
        clearance_m=clearance_m,
        reach_max_m=spec.reach_max_m,
    )


def latest_revision_args(session: Session, machine: models.Machine) -> dict[str, Any] | None:
    """publish_revision keywords of the newest revision of the machine's design, or None."""
    design = session.get(models.Design, machine.design_id)
    if design is None or design.last_number < 1:
        return None
    frame = store.site_frame(session.get_one(models.Site, design.site_id))
    revision = store.get_revision(session, design, design.last_number)
    current = None
    if revision.survey_id is not None:
        current = store.survey_map(session.get_one(models.Survey, revision.survey_id), frame)
    return {
        "desired": store.desired_map(revision, frame),
        "design_line_xy": np.asarray(revision.design_line, dtype=float).reshape(-1, 2),
        "revision": revision.number,
        "part": store.part_array(revision, frame),
        "current": current,
        "design_id": design.id,
    }


class MachineLinks:
    """The ROS links of every machine, created at start and when a machine is added."""

    def __init__(
        self, ctx: RosContext, make_link: Callable[[models.Machine, str], ServiceRosLink]
    ) -> None:
        self.ctx = ctx
        self.make_link = make_link  # (machine row, site name) -> started ServiceRosLink
        self._lock = threading.Lock()
        # machine id -> (name, design, link)
        self.links: dict[int, tuple[str, int, ServiceRosLink]] = {}

    def start(self) -> MachineLinks:
        with self.ctx.db.read() as session:
            rows = [
                (m, session.get_one(models.Site, m.site_id).name) for m in list_machines(session)
            ]
        for machine, site_name in rows:
            self.add(machine, site_name)
        return self

    def add(self, machine: models.Machine, site_name: str) -> None:
        link = self.make_link(machine, site_name)
        with self._lock:
            self.links[machine.id] = (machine.name, machine.design_id, link)
        with self.ctx.db.read() as session:
            args = latest_revision_args(session, session.get_one(models.Machine, machine.id))
        if args is not None:
            link.publish_revision(**args)

    def on_revision(
        self,
        site: str,
        number: int,
        result: RevisionResult,
        current: ElevationMap,
        design: int | None = None,
    ) -> None:
        with self._lock:
            targets = [link for _, d, link in self.links.values() if d == design]
        for link in targets:
            if link.site == site:
                publish_result(link, number, result, current, design)

    def statuses(self) -> dict[str, MachineLinkStatus]:
        """Each machine's link status by machine name."""
        with self._lock:
            items = list(self.links.values())
        return {name: MachineLinkStatus(link.status(), d) for name, d, link in items}

    def stop(self) -> None:
        with self._lock:
            items, self.links = list(self.links.values()), {}
        for _, _, link in items:
            link.stop()


def publish_result(
    link: ServiceRosLink,
    number: int,
    result: RevisionResult,
    current: ElevationMap | None,
    design: int | None,
) -> None:
    """Hand one revision (a RevisionResult and the state it was made on) to a ROS link,
    keyed by (design, number); non-blocking, and a map the link cannot send is logged."""
    try:
        link.publish_revision(
            result.desired,
            result.design_line_xy,
            revision=number,
            part=result.part,
            current=current,
            design_id=design,
        )
    except ValueError as exc:  # bridge.errors: a map the link cannot encode
        log.warning("revision %s of design %s not published over ROS: %s", number, design, exc)
