"""`embank demo`: the paper's whole loop on this machine, from a drone survey to the built embankment.

It starts three processes: the local rosbridge relay (`embank relay`), the design service on
SQLite (`embank serve --rosbridge ...`) and the simulated excavator worker (`embank worker
--rosbridge ... --sim --namespace /heap1`). A synthetic drone point cloud (rolling ground,
2 cm noise, 5 % vegetation) is written as LAZ and uploaded; the service grids it into the
site's first survey. The S-curve design (examples/s-curve.json) gets its balanced revision 1
and the machine heap1 that builds it (``POST /machines``, namespace /heap1), so the revision
goes to the excavator over ROS on /heap1/design/...; each map the excavator publishes back
becomes a survey and a re-balance (swale and front face locked, the crest height free; soil
is lost on every dig, Sect. 4.1), and each pose it publishes on /heap1/excavator/pose the
machine's pose the site page draws, until the machine is done with the newest revision. At
the end it prints the metrics table and the machine's track, writes the pictures and stops
every process it started (also on Ctrl-C).

``--site lv95`` runs the same loop on a georeferenced site: the grid, the survey and the design
line moved to CH1903+ / LV95 (EPSG:2056, origin E 2 683 100, N 1 247 200); the machine gets its
maps in local coordinates with the transform from ``epsg_2056`` on /tf_static (bridge/frames.py)
and the service stores everything in LV95 metres.

The child processes are started and stopped by ``embank.processes``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from embank import demo_report
from embank.examples import example_path
from embank.processes import (
    Child,
    check_alive,
    embank_argv,
    free_port,
    spawn,
    start_service,
    stop_all,
    wait_tcp_ready,
)

if TYPE_CHECKING:
    from embank.clients.design_client import DesignClient
    from embank.worker.sim import WorkerProgress

MACHINE = "heap1"  # the machine of the demo, on ROS namespace /heap1
SITE_SIZE_M = (36.0, 30.0)  # x, y: the S-curve case of design/synthetic.py
EXAMPLE_SPEC = example_path("s-curve.json")
POINTS_PER_CELL = 15  # mean survey density: well above the gridder's 4 points per cell
# one excavator map every 5 s: each becomes a survey and a re-balance ("design feedback per
# dig cycle or rarer", Sect. 2.3); faster only makes the machine re-plan instead of dig
PUBLISH_HZ = 0.2


@dataclass(frozen=True)
class DemoSite:
    """Where the demo's site lies: the lower-left corner of its grid in its CRS [m]."""

    name: str
    origin_m: tuple[float, float]
    crs: str | None
    description: str


SITES = {
    "s-curve": DemoSite("s-curve", (0.0, 0.0), None, "the paper's S-curve embankment, simulated"),
    "lv95": DemoSite(
        "lv95",
        (2683100.0, 1247200.0),
        "EPSG:2056",
        "the paper's S-curve embankment, simulated in CH1903+ / LV95",
    ),
}


@dataclass(frozen=True)
class DemoOptions:
    """What one demo run does (``--small`` only picks a coarser resolution)."""

    out: Path
    resolution_m: float
    points: int
    seed: int
    timeout_s: float
    publish_hz: float
    keep: bool = False
    site: DemoSite = SITES["s-curve"]


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    demo = subparsers.add_parser(
        "demo",
        help="run the whole loop: relay, service, simulated excavator, S-curve design",
        description=__doc__.splitlines()[0],
    )
    demo.add_argument(
        "--out", default="demo-out", help="folder for the database, logs and pictures"
    )
    demo.add_argument(
        "--small", action="store_true", help="coarse and fast: 0.4 m cells (for tests)"
    )
    demo.add_argument(
        "--resolution", type=float, default=None, help="cell size in m (0.1; 0.4 with --small)"
    )
    demo.add_argument("--points", type=int, default=None, help="survey points (15 per cell)")
    demo.add_argument("--seed", type=int, default=0, help="seed of the survey and the simulator")
    demo.add_argument(
        "--timeout", type=float, default=270.0, help="give up the loop after this many s"
    )
    demo.add_argument(
        "--site",
        choices=sorted(SITES),
        default="s-curve",
        help="s-curve: local coordinates from 0 m; lv95: the same site in EPSG:2056",
    )
    demo.add_argument(
        "--keep",
        action="store_true",
        help="keep the service and its web page up afterwards, until Ctrl-C",
    )
    demo.set_defaults(func=run_demo)


def options_from_args(args: argparse.Namespace) -> DemoOptions:
    from embank.cli import UsageError

    resolution_m = args.resolution if args.resolution is not None else (0.4 if args.small else 0.1)
    if not 0.05 <= resolution_m <= 0.5:
        raise UsageError(f"--resolution must lie between 0.05 and 0.5 m, got {resolution_m}")
    cells = round(SITE_SIZE_M[0] / resolution_m) * round(SITE_SIZE_M[1] / resolution_m)
    points = args.points if args.points is not None else POINTS_PER_CELL * cells
    if points < 4 * cells:
        raise UsageError(
            f"--points must be at least 4 per cell ({4 * cells:,} at {resolution_m} m), got {points:,}"
        )
    if not args.timeout > 0:
        raise UsageError(f"--timeout must be > 0 s, got {args.timeout}")
    return DemoOptions(
        Path(args.out),
        resolution_m,
        points,
        args.seed,
        args.timeout,
        PUBLISH_HZ,
        keep=args.keep,
        site=SITES[getattr(args, "site", None) or "s-curve"],
    )


