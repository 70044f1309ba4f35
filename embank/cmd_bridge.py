"""`embank relay` (the local rosbridge v2 server) and `embank worker` (the excavator worker)."""

from __future__ import annotations

import argparse

from embank.bridge.topics import topics_of


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    relay = subparsers.add_parser(
        "relay",
        help="run a local rosbridge v2 protocol server (a real site runs rosbridge_server)",
        description="A rosbridge v2 JSON/WebSocket server for development, CI and demos.",
    )
    relay.add_argument(
        "--host", default="127.0.0.1", help="interface to listen on (default 127.0.0.1)"
    )
    relay.add_argument(
        "--port", type=int, default=9090, help="TCP port (default 9090, rosbridge's)"
    )
    relay.add_argument(
        "--max-frame-mb",
        type=float,
        default=16.0,
        help="largest accepted frame in MiB (default 16)",
    )
    relay.set_defaults(func=run_relay)

    worker = subparsers.add_parser(
        "worker",
        help="run the excavator worker against rosbridge (ROS mode) or the service (HTTP mode)",
        description="The excavator worker: builds the desired map with the simulated excavator.",
    )
    mode = worker.add_mutually_exclusive_group(required=True)
    mode.add_argument(
        "--rosbridge", metavar="URL", help="ROS mode: rosbridge URL, e.g. ws://127.0.0.1:9090"
    )
    mode.add_argument(
        "--service", metavar="URL", help="HTTP mode: service base URL, e.g. http://127.0.0.1:8000"
    )
    worker.add_argument("--token", help="HTTP mode: bearer token of the machine")
    worker.add_argument("--site", help="HTTP mode: site name")
    worker.add_argument(
        "--machine",
        metavar="NAME",
        help="HTTP mode: the site's machine (POST /machines) whose pose to report",
    )
    worker.add_argument(
        "--sim", action="store_true", help="drive the simulated excavator (the only machine here)"
    )
    worker.add_argument(
        "--publish-hz", type=float, default=1.0, help="current-map publish rate (default 1 Hz)"
    )
    worker.add_argument(
        "--max-cycles", type=int, default=0, help="stop after this many dig cycles (0 = until done)"
    )
    worker.add_argument("--seed", type=int, default=0, help="seed of the simulator")
    worker.add_argument(
        "--ground",
        metavar="PATH",
        help="initial ground of the simulated site (a map file; one in the site's CRS, a "
        "GeoTIFF in LV95, is moved into the machine's frame by the transform on /tf_static)",
    )
    worker.add_argument(
        "--policy",
        choices=("paper", "lookahead"),
        default="lookahead",
        help="planning policy (default lookahead)",
    )
    topics = worker.add_argument_group(
        "ROS mode topics", "each topic defaults to its name under --namespace"
    )
    topics.add_argument(
        "--namespace",
        default="",
        help="the machine's ROS namespace (POST /machines), e.g. /heap1; default none",
    )
    for role, topic in topics_of("").items():
        topics.add_argument(f"--{role}-topic", default=None, help=f"default <namespace>{topic}")
    topics.add_argument(
        "--ros-version", type=int, choices=(1, 2), default=1, help="message layout (default 1)"
    )
    worker.set_defaults(func=run_worker)


def run_relay(args: argparse.Namespace) -> int:
    import asyncio
    import logging

    from embank.cli import UsageError

    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port must be between 0 and 65535, got {args.port}")
    if not args.max_frame_mb > 0:
        raise UsageError(f"--max-frame-mb must be > 0, got {args.max_frame_mb}")
    from embank.bridge.relay import serve

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        asyncio.run(
            serve(
                host=args.host, port=args.port, max_frame_bytes=int(args.max_frame_mb * 1024 * 1024)
            )
        )
    except OSError as exc:
        raise UsageError(
            f"cannot listen on {args.host}:{args.port}: {exc.strerror or exc}"
        ) from exc
    return 0


def run_worker(args: argparse.Namespace) -> int:
    from embank.cli import UsageError

    if not args.sim:
        raise UsageError("only the simulated excavator is available here; pass --sim")
    if not args.publish_hz > 0:
        raise UsageError(f"--publish-hz must be > 0, got {args.publish_hz}")
    if args.service and (not args.token or not args.site):
        raise UsageError("HTTP mode needs --token and --site beside --service")
    try:
        topics_of(args.namespace)
    except ValueError as exc:
        raise UsageError(f"--namespace: {exc}") from None
    from embank.worker.ros import run_from_args

    return run_from_args(args)
