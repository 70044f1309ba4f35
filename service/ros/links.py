"""The service's side of the ROS link: revisions out to rosbridge, excavator maps in as surveys.

``start_link(ctx)`` builds the ServiceRosLink from the settings (``--rosbridge``,
``--ros-version``, ``--ros-max-message-bytes``, ``--ros-layers``, ``--ros-decimals``) and
registers its counters with /metrics. Each link checks what its machine sends against
``machine_limits`` (bridge/checks.py: the site's grid, the excavator role's max_cells) and
counts refusals in the machine's tally (service/ros/machine_input.py). Every map that passes
goes through one function, ``survey_submitter``'s ``submit``, so the revision pipeline can
take it over in one place; every pose through ``pose_submitter``'s, which stores it through
the machine's pose gate with ``machines.store_pose``, as ``POST .../machines/{name}/poses``
does.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from sqlalchemy import select

from embank.service.errors import MapRejected
from embank.service.ingest.maps_in import place_on_site
from embank.service.pipeline.revisions import SurveyIntake
from embank.service.ros.machines import MachineLinkStatus, RosContext, publish_result
from embank.service.storage import models, store

if TYPE_CHECKING:
    from prometheus_client.metrics_core import Metric

    from embank.bridge.checks import MachineLimits
    from embank.bridge.frames import Coordinates, RosFrame, StaticTransforms
    from embank.bridge.service_link import LinkStatus, ServiceRosLink
    from embank.design.result import RevisionResult
    from embank.fabrication.machine import Pose2
    from embank.service.settings import Settings
    from embank.terrain.elevation_map import ElevationMap
    from embank.terrain.frame import MapFrame

log = logging.getLogger("embank.service.ros.links")
# on_revision's callback: (site name, number, RevisionResult, current state, design id)
RevisionPublisher = Callable[[str, int, "RevisionResult", "ElevationMap", "int | None"], None]


@dataclass(frozen=True)
class RosStatus:
    """The ROS side for /readyz: the ``--ros-site`` link's status (None without one) and
    every machine link's; ok and connected only when every link is."""

    site: LinkStatus | None
    machines: Mapping[str, MachineLinkStatus]

    @property
    def links(self) -> list[LinkStatus]:
        """Every link's status, the site link's first."""
        site = [] if self.site is None else [self.site]
        return site + [m.link for m in self.machines.values()]

    @property
    def ok(self) -> bool:
        return all(link.ok for link in self.links)

    @property
    def connected(self) -> bool:
        return all(link.connected for link in self.links)

    @property
    def last_error(self) -> str | None:
        """The site link's error, else that of the first machine link that is not ok."""
        if self.site is not None and self.site.last_error:
            return self.site.last_error
        problems = [f"{n}: {m.link.last_error}" for n, m in self.machines.items() if not m.link.ok]
        return problems[0] if problems else None

    def as_dict(self) -> dict[str, Any]:
        """The JSON form of /readyz's ``ros`` check: the site link's fields (when there is
        one), the overall ok, connected and last_error, and each machine's under "machines"."""
        return {
            **(self.site.as_dict() if self.site is not None else {}),
            "ok": self.ok,
            "connected": self.connected,
            "last_error": self.last_error,
            "machines": {name: m.as_dict() for name, m in self.machines.items()},
        }


def ros_layers(settings: Settings) -> tuple[str, ...]:
    return tuple(n.strip() for n in settings.ros_layers.split(",") if n.strip())


def check_ros_settings(settings: Settings) -> str | None:
    """Why the ROS settings cannot work (the problem for StartupError), or None."""
    from embank.bridge.service_link import check_layers

    try:
        check_layers(ros_layers(settings))
    except ValueError as exc:
        return f"ros_layers (--ros-layers / EMBANK_ROS_LAYERS): {exc}"
    return None


def _link(
    ctx: RosContext,
    *,
    site: str,
    ros_version: int,
    machine_id: int | None = None,
    frame: RosFrame | None = None,
    crs: str | None = None,
    transforms: StaticTransforms | None = None,
    **topics: Any,
) -> ServiceRosLink:
    from embank.bridge.service_link import ServiceRosLink

    settings = ctx.settings
    if settings.rosbridge_url is None:
        raise ValueError("a ROS link needs settings.rosbridge_url")
    if machine_id is not None:
        topics["submit_pose"] = pose_submitter(ctx, machine_id, site)
    return ServiceRosLink(
        settings.rosbridge_url,
        site=site,
        submit_survey=survey_submitter(ctx, site, machine_id=machine_id),
        limits_of=machine_limits(ctx, site),
        refusals=ctx.machine_input.tally(
            f"site:{site}" if machine_id is None else machine_id, site
        ),
        ros_version=ros_version,
        max_message_bytes=settings.ros_max_message_bytes,
        layers=ros_layers(settings),
        decimals=settings.ros_decimals,
        frame=frame,
        crs=crs,
        transforms=transforms,
        **topics,
    ).start()