def run_demo(args: argparse.Namespace) -> int:
    import httpx

    from embank.clients.design_client import DesignClientError

    options = options_from_args(args)
    logs = options.out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    for old in options.out.glob("embank.db*"):
        old.unlink()
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    children: list[Child] = []
    cleanups: list[Callable[[], object]] = []
    try:
        return _run(options, logs, children, cleanups)
    except (RuntimeError, DesignClientError, httpx.HTTPError, OSError) as exc:
        print(f"embank demo failed: {exc}", file=sys.stderr)
        return 1
    finally:
        for cleanup in reversed(cleanups):
            with contextlib.suppress(Exception):
                cleanup()
        stop_all(children)
        signal.signal(signal.SIGTERM, previous)
        print(f"stopped {', '.join(c.name for c in children) or 'nothing'}; logs in {logs}")


def _say(text: str) -> None:
    print(text, flush=True)


def _raise_interrupt(*_: object) -> None:
    raise KeyboardInterrupt


def _run(
    options: DemoOptions, logs: Path, children: list[Child], cleanups: list[Callable[[], object]]
) -> int:
    from embank.clients.design_client import DesignClient

    started = time.monotonic()
    site = options.site.name
    url, rosbridge = _start_relay_and_service(options, logs, children)
    client = DesignClient(url)
    cleanups.append(client.close)
    survey_paths = _survey(client, options)
    design = client.create_design(site, demo_spec(options.site), name="s-curve")
    first = demo_report.latest_revision(client, site, design.id)
    _say(
        f"design   {design.id}: revision 1 balanced, {first.free_parameter} = {first.free_value:.3f}"
    )
    machine = client.create_machine(site, MACHINE, design_id=design.id, ros_namespace=f"/{MACHINE}")
    _say(f"machine  {machine.name} builds design {design.id} on {machine.ros_namespace}/...")
    watcher = _watch_progress(rosbridge, machine.topics["progress"], cleanups)
    _wait_published(client)
    _start_worker(options, rosbridge, machine.ros_namespace, logs, children)
    built = _follow(
        client, site, design.id, watcher, children, deadline=started + options.timeout_s
    )
    _say(_track_line(client.poses(site, MACHINE)))
    pictures = demo_report.pictures(client, site, design.id, first.number, options.out)
    demo_report.print_metrics(
        client, site, design.id, first, watcher.latest, time.monotonic() - started
    )
    for path in (*survey_paths, *pictures):
        print(f"picture  {path}" if path.suffix == ".png" else f"file     {path}")
    if options.keep:
        _say(f"the service stays up: {url}/?site={site}  (Ctrl-C to stop)")
        with contextlib.suppress(KeyboardInterrupt):
            while all(child.proc.poll() is None for child in children):
                time.sleep(0.5)
    return 0 if built else 1


def _start_relay_and_service(
    options: DemoOptions, logs: Path, children: list[Child]
) -> tuple[str, str]:
    """The relay and the service (with its ROS link to the relay), ready: (service URL, rosbridge URL)."""
    relay_port = free_port()
    children.append(spawn("relay", embank_argv("relay", "--port", str(relay_port)), log_dir=logs))
    wait_tcp_ready(relay_port, timeout_s=30, child=children[-1])
    rosbridge = f"ws://127.0.0.1:{relay_port}"
    _say(f"relay    {rosbridge}  (pid {children[-1].proc.pid})")
    db_url = f"sqlite:///{(options.out / 'embank.db').resolve()}"
    ros = ("--rosbridge", rosbridge)
    service, url = start_service(db_url, log_dir=logs, extra=ros)
    children.append(service)
    page = f"{url}/?site={options.site.name}"
    _say(f"service  {url}  (pid {service.proc.pid}; the web page: {page})")
    return url, rosbridge


def _start_worker(
    options: DemoOptions, rosbridge: str, namespace: str, logs: Path, children: list[Child]
) -> None:
    hz, seed = str(options.publish_hz), str(options.seed)
    argv = embank_argv(
        "worker", "--rosbridge", rosbridge, "--sim", "--namespace", namespace,
        "--publish-hz", hz, "--seed", seed,
    )  # fmt: skip
    children.append(spawn("worker", argv, log_dir=logs))
    _say(f"worker   simulated excavator on ROS {namespace}  (pid {children[-1].proc.pid})")


def _track_line(poses) -> str:
    """Where the machine went, as the service stored its poses from ROS."""
    if not poses:
        return f"track    {MACHINE}: no pose stored"
    last = poses[-1]
    return (
        f"track    {MACHINE}: {len(poses)} poses over ROS, last at x {last.x_m:.2f} m, "
        f"y {last.y_m:.2f} m, heading {math.degrees(last.heading_rad):.0f} deg"
    )


