"""The service's side of the ROS link: revisions out to rosbridge, excavator maps in as surveys.

``start_link(ctx)`` builds the ServiceRosLink from the settings (``--rosbridge``,
``--ros-version``, ``--ros-max-message-bytes``, ``--ros-layers``, ``--ros-decimals``) and
registers its counters with /metrics. Every map that comes back goes through one function,
``survey_submitter``'s ``submit``, so the revision pipeline can take it over in one place;
every pose a machine publishes goes through ``pose_submitter``'s, which stores it with
``machines.record_pose`` as ``POST .../machines/{name}/poses`` does.
"""

from __future__ import annotations

import logging
from datetime import UTC, datetime

from embank.service.errors import SurveyImplausible
from embank.service.ingest.maps_in import place_on_site
from embank.service.ros.machines import publish_result
from embank.service.storage import store

log = logging.getLogger("embank.service.ros.links")


def ros_layers(settings) -> tuple[str, ...]:
    return tuple(n.strip() for n in settings.ros_layers.split(",") if n.strip())


def check_ros_settings(settings) -> str | None:
    """Why the ROS settings cannot work (the problem for StartupError), or None."""
    from embank.bridge.service_link import check_layers

    try:
        check_layers(ros_layers(settings))
    except ValueError as exc:
        return f"ros_layers (--ros-layers / EMBANK_ROS_LAYERS): {exc}"
    return None


def _link(ctx, *, site: str | None, ros_version: int, machine_id: int | None = None, **topics):
    from embank.bridge.service_link import ServiceRosLink

    settings = ctx.settings
    if machine_id is not None:
        topics["submit_pose"] = pose_submitter(ctx, machine_id)
    return ServiceRosLink(
        settings.rosbridge_url,
        site=site,
        submit_survey=survey_submitter(ctx, site, machine_id=machine_id),
        ros_version=ros_version,
        max_message_bytes=settings.ros_max_message_bytes,
        layers=ros_layers(settings),
        decimals=settings.ros_decimals,
        **topics,
    ).start()


class RosLinks:
    """The service's ROS side: the site link (``--ros-site``, standard topics) and one link
    per machine (service/ros/machines.py); /readyz reads ``status()``."""

    def __init__(self, ctx) -> None:
        from embank.service.ros.machines import MachineLinks, topics_of

        settings = ctx.settings
        self.site_link = None
        if settings.rosbridge_site:
            self.site_link = _link(
                ctx, site=settings.rosbridge_site, ros_version=settings.ros_version
            )

        def machine_link(machine, site_name: str):
            topics = topics_of(machine.ros_namespace)
            return _link(
                ctx,
                site=site_name,
                ros_version=machine.ros_version,
                machine_id=machine.id,
                desired_topic=topics["desired"],
                path_topic=topics["path"],
                excavator_topic=topics["excavator"],
                pose_topic=topics["pose"],
            )

        self.machines = MachineLinks(ctx, machine_link).start()
        self._site_publish = (
            revision_publisher(self.site_link, settings.rosbridge_site) if self.site_link else None
        )

    def on_revision(self, site: str, number: int, result, current, design=None) -> None:
        if self._site_publish is not None:
            self._site_publish(site, number, result, current, design)
        self.machines.on_revision(site, number, result, current, design)

    def statuses(self) -> list[dict]:
        site = [self.site_link.status()] if self.site_link else []
        machines = [{**st, "machine": name} for name, st in self.machines.statuses().items()]
        return site + machines

    def status(self) -> dict:
        """The site link's status (or an empty one) with every machine's under "machines"."""
        base = self.site_link.status() if self.site_link else {"connected": True, "ok": True}
        machines = self.machines.statuses()
        ok = bool(base.get("ok")) and all(m.get("ok") for m in machines.values())
        connected = bool(base.get("connected")) and all(m["connected"] for m in machines.values())
        problems = [f"{n}: {m['last_error']}" for n, m in machines.items() if not m.get("ok")]
        last_error = base.get("last_error") or (problems[0] if problems else None)
        return {
            **base,
            "ok": ok,
            "connected": connected,
            "last_error": last_error,
            "machines": machines,
        }

    def stop(self) -> None:
        self.machines.stop()
        if self.site_link is not None:
            self.site_link.stop()


def start_link(ctx) -> RosLinks:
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
        ("poses", "machine poses received (each stored unless refused)"),
        ("superseded", "queued revisions dropped while rosbridge was away (newest kept)"),
    )

    def __init__(self, statuses) -> None:
        self.statuses = statuses

    def collect(self):
        from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

        statuses = self.statuses()
        for key, doc in self.COUNTERS:
            family = CounterMetricFamily(f"embank_ros_{key}", doc, labels=["site"])
            for status in statuses:
                family.add_metric([str(status.get("site"))], float(status.get(key) or 0))
            yield family
        up = GaugeMetricFamily(
            "embank_ros_ok", "1 when the ROS link is up and unrefused", labels=["site"]
        )
        for status in statuses:
            up.add_metric([str(status.get("site"))], 1.0 if status.get("ok") else 0.0)
        yield up


def survey_submitter(ctx, site_name: str | None, *, machine_id: int | None = None):
    """A thread-safe callable that stores a map as an "excavator" survey of site_name
    (recording machine_id as the machine that sent it, when given)."""

    def submit(elevation) -> None:
        if site_name is None:
            log.warning("a map arrived over ROS but no rosbridge_site is configured; dropped")
            return
        with ctx.db.read() as session:
            site = store.get_site(session, site_name)
        on_site, reprojected_from = place_on_site(elevation, store.site_frame(site))
        try:
            ctx.pipeline.accept_survey(
                site_name,
                on_site,
                source="excavator",
                taken_at=datetime.now(UTC),
                input_format="ros",
                reprojected_from=reprojected_from,
                machine_id=machine_id,
            )
        except SurveyImplausible as exc:  # recorded as a survey_failed event already
            log.warning("a map from ROS on site %s was refused: %s", site_name, exc.detail)

    return submit


def pose_submitter(ctx, machine_id: int):
    """A thread-safe callable that stores a Pose2 as the pose of machine machine_id; a pose
    the service refuses (off the site: a pose in another frame) is logged and dropped."""
    from pydantic import ValidationError

    from embank.schemas.machines import PoseCreate
    from embank.service.errors import Unprocessable
    from embank.service.ros import machines
    from embank.service.storage import models

    def submit(pose) -> None:
        try:
            body = PoseCreate(x_m=pose.x_m, y_m=pose.y_m, heading_rad=pose.heading_rad)
            with ctx.db.write() as session:
                machine = session.get(models.Machine, machine_id)
                site = session.get(models.Site, machine.site_id)
                machines.record_pose(session, site, machine, body)
        except (ValidationError, Unprocessable) as exc:
            log.warning("a pose from ROS of machine %s was refused: %s", machine_id, exc)

    return submit


def revision_publisher(link, site_name: str, *, design_id: int | None = None):
    """on_revision callback: hands each new revision of site_name (of design_id when given) to
    the ROS link (non-blocking); revisions are keyed by (design, number)."""

    def publish(site: str, number: int, result, current, design: int | None = None) -> None:
        if site != site_name or (design_id is not None and design != design_id):
            return
        publish_result(link, number, result, current, design)

    return publish