def machine_limits(ctx: RosContext, site_name: str) -> Callable[[RosFrame], MachineLimits]:
    """What a machine of site_name may send in a frame (bridge/checks.py): the site's grid
    (read once it exists; a site's grid never changes) and the excavator role's max_cells."""
    from embank.bridge.checks import MachineLimits

    settings = ctx.settings
    max_cells = int(settings.role_max_cells.get("excavator", settings.max_cells))
    grid: list[MapFrame] = []

    def limits_of(frame: RosFrame) -> MachineLimits:
        if not grid:
            with ctx.db.read() as session:
                row = session.execute(
                    select(models.Site).where(models.Site.name == site_name)
                ).scalar_one_or_none()
                if row is not None:
                    grid.append(store.site_frame(row))
        return MachineLimits.of_site(
            grid[0] if grid else None,
            frame_id=frame.frame_id,
            offset_m=frame.offset_m,
            max_cells=max_cells,
        )

    return limits_of


def site_ros_frame(
    ctx: RosContext, site_name: str, machine: models.Machine | None = None
) -> tuple[RosFrame | None, str | None]:
    """(the frame of the machine on the site, or of the site link; the site's CRS); (None,
    None) for a site not created yet (its link then speaks site coordinates in ``map``)."""
    from embank.bridge.frames import ros_frame

    with ctx.db.read() as session:
        row = session.execute(
            select(models.Site).where(models.Site.name == site_name)
        ).scalar_one_or_none()
        if row is None:
            return None, None
        frame, origin = store.site_frame(row), store.site_local_origin_m(row)
    if machine is None:
        return ros_frame(frame, origin_m=origin), frame.crs
    coordinates: Coordinates = "crs" if machine.coordinates == "crs" else "local"
    return ros_frame(
        frame, frame_id=machine.frame_id, coordinates=coordinates, origin_m=origin
    ), frame.crs


class RosLinks:
    """The service's ROS side: the site link (``--ros-site``, standard topics) and one link
    per machine (service/ros/machines.py); /readyz reads ``status()``."""

    def __init__(self, ctx: RosContext) -> None:
        from embank.bridge.frames import StaticTransforms
        from embank.service.ros.machines import MachineLinks, topics_of

        settings = ctx.settings
        self.ctx = ctx
        # what this service publishes on /tf_static, shared by its links
        self.transforms = StaticTransforms()
        self.site_link: ServiceRosLink | None = None
        self._site_publish: RevisionPublisher | None = None
        if settings.rosbridge_site:  # a site not created yet gets its frame in refresh_site
            frame, crs = site_ros_frame(ctx, settings.rosbridge_site)
            self.site_link = _link(
                ctx,
                site=settings.rosbridge_site,
                ros_version=settings.ros_version,
                frame=frame,
                crs=crs,
                transforms=self.transforms,
            )
            self._site_publish = revision_publisher(self.site_link, settings.rosbridge_site)

        def machine_link(machine: models.Machine, site_name: str) -> ServiceRosLink:
            topics = topics_of(machine.ros_namespace)
            frame, crs = site_ros_frame(ctx, site_name, machine)
            return _link(
                ctx,
                site=site_name,
                ros_version=machine.ros_version,
                machine_id=machine.id,
                frame=frame,
                crs=crs,
                transforms=self.transforms,
                desired_topic=topics["desired"],
                path_topic=topics["path"],
                excavator_topic=topics["excavator"],
                pose_topic=topics["pose"],
            )

        self.machines = MachineLinks(ctx, machine_link).start()

    def on_revision(
        self,
        site: str,
        number: int,
        result: RevisionResult,
        current: ElevationMap,
        design: int | None = None,
    ) -> None:
        self.refresh_site(site)  # created or moved by another process sharing the database
        if self._site_publish is not None:
            self._site_publish(site, number, result, current, design)
        self.machines.on_revision(site, number, result, current, design)

    def refresh_site(self, site: str) -> None:
        """Give the site's links its frames as stored now (the site was created, or its local
        origin changed): each link whose frame moved re-publishes /tf_static and its newest
        revision in it."""
        link = self.site_link
        if link is not None and link.site == site:
            frame, crs = site_ros_frame(self.ctx, site)
            if frame is not None:
                link.set_frame(frame, crs)
        for machine_id, (_, _, machine_link) in list(self.machines.links.items()):
            if machine_link.site != site:
                continue
            with self.ctx.db.read() as session:
                machine = session.get(models.Machine, machine_id)
            if machine is not None:
                frame, crs = site_ros_frame(self.ctx, site, machine)
                if frame is not None:
                    machine_link.set_frame(frame, crs)

    def statuses(self) -> list[LinkStatus]:
        """Every link's status: the site link's first, then each machine's."""
        return self.status().links

    def status(self) -> RosStatus:
        return RosStatus(
            self.site_link.status() if self.site_link else None, self.machines.statuses()
        )

    def stop(self) -> None:
        self.machines.stop()
        if self.site_link is not None:
            self.site_link.stop()


