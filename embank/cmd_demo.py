"""`embank demo`: the paper's whole loop on this machine, from a drone survey to the built embankment.

It starts three processes: the local rosbridge relay (`embank relay`), the design service on
SQLite (`embank serve --rosbridge ...`) and the simulated excavator worker (`embank worker
--rosbridge ... --sim`). A synthetic drone point cloud (rolling ground, 2 cm noise, 5 %
vegetation) is written as LAZ and uploaded; the service grids it into the site's first
survey. The S-curve design (examples/s-curve.json) gets its balanced revision 1, which goes
to the excavator over ROS; each map the excavator publishes back becomes a survey and a
re-balance (swale and front face locked, the crest height free; soil is lost on every dig,
Sect. 4.1), until the machine is done with the newest revision. At the end it prints the
metrics table, writes the pictures and stops every process it started (also on Ctrl-C).

The child processes are started and stopped by ``embank.processes``.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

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

SITE = "s-curve"
SITE_SIZE_M = (36.0, 30.0)  # x, y: the S-curve case of design/synthetic.py
EXAMPLE_SPEC = Path(__file__).resolve().parent.parent / "examples" / "s-curve.json"
POINTS_PER_CELL = 15  # mean survey density: well above the gridder's 4 points per cell
PROGRESS_TOPIC = "/excavator/progress"
# one excavator map every 5 s: each becomes a survey and a re-balance ("design feedback per
# dig cycle or rarer", Sect. 2.3); faster only makes the machine re-plan instead of dig
PUBLISH_HZ = 0.2
# the paper's S-curve (Sect. 4.1, FACTS.md): cut, fill, mean error per cell overall and on the
# concave first part, machine hours
PAPER = {
    "cut_m3": 30.60,
    "fill_m3": 32.20,
    "error_m": 0.056,
    "first_half_error_m": 0.038,
    "hours": 6.0,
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


def register(subparsers) -> None:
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
        Path(args.out), resolution_m, points, args.seed, args.timeout, PUBLISH_HZ, keep=args.keep
    )


def run_demo(args: argparse.Namespace) -> int:
    import httpx

    from clients.design_client import DesignClientError

    options = options_from_args(args)
    logs = options.out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    for old in options.out.glob("embank.db*"):
        old.unlink()
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    children: list[Child] = []
    cleanups: list = []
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


def _raise_interrupt(*_):
    raise KeyboardInterrupt


def _run(options: DemoOptions, logs: Path, children: list[Child], cleanups: list) -> int:
    from clients.design_client import DesignClient

    started = time.monotonic()
    url, rosbridge = _start_relay_and_service(options, logs, children)
    client = DesignClient(url)
    cleanups.append(client.close)
    survey_paths = _survey(client, options)
    design = client.create_design(SITE, EXAMPLE_SPEC, name="s-curve")
    first = client.latest_revision(SITE, design.id)
    _say(
        f"design   {design.id}: revision 1 balanced, {first.free_parameter} = {first.free_value:.3f}"
    )
    watcher = _watch_progress(rosbridge, cleanups)
    _wait_published(client)
    _start_worker(options, rosbridge, logs, children)
    built = _follow(client, design.id, watcher, children, deadline=started + options.timeout_s)
    pictures = _pictures(client, design.id, first.number, options.out)
    _print_metrics(client, design.id, first, watcher.latest, time.monotonic() - started)
    for path in (*survey_paths, *pictures):
        print(f"picture  {path}" if path.suffix == ".png" else f"file     {path}")
    if options.keep:
        _say(f"the service stays up: {url}/?site={SITE}  (Ctrl-C to stop)")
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
    ros = ("--rosbridge", rosbridge, "--ros-site", SITE)
    service, url = start_service(db_url, log_dir=logs, extra=ros)
    children.append(service)
    _say(f"service  {url}  (pid {service.proc.pid}; the web page: {url}/?site={SITE})")
    return url, rosbridge


def _start_worker(options: DemoOptions, rosbridge: str, logs: Path, children: list[Child]) -> None:
    hz, seed = str(options.publish_hz), str(options.seed)
    argv = embank_argv(
        "worker", "--rosbridge", rosbridge, "--sim", "--publish-hz", hz, "--seed", seed
    )
    children.append(spawn("worker", argv, log_dir=logs))
    _say(f"worker   simulated excavator on ROS  (pid {children[-1].proc.pid})")


def _survey(client, options: DemoOptions) -> tuple[Path, ...]:
    """Write the synthetic drone survey as LAZ, create the site, upload it; the files written."""
    from terrain.frame import MapFrame
    from terrain.io import write_map
    from terrain.io.las import write_las
    from terrain.synthetic import synthetic_survey

    size_x, size_y = SITE_SIZE_M
    survey = synthetic_survey(
        n_points=options.points, size_x_m=size_x, size_y_m=size_y, seed=options.seed
    )
    laz = write_las(options.out / "survey.laz", survey.points_xyz)
    res = options.resolution_m
    frame = MapFrame(0.0, 0.0, res, round(size_y / res), round(size_x / res))
    client.create_site(SITE, frame, description="the paper's S-curve embankment, simulated")
    uploaded = client.upload_survey(SITE, laz, source="drone")
    gridded = client.survey_map(SITE, uploaded.id)
    tif = write_map(gridded, options.out / "survey.tif")
    png = write_survey_png(gridded, options.out / "survey.png")
    _say(
        f"survey   {options.points:,} points -> {frame.rows} x {frame.cols} cells at {res} m ({gridded.valid_share:.1%} known)"
    )
    return laz, tif, png


class ProgressWatch:
    """The newest /excavator/progress message of the worker (std_msgs/String JSON)."""

    def __init__(self):
        self.latest: dict = {}

    def on_message(self, msg: dict) -> None:
        import json

        with contextlib.suppress(ValueError, TypeError):
            self.latest = json.loads(msg.get("data") or "{}")


def _watch_progress(rosbridge: str, cleanups: list) -> ProgressWatch:
    from bridge.ros_client import STRING_TYPE, RosClient

    watch = ProgressWatch()
    ros = RosClient(rosbridge).start()
    cleanups.append(ros.stop)
    if not ros.wait_connected(15):
        raise RuntimeError(f"could not connect to the relay at {rosbridge}")
    ros.subscribe(PROGRESS_TOPIC, STRING_TYPE[1], watch.on_message)
    return watch


def _wait_published(client, *, timeout_s: float = 30.0) -> None:
    """Wait until the service's ROS link has published a revision (it does after each commit)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if _ros_status(client).get("published", 0) > 0:
            return
        time.sleep(0.2)
    raise RuntimeError(
        f"the service published no revision over ROS within {timeout_s:.0f} s: {_ros_status(client)}"
    )