def _survey(client: DesignClient, options: DemoOptions) -> tuple[Path, ...]:
    """Write the synthetic drone survey as LAZ, create the site, upload it; the files written."""
    import numpy as np

    from embank.terrain.frame import MapFrame
    from embank.terrain.io import write_map
    from embank.terrain.io.las import write_las
    from embank.terrain.synthetic import synthetic_survey

    size_x, size_y = SITE_SIZE_M
    survey = synthetic_survey(
        n_points=options.points, size_x_m=size_x, size_y_m=size_y, seed=options.seed
    )
    site = options.site
    ox, oy = site.origin_m
    laz = write_las(options.out / "survey.laz", survey.points_xyz + np.array([ox, oy, 0.0]))
    res = options.resolution_m
    frame = MapFrame(ox, oy, res, round(size_y / res), round(size_x / res), site.crs)
    client.create_site(site.name, frame, description=site.description)
    uploaded = client.upload_survey(site.name, laz, source="drone")
    gridded = client.survey_map(site.name, uploaded.id)
    tif = write_map(gridded, options.out / "survey.tif")
    png = demo_report.write_survey_png(gridded, options.out / "survey.png")
    _say(
        f"survey   {options.points:,} points -> {frame.rows} x {frame.cols} cells at {res} m ({gridded.valid_share:.1%} known)"
    )
    return laz, tif, png


def demo_spec(site: DemoSite) -> dict[str, Any]:
    """The S-curve example with its design line moved onto the site."""
    import json

    spec = json.loads(EXAMPLE_SPEC.read_text())
    ox, oy = site.origin_m
    spec["design_line"]["points"] = [[x + ox, y + oy] for x, y in spec["design_line"]["points"]]
    return spec


class ProgressWatch:
    """The newest /excavator/progress message of the worker (std_msgs/String JSON), None
    before the first; a message of another form is skipped."""

    def __init__(self) -> None:
        self.latest: WorkerProgress | None = None

    def on_message(self, msg: dict[str, Any]) -> None:
        import json

        from embank.worker.sim import WorkerProgress

        with contextlib.suppress(ValueError, TypeError, KeyError):
            self.latest = WorkerProgress.from_dict(json.loads(msg.get("data") or "{}"))


def _watch_progress(
    rosbridge: str, topic: str, cleanups: list[Callable[[], object]]
) -> ProgressWatch:
    from embank.bridge.ros_client import STRING_TYPE, RosClient

    watch = ProgressWatch()
    ros = RosClient(rosbridge).start()
    cleanups.append(ros.stop)
    if not ros.wait_connected(15):
        raise RuntimeError(f"could not connect to the relay at {rosbridge}")
    ros.subscribe(topic, STRING_TYPE[1], watch.on_message)
    return watch


def _wait_published(client: DesignClient, *, timeout_s: float = 30.0) -> None:
    """Wait until the machine's ROS link has published a revision (it does after each commit)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if _ros_status(client).get("published", 0) > 0:
            return
        time.sleep(0.2)
    raise RuntimeError(
        f"the service published no revision over ROS within {timeout_s:.0f} s: {_ros_status(client)}"
    )


def _ros_status(client: DesignClient) -> dict[str, Any]:
    """The /readyz status of the machine's ROS link (LinkStatus.as_dict's form)."""
    ros = client.readiness().get("checks", {}).get("ros", {})
    return ros.get("machines", {}).get(MACHINE, {})


def _follow(
    client: DesignClient,
    site: str,
    design_id: int,
    watch: ProgressWatch,
    children: list[Child],
    *,
    deadline: float,
) -> bool:
    """Show progress until the worker is done with the newest revision; True when it was."""
    from tqdm import tqdm

    settled = 0
    with tqdm(
        total=100, unit="%", bar_format="moved {bar:20} {n:3.0f}% | {desc} [{elapsed}]"
    ) as bar:
        while True:
            for child in children:
                check_alive(child)
            progress = client.progress(site, design_id)
            worker = watch.latest
            cycles = 0 if worker is None or worker.mission is None else worker.mission.cycles
            bar.n = round(100 * progress.moved_share, 1)
            error = (
                "n/a" if progress.mean_error_m is None else f"{1000 * progress.mean_error_m:.0f} mm"
            )
            bar.set_description_str(
                f"revision {progress.revision}, cycles {cycles}, error {error}",
                refresh=False,
            )
            bar.refresh()
            done = worker is not None and worker.done and worker.revision == progress.revision
            settled = settled + 1 if done and not _jobs_pending(client) else 0
            if settled >= 3:
                return True
            if time.monotonic() >= deadline:
                break
            time.sleep(1.0)
    print(
        f"embank demo: the loop did not settle within the time limit (revision {progress.revision})",
        file=sys.stderr,
    )
    return False


def _jobs_pending(client: DesignClient) -> int:
    return int(client.readiness().get("checks", {}).get("jobs", {}).get("pending", 0))