def start_link(ctx: RosContext) -> RosLinks:
    """The started ROS links of the settings, their counters on /metrics."""
    links = RosLinks(ctx)
    ctx.metrics.registry.register(RosCollector(links.statuses))
    return links


class RosCollector:
    """Prometheus collector of the ROS links' counters (read from their status at scrape)."""

    COUNTERS = (
        ("published", "revisions rosbridge accepted (no refusal within the settle time)"),
        ("refused", "ops on our topics that rosbridge refused (its status or log)"),
        ("received", "excavator maps stored as surveys"),
        ("poses", "machine poses that passed their checks (stored, or coalesced over the rate)"),
        ("superseded", "queued revisions dropped while rosbridge was away (newest kept)"),
    )

    def __init__(self, statuses: Callable[[], list[LinkStatus]]) -> None:
        self.statuses = statuses

    def collect(self) -> Iterator[Metric]:
        from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

        statuses = self.statuses()
        for key, doc in self.COUNTERS:
            family = CounterMetricFamily(f"embank_ros_{key}", doc, labels=["site"])
            for status in statuses:
                family.add_metric([status.site], float(getattr(status, key)))
            yield family
        up = GaugeMetricFamily(
            "embank_ros_ok", "1 when the ROS link is up and unrefused", labels=["site"]
        )
        for status in statuses:
            up.add_metric([status.site], 1.0 if status.ok else 0.0)
        yield up


def survey_submitter(
    ctx: RosContext, site_name: str, *, machine_id: int | None = None
) -> Callable[[ElevationMap], None]:
    """A thread-safe callable that stores a map as an "excavator" survey of site_name
    (recording machine_id as the machine that sent it, when given); a map the service refuses
    (MapRejected: implausible, not placeable) raises InputRefused "survey", which the link
    counts and names in its last_error (/readyz, the machine's status)."""
    from embank.bridge.errors import InputRefused

    def submit(elevation: ElevationMap) -> None:
        with ctx.db.read() as session:
            site = store.get_site(session, site_name)
        try:
            on_site, reprojected_from = place_on_site(elevation, store.site_frame(site))
            intake = SurveyIntake(
                source="excavator",
                input_format="ros",
                taken_at=datetime.now(UTC),
                reprojected_from=reprojected_from,
                machine_id=machine_id,
            )
            ctx.pipeline.accept_survey(site_name, on_site, intake)
        except MapRejected as exc:  # an implausible one is a survey_failed event already
            log.warning("a map from ROS on site %s was refused: %s", site_name, exc.detail)
            raise InputRefused("survey", exc.detail) from None

    return submit


def pose_submitter(ctx: RosContext, machine_id: int, site_name: str) -> Callable[[Pose2], None]:
    """A thread-safe callable that stores a Pose2 as the pose of machine machine_id, through
    the machine's pose gate (machine_pose_hz, the newest kept); a pose the service refuses
    raises InputRefused (off the site: "off_site"; out of PoseCreate's bounds: "position")."""
    from pydantic import ValidationError

    from embank.bridge.errors import InputRefused
    from embank.schemas.machines import PoseCreate
    from embank.service.errors import Unprocessable
    from embank.service.ros import machines

    def store_pose(body: PoseCreate) -> None:
        try:
            machines.store_pose(ctx.db, machine_id, body)
        except Unprocessable as exc:
            raise InputRefused("off_site", exc.detail) from None

    def submit(pose: Pose2) -> None:
        try:
            body = PoseCreate(x_m=pose.x_m, y_m=pose.y_m, heading_rad=pose.heading_rad)
        except ValidationError as exc:
            raise InputRefused("position", f"the pose is out of bounds: {exc}") from None
        ctx.machine_input.gate(machine_id, site_name).offer(body, store_pose)

    return submit


def revision_publisher(
    link: ServiceRosLink, site_name: str, *, design_id: int | None = None
) -> RevisionPublisher:
    """on_revision callback: hands each new revision of site_name (of design_id when given) to
    the ROS link (non-blocking); revisions are keyed by (design, number)."""

    def publish(
        site: str,
        number: int,
        result: RevisionResult,
        current: ElevationMap,
        design: int | None = None,
    ) -> None:
        if site != site_name or (design_id is not None and design != design_id):
            return
        publish_result(link, number, result, current, design)

    return publish