def _ros_status(client) -> dict:
    return client.readiness().get("checks", {}).get("ros", {})


def _follow(
    client, design_id: int, watch: ProgressWatch, children: list[Child], *, deadline: float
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
            progress = client.progress(SITE, design_id)
            worker = watch.latest
            bar.n = round(100 * progress.moved_share, 1)
            error = (
                "n/a" if progress.mean_error_m is None else f"{1000 * progress.mean_error_m:.0f} mm"
            )
            bar.set_description_str(
                f"revision {progress.revision}, cycles {worker.get('cycles', 0)}, error {error}",
                refresh=False,
            )
            bar.refresh()
            done = worker.get("done") and worker.get("revision") == progress.revision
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


def _jobs_pending(client) -> int:
    return int(client.readiness().get("checks", {}).get("jobs", {}).get("pending", 0))


def _pictures(client, design_id: int, first_number: int, out: Path) -> tuple[Path, ...]:
    """The service's pictures of the first and the final revision, and the built surface."""
    final = client.latest_revision(SITE, design_id).number
    wanted = {
        "design-cutfill.png": ("cutfill", first_number),
        "final-cutfill.png": ("cutfill", final),
        "final-section.png": ("section", final),
    }
    written = []
    for name, (kind, number) in wanted.items():
        written.append(_write(out / name, client.picture(SITE, design_id, kind, number)))
    written.append(_write(out / "final-error.png", client.error_map(SITE, design_id, format="png")))
    built = built_surface(client, design_id)
    title = "built: the excavator's map over the drone survey"
    written.append(write_survey_png(built, out / "built.png", title=title))
    return tuple(written)


def built_surface(client, design_id: int):
    """The latest survey, with the cells it does not know (the excavator sees only around
    itself) taken from the design's original survey: what stands on the site now."""
    import numpy as np

    design = client.design(SITE, design_id)
    original = client.survey_map(SITE, design.original_survey_id)
    latest = client.survey_map(SITE, client.surveys(SITE)[-1].id)
    return latest.with_z(np.where(np.isnan(latest.z_m), original.z_m, latest.z_m))


def _write(path: Path, data: bytes) -> Path:
    tmp = path.with_suffix(path.suffix + ".part")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path


def _part_errors(client, design_id: int, final) -> dict[str, float]:
    """Mean |normal error| of the latest survey per part of the final revision (and overall)."""
    import numpy as np

    from design.parts import Part
    from design.revision import compute_revision
    from terrain.metrics import mean_abs_error_m

    design = client.design(SITE, design_id)
    original = client.survey_map(SITE, design.original_survey_id)
    basis = client.survey_map(SITE, final.survey_id)
    # the service's revision, recomputed here for its part layer (same code, same inputs)
    result = compute_revision(design.spec, original, basis)
    current = built_surface(client, design_id)
    part = np.asarray(result.part)
    footprint = part != Part.OUTSIDE
    errors = {"overall": mean_abs_error_m(current, result.desired, mask=footprint)}
    for p in (Part.SWALE, Part.FRONT_FACE, Part.CREST, Part.BACK_FACE):
        errors[p.name.lower().replace("_", " ")] = mean_abs_error_m(
            current, result.desired, mask=part == p
        )
    # the paper reports the first (concave) part of the S apart from the whole (Sect. 4.1)
    first_half = footprint & (_station_share(result.desired.frame, result.design_line_xy) < 0.5)
    errors["first half of the line"] = mean_abs_error_m(current, result.desired, mask=first_half)
    errors["second half of the line"] = mean_abs_error_m(
        current, result.desired, mask=footprint & ~first_half
    )
    return errors


def _station_share(frame, line_xy):
    """Share 0..1 of the design line's length at the closest point to each cell centre."""
    import shapely

    x_m, y_m = frame.cell_centers()
    points = shapely.points(x_m.ravel(), y_m.ravel())
    line = shapely.LineString(line_xy)
    return shapely.line_locate_point(line, points, normalized=True).reshape(frame.shape)


def _print_metrics(client, design_id: int, first, worker: dict, wall_s: float) -> None:
    final = client.latest_revision(SITE, design_id)
    errors = _part_errors(client, design_id, final)
    hours = worker.get("machine_hours") or {}
    excavator_surveys = sum(s.source == "excavator" for s in client.surveys(SITE))
    rows = [
        ("", "revision 1", f"final ({final.number})", "paper"),
        (
            "cut (bank) [m3]",
            _f(first.volumes.get("cut_m3")),
            _f(final.volumes.get("cut_m3")),
            _f(PAPER["cut_m3"]),
        ),
        (
            "fill (placed) [m3]",
            _f(first.volumes.get("fill_m3")),
            _f(final.volumes.get("fill_m3")),
            _f(PAPER["fill_m3"]),
        ),
        (first.free_parameter + " [m]", _f(first.free_value, 3), _f(final.free_value, 3), ""),
        ("mean |error| overall [m]", "", _f(errors.pop("overall"), 3), _f(PAPER["error_m"], 3)),
    ]
    paper_first = _f(PAPER["first_half_error_m"], 3)
    rows += [
        (f"  {name} [m]", "", _f(value, 3), paper_first if name.startswith("first") else "")
        for name, value in errors.items()
    ]
    rows += [
        ("moved, bank [m3]", "", _f(worker.get("volume_moved_m3")), ""),
        ("lost on the way [m3]", "", _f(worker.get("lost_m3")), ""),
        ("dig cycles", "", str(worker.get("cycles", "")), ""),
        ("machine hours", "", _f(hours.get("total")), _f(PAPER["hours"], 1)),
        ("revisions / excavator surveys", "", f"{final.number} / {excavator_surveys}", ""),
        ("wall time [s]", "", _f(wall_s, 0), ""),
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    print()
    for row in rows:
        print(
            "  ".join(
                cell.ljust(w) if i == 0 else cell.rjust(w)
                for i, (cell, w) in enumerate(zip(row, widths, strict=True))
            )
        )
    print()


def _f(value, digits: int = 2) -> str:
    import math

    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n/a"
    return f"{float(value):.{digits}f}"


def write_survey_png(
    elevation, path, *, title: str = "synthetic drone survey, lowest-cluster ground"
):
    """A shaded height picture of the map (matplotlib, no pyplot state); returns the path."""
    import numpy as np
    from matplotlib.colors import LightSource
    from matplotlib.figure import Figure

    frame = elevation.frame
    z = np.ma.masked_invalid(elevation.z_m)
    fig = Figure(figsize=(6.0, 7.5), dpi=110)
    ax = fig.add_subplot()
    extent = (frame.origin_x_m, frame.max_x_m, frame.origin_y_m, frame.max_y_m)
    shade = LightSource(azdeg=315, altdeg=45).shade(
        np.where(z.mask, np.nanmean(elevation.z_m), z.filled(0.0)),
        cmap=_cmap(),
        vert_exag=4.0,
        dx=frame.resolution_m,
        dy=frame.resolution_m,
        blend_mode="soft",
    )
    ax.imshow(shade, origin="lower", extent=extent)
    image = ax.imshow(z, origin="lower", extent=extent, cmap=_cmap(), alpha=0.0)
    fig.colorbar(image, ax=ax, label="height [m]", shrink=0.8).solids.set_alpha(1.0)
    ax.set_title(f"{title}\n{frame.rows} x {frame.cols} cells at {frame.resolution_m} m")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    fig.savefig(path)
    return Path(path)


def _cmap():
    from matplotlib import colormaps

    return colormaps["terrain"]
